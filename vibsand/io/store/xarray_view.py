"""A vibsand run file as one ``xarray.Dataset`` of its members: :func:`open_xarray` (``vibsand.open``).

Reads any run file, also one written before the netCDF labels (vibsand.io.store.labels) existed; xarray and h5py
are imported only when a file is opened (``pip install 'vibsand[xarray]'``).
"""
from __future__ import annotations

import numpy as np

from vibsand.errors import InputError
from vibsand.io.store.labels import x_coordinate
from vibsand.io.store.layout import dec, mask_effects

__all__ = ["open_xarray"]


def open_xarray(path, extra_attrs: dict | None = None):
    """An ``xarray.Dataset`` of the members of the vibsand file at `path`.

    Dimensions member, period, observable, x (or r) and x_face; variables: every parameter
    (``gamma``, ``omega``, ...), ``verdict`` (str) and ``verdict_code``, the structural settings
    (``geometry``, ``effects``, ...: str), ``seed``, ``point``, ``repeat``, ``status``, ``done``,
    the verdict metrics (``metric_<name>``), ``obs`` (member, period, observable) and one
    variable per observable (``amp``, ``d1``, ...: (member, period)), and ``h``, ``v`` (the final
    state) where the file has them. Units are in each variable's ``units`` attribute; the
    file's attributes (scene, provenance) are the Dataset's. Reads everything into memory.
    `extra_attrs` are added to the Dataset's attributes (not to the file:
    ``vibsand.run`` adds its ``run_summary``).
    """
    import h5py
    import xarray as xr

    try:
        f = h5py.File(path, "r")
    except (OSError, ValueError) as e:
        raise InputError("file", str(path), f"is not a readable HDF5 file ({' '.join(str(e).split())})") from None
    with f:
        if dec(f.attrs.get("format", "")) != "vibsand-scan":
            raise InputError("file", str(path), "is not a vibsand output (no format = 'vibsand-scan' attribute)")
        g = f["members"]
        m = int(f.attrs["n_members"])
        names = [dec(s) for s in f["obs"].attrs.get("columns", f.attrs.get("obs_names", []))]
        units = [dec(u) for u in f["obs"].attrs.get("units", [])] or ["1"] * len(names)
        verdicts = [dec(s) for s in f.attrs.get("verdict_names", [])]
        obs = f["obs"][:m]
        P = obs.shape[1]
        xname, xc, xf, xu, xl = x_coordinate(f)
        coords = {
            "member": ("member", np.arange(m), {"units": "1", "long_name": "member index"}),
            "period": ("period", np.arange(P), {"units": "1", "long_name": "drive period k"}),
            "observable": ("observable", np.array(names, dtype=object), {"units": "1"}),
            xname: (xname, xc, {"units": xu, "long_name": xl}),
            f"{xname}_face": (f"{xname}_face", xf, {"units": xu, "long_name": f"face position {xname}"}),
        }
        data = {}
        for name, ds in g["params"].items():
            data[name] = ("member", ds[:m], {"units": dec(ds.attrs.get("unit", "1")),
                                             "long_name": dec(ds.attrs.get("doc", name))})
        code = g["verdict"][:m].astype(np.int64)
        data["verdict_code"] = ("member", code, {"units": "1", "names": ", ".join(verdicts),
                                                 "long_name": "verdict code (-1: not run)"})
        data["verdict"] = ("member", np.array([verdicts[c] if 0 <= c < len(verdicts) else "not run" for c in code],
                                              dtype=object), {"long_name": "verdict"})
        for name, ds in g.items():
            if not hasattr(ds, "shape") or name == "verdict" or name == "member":
                continue
            a = ds[:m]
            if a.dtype.kind == "S":
                a = np.array([dec(s) for s in a], dtype=object)
            data[name] = ("member", a, {"units": "1"})
        if "effects" in g:
            data["effects"] = ("member", np.array([",".join(mask_effects(int(k))) for k in g["effects"][:m]],
                                                  dtype=object), {"long_name": "effects compiled in"})
        for name, ds in g["metrics"].items():
            data[f"metric_{name}"] = ("member", ds[:m], {"units": "1", "long_name": f"verdict metric {name}"})
        data["obs"] = (("member", "period", "observable"), obs, {"long_name": "stroboscopic observables"})
        for k, (name, u) in enumerate(zip(names, units)):
            key = name if name not in data and name not in coords else f"obs_{name}"
            data[key] = (("member", "period"), obs[:, :, k], {"units": u, "long_name": f"observable {name}"})
        if "final" in f:
            n = xc.size
            data["h"] = (("member", xname), f["final/h"][:m, :n], {"units": "h0", "long_name": "final h"})
            data["v"] = (("member", f"{xname}_face"), f["final/v"][:m, :n],
                         {"units": "sqrt(g h0)", "long_name": "final v"})
        attrs = {}
        for k, v in f.attrs.items():
            if isinstance(v, bytes):
                v = v.decode()
            elif isinstance(v, np.ndarray) and v.dtype.kind in "OS":
                v = [dec(s) for s in v]
            elif isinstance(v, np.generic):
                v = v.item()
            attrs[k] = v
    # the verdicts first: a Dataset's repr shows its first and last few variables only
    first = ("verdict", "verdict_code")
    data = {**{k: data[k] for k in first if k in data}, **{k: v for k, v in data.items() if k not in first}}
    return xr.Dataset(data_vars=data, coords=coords, attrs={**attrs, **(extra_attrs or {})})
