"""vibsand: batched ensemble simulator for the Eggers & Riecke continuum model of vibrated sand.

Subpackages: ``vibsand.theory.ball`` (the inelastic-ball drive), ``vibsand.theory.linear`` (Floquet theory),
``vibsand.kernels`` (Warp kernels), ``vibsand.sim.solver`` (the batched solver). Heavy modules
(Warp, matplotlib, h5py) are imported lazily so that the theory commands start fast.

The Python interface (``vibsand.api``; each function is a command of ``vibsand``'s command line):
``run(scene, out=None, **overrides)`` -> xarray.Dataset, ``load_scene``, ``shoot(source)`` -> Shot,
``continue_branch(source, param, to)`` -> Branch, ``fold_curve(source, param, param2, to2)`` ->
FoldCurve, ``plot(path)`` -> Plots and ``open(path)`` -> xarray.Dataset.
"""
from vibsand._version import __version__

__all__ = ["__version__", "run", "load_scene", "shoot", "continue_branch", "fold_curve", "plot", "open"]

from vibsand.api import continue_branch, fold_curve, load_scene, open, plot, run, shoot  # noqa: A004
