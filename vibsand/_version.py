"""The package's version, in a module of its own: modules that record it need not import vibsand."""
__version__ = "0.1.0"
