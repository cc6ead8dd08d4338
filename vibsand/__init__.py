"""vibsand: batched ensemble simulator for the Eggers & Riecke continuum model of vibrated sand.

Subpackages: ``vibsand.ball`` (the inelastic-ball drive), ``vibsand.linear`` (Floquet theory),
``vibsand.kernels`` (Warp kernels), ``vibsand.solver`` (the batched solver). Heavy modules
(Warp, matplotlib, h5py) are imported lazily so that the theory commands start fast.
"""
__version__ = "0.1.0"
__all__ = ["__version__"]
