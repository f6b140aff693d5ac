"""The package's version (the same as ``pyproject.toml``'s), for numerics that record it
without importing the package facade."""

__version__ = "0.1.0"
