"""vibsand: batched ensemble simulator for the Eggers & Riecke continuum model of vibrated sand.

Subpackages: ``vibsand.theory.ball`` (the inelastic-ball drive), ``vibsand.theory.linear`` (Floquet theory),
``vibsand.kernels`` (Warp kernels), ``vibsand.sim.solver`` (the batched solver).

The Python interface (``vibsand.api``; each function is a command of ``vibsand``'s command line):
``run(scene, out=None, **overrides)`` -> xarray.Dataset, ``load_scene``, ``shoot(source)`` -> Shot,
``continue_branch(source, param, to)`` -> Branch, ``fold_curve(source, param, param2, to2)`` ->
FoldCurve, ``plot(path)`` -> Plots and ``open(path)`` -> xarray.Dataset.

``import vibsand`` is light: the interface is exported lazily (PEP 562), ``vibsand.api`` loads on the first
use of one of its names (and Warp with the first call that computes: its compute side is lazy too), so that
``vibsand --help`` and the theory commands, which import this package first, start without them.
"""
import importlib

from vibsand._version import __version__

__all__ = ["__version__", "run", "load_scene", "shoot", "continue_branch", "fold_curve", "plot", "open"]


def __getattr__(name: str):
    """``vibsand.run`` and the other names of ``__all__``: from vibsand.api, imported on the first access."""
    if name not in __all__:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    api = importlib.import_module("vibsand.api")
    globals().update({n: getattr(api, n) for n in __all__ if n != "__version__"})
    return globals()[name]


def __dir__() -> list:
    """The module's names and the interface's, before its first use too."""
    return sorted(set(globals()) | set(__all__))
