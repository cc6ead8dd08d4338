"""Named dimensions, coordinates and units for a vibsand HDF5 file, for netCDF-4 readers such as xarray: :func:`label`.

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

vibsand.io.store.xarray_view.open_xarray (``vibsand.open``) reads any vibsand file (also one written before these
labels existed) into one ``xarray.Dataset`` of the members: parameters, verdicts, metrics, observables, and the
final state.
"""
from __future__ import annotations

import numpy as np

from vibsand.io.store.layout import dec
from vibsand.sim.params import SPECS

__all__ = ["x_coordinate", "label"]


def x_coordinate(f):
    """(name, centres, faces, units, long_name) of the grid axis of file `f` (h5py File or Group root)."""
    g = f["members"]
    n = None
    for name in ("snapshots/h", "final/h"):
        if name in f:
            n = f[name].shape[-1]
            break
    if n is None:
        n = int(np.max(g["cells"][...])) if g["cells"].shape[0] else 0
    geo = {dec(s) for s in g["geometry"][...]} if "geometry" in g else {"planar"}
    name = "r" if geo == {"radial"} else "x"
    lengths = np.unique(g["params/length"][...]) if g["params/length"].shape[0] else np.array([1.0])
    cells = np.unique(g["cells"][...]) if g["cells"].shape[0] else np.array([n])
    i = np.arange(n, dtype=np.float64)
    if lengths.size == 1 and cells.size == 1 and int(cells[0]) == n:
        dx = float(lengths[0]) / n
        return name, (i + 0.5) * dx, (i + 1.0) * dx, "h0", f"cell centre {name} (faces: {name}_face)"
    return (name, (i + 0.5) / n, (i + 1.0) / n, "L",
            "cell centre as a fraction of each member's length L (members/params/length); lengths or grids differ")


def _scale(parent, name, values, units, long_name, dtype=None):
    """Create or refresh the coordinate variable parent/name (a dimension scale)."""
    values = np.asarray(values) if dtype is None else np.asarray(values, dtype=dtype)
    if name in parent:
        ds = parent[name]
        if ds.shape != values.shape:
            if ds.maxshape[0] is None:
                ds.resize(values.shape)
            else:
                del parent[name]
                return _scale(parent, name, values, units, long_name, dtype)
        ds[...] = values
    else:
        kw = ({"maxshape": (None,), "chunks": (max(1, min(4096, values.shape[0] or 1)),), "fletcher32": True}
              if name == "member" else {})   # chunked: it grows with a [refine] member axis; checksummed like every chunked dataset
        ds = parent.create_dataset(name, data=values, dtype=dtype, **kw)
    ds.attrs["units"] = units
    ds.attrs["long_name"] = long_name
    if not ds.is_scale:
        ds.make_scale(name)
    return ds


def _attach(ds, *scales, units=None, long_name=None):
    for k, sc in enumerate(scales):
        if sc is None or ds.shape[k] != sc.shape[0]:
            continue
        if not ds.dims[k] or not any(s == sc for s in ds.dims[k].values()):
            for old in list(ds.dims[k].values()):
                ds.dims[k].detach_scale(old)
            ds.dims[k].attach_scale(sc)
    if units is not None:
        ds.attrs["units"] = units
    if long_name is not None:
        ds.attrs["long_name"] = long_name


