"""vibsand's one lazy import: ``runner = lazy("vibsand.scan.runner")`` at the top of a module.

A module that must import without the library it calls names that library once, at its top, as a :class:`Lazy`
module, and its functions call through it (``runner.run_scene(...)``): the module is imported on the first
attribute read, inside the function that needs it. Two kinds of module do so:

* the command modules (vibsand/cli/): every one is imported to build the parser (``vibsand --help`` registers
  them all), so none imports what its commands run at module level: they share one table of the library's lazy
  modules, vibsand/cli/libs.py, and import their names from it; Warp, h5py, matplotlib and xarray stay out
  of `vibsand --help` and the theory commands (tests/test_cli_startup.py runs them and looks), and an error of
  the import happens inside the command, where the command line's handlers turn it into one line;
* the solver (vibsand.sim.solver): its Warp-free half (Effects, kernel_flags, DEFAULT_SAFETY, ...) is imported
  without Warp by the NumPy reference, the orbits and the runner; its kernel side (vibsand.kernels, which
  imports Warp when it is imported) loads with the first Ensemble.

Each read asks ``importlib.import_module`` again (one dictionary look-up once the module is loaded), so what the
tests replace takes effect: a module put into or taken out of ``sys.modules``, a function monkeypatched on the
module. (``importlib.util.LazyLoader`` would bind the module object once, when the naming module is imported.)
tests/test_imports.py reads every ``lazy("...")`` as an import inside a function, for its circle rule; the name
must be a string literal naming a vibsand module.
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
