"""Named dimensions, coordinates and units for a vibsand HDF5 file, and :func:`open` into xarray.

:func:`label` takes an open, writable h5py File of the layout docs/hdf5.md describes and adds
what netCDF-4 readers need to see it as data (the datasets themselves are left as they are):

* coordinate variables, each an HDF5 dimension scale: ``/member`` (M,), ``/period`` (P,),
  ``/observable`` (NOBS,) the observable names, ``/x`` or ``/r`` (N,) the cell centres and
  ``/x_face`` or ``/r_face`` (N,) the faces where v lives, ``/snapshots/period`` (S,) the
  period of each snapshot, ``/ramp/level`` (L,), ``/ramp/stats/point`` and
  ``/ramp/stats/level``;
* every dataset's axes attached to those scales, so ``obs`` is (member, period, observable),
  ``snapshots/h`` (member, period, x), ``final/v`` (member, x_face), ``members/*`` (member);
* ``units`` (and ``long_name``) attributes, and ``_Encoding = "utf-8"`` on the fixed-width
  string datasets so that they come back as str.

Then ``xarray.open_dataset(path, engine="h5netcdf")`` gives named dimensions with
coordinates (``group="members"``, ``"snapshots"``, ... for the groups). The store calls
:func:`label` when it creates a file and again when it finishes one (the member axis of a
``[refine]`` scene grows in between, and ``ramp/stats`` is written at the end).

The x coordinate is in h0 where every member has the same length and cells; otherwise (a
scan over the domain length or the grid) it is the cell centre as a fraction of each
member's own length (``units = "L"``), and ``members/params/length`` gives L.

:func:`open` reads any vibsand file (also one written before these labels existed) into
one ``xarray.Dataset`` of the members: parameters, verdicts, metrics, observables, and the
final state.

The layout itself (every group, dataset and attribute name) is defined in one module,
:mod:`vibsand.io.store`; this module re-exports its labelling and reading functions.
"""
from __future__ import annotations

from vibsand.io.store import label, x_coordinate
from vibsand.io.store import open_xarray as open  # noqa: A001 - vibsand.open

__all__ = ["label", "open", "x_coordinate"]
