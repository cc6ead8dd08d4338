"""The command line's one lazy import: ``runner = lazy("vibsand.scan.runner")`` at the top of a command module.

Every command module is imported to build the parser (``vibsand --help`` registers them all), so none imports
the library it runs at module level: Warp, h5py, matplotlib and xarray stay out of `vibsand --help` and the
theory commands (tests/test_cli_startup.py runs them and looks). Instead a module names what it needs once, at
its top, as a :class:`Lazy` module, and its command functions call through it (``runner.run_scene(...)``): the
module is imported on the first attribute read, inside the command, where the command line's handlers turn an
error into one line.

Each read asks ``importlib.import_module`` again (one dictionary look-up once the module is loaded), so what the
tests replace takes effect: a module put into or taken out of ``sys.modules``, a function monkeypatched on the
module. (``importlib.util.LazyLoader`` would bind the module object once, when the command module is imported.)
tests/test_imports.py reads every ``lazy("...")`` as an import inside a function, for its circle and layer
rules; the name must be a string literal naming a vibsand module.
"""
from __future__ import annotations

import importlib

__all__ = ["Lazy", "lazy"]


class Lazy:
    """A module by name, imported when one of its attributes is first read (see the module's docstring)."""

    __slots__ = ("_name",)

    def __init__(self, name: str):
        object.__setattr__(self, "_name", name)

    def __getattr__(self, attr: str):
        return getattr(importlib.import_module(self._name), attr)

    def __setattr__(self, attr: str, value) -> None:
        raise AttributeError(f"{self!r} is read-only: set {attr} on the module {self._name} itself")

    def __repr__(self) -> str:
        return f"lazy({self._name!r})"


def lazy(name: str) -> Lazy:
    """The module `name` (dotted, absolute), imported on the first read of one of its attributes."""
    return Lazy(name)
