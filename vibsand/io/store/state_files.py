"""The layout of the files of states (vibsand.io.orbit_io writes them, through vibsand.io.writer): the member
layout of a run's output for given states (:func:`write_states_file`) and the groups of a shoot, branch or fold
file (:func:`put_shoot`, :func:`put_branch`, :func:`put_fold`; read back by :func:`read_branch_file`,
:func:`read_fold_file`).
"""
from __future__ import annotations

import json

import numpy as np

from vibsand.io.store.layout import STR, dec, effect_mask
from vibsand.sim.params import SPECS
from vibsand.vocabulary import EFFECT_NAMES, STATUS_NAMES, VERDICTS

__all__ = ["write_states_file", "put_shoot", "put_branch", "read_branch_file", "put_fold", "read_fold_file"]


def write_states_file(f, *, fmt: str, orbits, U, t, verdicts, attrs: dict | None = None) -> None:
    """The member layout for states U (K, n) of `orbits` into the new, open h5py File `f` (vibsand.io.orbit_io)."""
    U = np.atleast_2d(np.asarray(U, dtype=np.float64))
    k = U.shape[0]
    n = orbits[0].cells
    a = f.attrs
    a["format"] = fmt
    a["format_version"] = 1
    a["n_members"] = k
    a["verdict_names"] = list(VERDICTS)
    a["effect_names"] = list(EFFECT_NAMES)
    a["status_names"] = json.dumps({str(c): v for c, v in STATUS_NAMES.items()})
    a["strobe_phase"] = orbits[0].strobe_phase
    for key, val in (attrs or {}).items():
        a[key] = val
    g = f.create_group("members")
    gp = g.create_group("params")
    for name, spec in SPECS.items():
        d = gp.create_dataset(name, data=np.array([o.params.get(name, spec.default) for o in orbits]))
        d.attrs["unit"] = spec.unit
        d.attrs["doc"] = spec.doc
    o0 = orbits[0]
    g.create_dataset("cells", data=np.full(k, n, dtype=np.int32))
    g.create_dataset("effects", data=np.full(k, effect_mask(o0.effects.enabled), dtype=np.int32)).attrs["bits"] = \
        list(EFFECT_NAMES)
    for name, val in (("geometry", o0.effects.geometry), ("boundary", o0.effects.boundary),
                      ("drive", o0.drive), ("precision", "float64"), ("ic_kind", "given")):
        g.create_dataset(name, data=np.array([val.encode()] * k, dtype=STR))
    g.create_dataset("seed", data=np.zeros(k, dtype=np.int64))
    g.create_dataset("done", data=np.ones(k, dtype=np.uint8))
    g.create_dataset("status", data=np.zeros(k, dtype=np.int32))
    codes = np.array([VERDICTS.index(v) if v in VERDICTS else -1 for v in verdicts], dtype=np.int8)
    g.create_dataset("verdict", data=codes).attrs["names"] = list(VERDICTS)
    gf = f.create_group("final")
    h, v = zip(*(o.unpack(u) for o, u in zip(orbits, U)))
    gf.create_dataset("h", data=np.array(h))
    gf.create_dataset("v", data=np.array(v))
    gf.create_dataset("t", data=np.broadcast_to(np.asarray(t, dtype=np.float64), (k,)))


def _pairs(z) -> np.ndarray:
    z = np.asarray(z, dtype=complex)
    return np.stack([z.real, z.imag], axis=-1)


def put_shoot(f, orbit, result, top: int) -> None:
    """The group ``/shoot`` of a shoot file: residuals, multipliers, neutral, and the Newton run's attributes."""
    fl = result.floquet
    g = f.create_group("shoot")
    g.create_dataset("residuals", data=np.asarray(result.residuals, dtype=np.float64))
    g.create_dataset("multipliers", data=_pairs(fl.multipliers[:top]))
    g.create_dataset("neutral", data=_pairs([fl.neutral])[0])
    for key, val in dict(converged=int(result.converged), iterations=int(result.iterations),
                         max_multiplier=fl.max_multiplier, stable=int(fl.stable), amplitude=result.amplitude,
                         periods=orbit.periods, reason=result.reason).items():
        g.attrs[key] = val


