"""vibsand: batched ensemble simulator for the Eggers & Riecke continuum model of vibrated sand.

Subpackages: ``vibsand.theory.ball`` (the inelastic-ball drive), ``vibsand.theory.linear`` (Floquet theory),
``vibsand.kernels`` (Warp kernels), ``vibsand.sim.solver`` (the batched solver). Heavy modules
(Warp, matplotlib, h5py) are imported lazily so that the theory commands start fast.
"""
__version__ = "0.1.0"
__all__ = ["__version__", "open"]


def open(path):  # noqa: A001 - vibsand.open(path), like xarray.open_dataset
    """The vibsand HDF5 file at `path` as an ``xarray.Dataset`` of its members (needs xarray:
    ``pip install 'vibsand[xarray]'``); see :func:`vibsand.io.store.open_xarray` and docs/hdf5.md."""
    from vibsand.io.store import open_xarray as _open

    return _open(path)
