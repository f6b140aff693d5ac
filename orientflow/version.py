"""The version of orientflow: the one place it is written (``pyproject.toml`` reads it, and
the facade re-exports it as ``orientflow.__version__``), in a module of its own so that every
layer can read it without importing the package facade."""

__version__ = "0.1.0"