def put_branch(f, orbit, branch, k: int) -> None:
    """A branch file's own datasets (values, amplitude, stable, multipliers, base_params, bifurcations)."""
    import h5py

    pts = branch.points
    f.attrs["param"] = branch.param
    f.attrs["stop_reason"] = branch.stop_reason
    f.create_dataset("values", data=branch.values).attrs["param"] = branch.param
    f.create_dataset("amplitude", data=branch.amplitude)
    f.create_dataset("stable", data=branch.stable.astype(np.uint8))
    f.create_dataset("max_multiplier", data=np.array([p.floquet.max_multiplier for p in pts]))
    f.create_dataset("multipliers", data=np.array([_pairs(p.floquet.multipliers[:k]) for p in pts]))
    f.create_dataset("arclength", data=np.array([p.s for p in pts]))
    gb = f.create_group("base_params")
    for name, val in orbit.params.items():
        gb.create_dataset(name, data=float(val))
    g = f.create_group("bifurcations")
    bif = branch.bifurcations
    g.create_dataset("param", data=np.array([b["param"] for b in bif], dtype=np.float64))
    g.create_dataset("kind", data=np.array([b["kind"] for b in bif], dtype=object),
                     dtype=h5py.string_dtype())
    g.create_dataset("amplitude", data=np.array([b["amplitude"] for b in bif], dtype=np.float64))
    mult = [b["multiplier"] if isinstance(b["multiplier"], list) else [np.nan, np.nan] for b in bif]
    g.create_dataset("multiplier", data=np.array(mult, dtype=np.float64).reshape(len(bif), 2))


def read_branch_file(f) -> dict:
    """A branch file's datasets: param, values, amplitude, stable, max_multiplier, bifurcations
    (list of {param, kind, amplitude}), base_params, stop_reason
    (max_multiplier and the bifurcations' amplitude: None and NaN where a file lacks them)."""
    g = f["bifurcations"]
    kinds = [dec(k) for k in g["kind"][()]]
    bp = g["param"][()]
    ba = g["amplitude"][()] if "amplitude" in g else np.full(len(kinds), np.nan)
    return dict(param=dec(f.attrs["param"]), values=f["values"][()], amplitude=f["amplitude"][()],
                stable=f["stable"][()].astype(bool),
                max_multiplier=f["max_multiplier"][()] if "max_multiplier" in f else None,
                base_params={k: float(f["base_params"][k][()]) for k in f["base_params"]},
                stop_reason=dec(f.attrs.get("stop_reason", "")),
                bifurcations=[dict(param=float(p), kind=k, amplitude=float(a)) for p, k, a in zip(bp, kinds, ba)])


def put_fold(f, orbit, curve, k: int) -> None:
    """A fold file's own datasets: values, values2 (the two parameters), amplitude, stable,
    max_multiplier, multipliers, arclength, sigma, c2, base_params and the group cusps."""
    pts = curve.points
    for key, val in (("kind", curve.kind), ("param", curve.param), ("param2", curve.param2),
                     ("stop_reason", curve.stopped), ("launches", int(curve.launches))):
        f.attrs[key] = val
    f.create_dataset("values", data=np.array([p.a for p in pts])).attrs["param"] = curve.param
    f.create_dataset("values2", data=np.array([p.b for p in pts])).attrs["param"] = curve.param2
    f.create_dataset("amplitude", data=np.array([p.amplitude for p in pts]))
    f.create_dataset("stable", data=np.array([p.stable for p in pts], dtype=np.uint8))
    f.create_dataset("max_multiplier", data=np.array([p.floquet.max_multiplier for p in pts]))
    f.create_dataset("multipliers", data=np.array([_pairs(p.floquet.multipliers[:k]) for p in pts]))
    f.create_dataset("arclength", data=np.array([p.s for p in pts]))
    f.create_dataset("sigma", data=np.array([p.sigma for p in pts]))
    f.create_dataset("c2", data=np.array([p.c2 for p in pts]))
    gb = f.create_group("base_params")
    for name, val in orbit.params.items():
        gb.create_dataset(name, data=float(val))
    g = f.create_group("cusps")
    g.create_dataset("param", data=np.array([c["param"] for c in curve.cusps], dtype=np.float64))
    g.create_dataset("param2", data=np.array([c["param2"] for c in curve.cusps], dtype=np.float64))
    g.create_dataset("extrapolated", data=np.array([bool(c.get("extrapolated")) for c in curve.cusps], dtype=np.uint8))


def read_fold_file(f) -> dict:
    """A fold file's datasets: kind, param, param2, values, values2, amplitude, stable, max_multiplier,
    c2, base_params, stop_reason, cusps (list of {param, param2, extrapolated})."""
    g = f["cusps"]
    cusps = [dict(param=float(a), param2=float(b), extrapolated=bool(e))
             for a, b, e in zip(g["param"][()], g["param2"][()], g["extrapolated"][()])]
    return dict(kind=dec(f.attrs["kind"]), param=dec(f.attrs["param"]), param2=dec(f.attrs["param2"]),
                values=f["values"][()], values2=f["values2"][()], amplitude=f["amplitude"][()],
                stable=f["stable"][()].astype(bool), max_multiplier=f["max_multiplier"][()], c2=f["c2"][()],
                base_params={k: float(f["base_params"][k][()]) for k in f["base_params"]},
                stop_reason=dec(f.attrs.get("stop_reason", "")), cusps=cusps)
