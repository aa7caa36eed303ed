"""The package version, in a module of its own so that any layer can read it without importing the package's
lazy public names (``bdtrack/__init__.py``); pyproject.toml says the same."""

__version__ = "0.1.0"
