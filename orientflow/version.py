"""The version of orientflow (re-exported as ``orientflow.__version__``), in a module of its
own so that every layer can read it without importing the package facade."""

__version__ = "0.1.0"