def label(f) -> None:
    """Add dimension scales, coordinates and units to the open (writable) vibsand file `f`."""
    g = f["members"]
    m = int(g["done"].shape[0])
    member = _scale(f, "member", np.arange(m, dtype=np.int64), "1", "member index")
    period = _scale(f, "period", np.arange(f["obs"].shape[1], dtype=np.int64), "1",
                    "drive period k; its sample is taken at t = (k + 1 + strobe_phase) T")
    names = [dec(s) for s in f["obs"].attrs.get("columns", f.attrs.get("obs_names", []))]
    observable = _scale(f, "observable", _fixed(names), "1", "observable (column of obs)")
    observable.attrs["_Encoding"] = "utf-8"
    units = [dec(u) for u in f["obs"].attrs.get("units", [])]
    if len(units) == len(names):
        ou = _scale_free(f, "observable_units", _fixed(units))
        ou.attrs["_Encoding"] = "utf-8"
        _attach(ou, observable, long_name="units of each observable")
    _attach(f["obs"], member, period, observable, long_name="stroboscopic observables, one sample per period")
    if "periods" in f:
        _attach(f["periods"], period, units="1", long_name="drive period index k (same as /period)")
    xname, xc, xf, xu, xl = x_coordinate(f)
    x = _scale(f, xname, xc, xu, xl)
    xface = _scale(f, f"{xname}_face", xf, xu, f"face position {xname} (where v lives)")
    for name, ds in g["params"].items():
        _attach(ds, member, units=dec(ds.attrs.get("unit", SPECS[name].unit if name in SPECS else "1")),
                long_name=dec(ds.attrs.get("doc", name)))
    for ds in g.values():
        if hasattr(ds, "shape"):
            _attach(ds, member, units="1")
            if ds.dtype.kind == "S":
                ds.attrs["_Encoding"] = "utf-8"
    for name, ds in g["metrics"].items():
        _attach(ds, member, units="h0" if name in ("hmin_min",) else "1")
    if "snapshots" in f:
        s = f["snapshots"]
        sp = _scale(s, "period", s["periods"][...], "1", "drive period of each snapshot")
        _attach(s["periods"], sp, units="1", long_name="drive period of each snapshot (same as period)")
        _attach(s["h"], member, sp, x, units="h0", long_name="layer thickness h at the cell centres")
        _attach(s["v"], member, sp, xface, units="sqrt(g h0)", long_name="velocity v at the faces")
    if "final" in f:
        fi = f["final"]
        _attach(fi["h"], member, x, units="h0", long_name="layer thickness h at the end of the run")
        _attach(fi["v"], member, xface, units="sqrt(g h0)", long_name="velocity v at the end of the run")
        _attach(fi["t"], member, units="tau", long_name="time at the end of the run")
    if "ramp" in f:
        r = f["ramp"]
        lev = _scale(r, "level", np.arange(r["gamma"].shape[0], dtype=np.int64), "1", "ramp level, in order")
        for name in ("gamma", "direction", "level_start"):
            _attach(r[name], lev, units="1")
        _attach(r["amp"], member, lev, units="h0", long_name="mean amplitude over the end of each level")
        _attach(r["flat"], member, lev, units="1", long_name="1 where the member was flat at the level")
        _attach(r["onset"], member, units="1", long_name="Gamma where waves appeared (NaN: none)")
        _attach(r["decay"], member, units="1", long_name="Gamma where waves died (NaN: none)")
        if "stats" in r:
            st = r["stats"]
            npt = st["points"].shape[0]
            pt = _scale(st, "point", np.arange(npt, dtype=np.int64), "1", "parameter point (index into points)")
            sl = _scale(st, "level", np.arange(st["levels"].shape[0], dtype=np.int64), "1", "histogram level") \
                if "levels" in st else None
            for name, ds in st.items():
                if name in ("point", "level"):
                    continue
                if name == "levels":
                    _attach(ds, sl, units="1")
                elif ds.ndim == 2:
                    _attach(ds, pt, sl, units="1")
                elif ds.ndim == 1 and ds.shape[0] == npt:
                    _attach(ds, pt, units="1")


def _scale_free(parent, name, values):
    if name in parent:
        del parent[name]
    return parent.create_dataset(name, data=values)


def _fixed(strings) -> np.ndarray:
    """Fixed-width UTF-8 bytes (compared bit for bit like any dataset; ``_Encoding`` makes them str in xarray)."""
    b = [str(x).encode() for x in strings]
    return np.array(b, dtype=f"S{max([len(x) for x in b] + [1])}")
