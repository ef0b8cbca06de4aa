"""armforge: design modular robot arms that provably reach a goal."""

__version__ = "0.1.0"
