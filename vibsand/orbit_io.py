"""Files of periodic states: the output of `vibsand shoot` and `vibsand continue`.

Both write the member layout of a run's output (docs/hdf5.md: ``/members`` with every
parameter, the grid and structural settings, a verdict, and ``/final/h``, ``/final/v``,
``/final/t``), so that ``vibsand.states.load_state`` (and with it ``[initial] kind =
"state"``, `vibsand shoot` and `vibsand continue`) reads a converged state or any point of
a branch exactly as it reads a member of a run. On top of it:

* a shoot file (root attr ``format = "vibsand-states"``) has one member, the periodic state,
  and the group ``/shoot``: ``residuals`` (iterations + 1,), ``multipliers`` (k, 2) as
  [re, im] sorted by |s|, ``neutral`` (2,), and attrs ``converged``, ``iterations``,
  ``max_multiplier``, ``stable``, ``amplitude``, ``periods``, ``reason``;
* a branch file (``format = "vibsand-branch"``) has one member per branch point and, at the
  root, ``values`` (K,) of the continued parameter (attr ``param``), ``amplitude`` (K,),
  ``stable`` (K,) uint8, ``max_multiplier`` (K,), ``multipliers`` (K, k, 2), ``arclength``
  (K,), the group ``base_params`` (one scalar per parameter of the starting state) and the
  group ``bifurcations`` with ``param`` (B,) and ``kind`` (B,) str (``vibsand.branch.
  BIFURCATION_KINDS``), ``amplitude`` (B,) and ``multiplier`` (B, 2).
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from .errors import InputError
from .params import SPECS

__all__ = ["write_states", "write_shoot", "write_branch", "read_branch"]

_STR = "S16"


def write_states(path, *, fmt: str, orbits, U, t, verdicts, attrs: dict | None = None, extra=None) -> None:
    """Write the member layout for states U (K, n) of `orbits` (one Orbit per row), atomically.

    verdicts: (K,) verdict names (a name outside vibsand.verdict.VERDICTS, e.g. "not run", is stored
    as -1). extra(f): a callback that adds the file's own groups.
    """
    import h5py

    from .store import effect_mask
    from .verdict import VERDICTS
    from .vocabulary import EFFECT_NAMES, STATUS_NAMES

    path = Path(path)
    U = np.atleast_2d(np.asarray(U, dtype=np.float64))
    k = U.shape[0]
    n = orbits[0].cells
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with h5py.File(tmp, "w") as f:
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
                g.create_dataset(name, data=np.array([val.encode()] * k, dtype=_STR))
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
            if extra is not None:
                extra(f)
        os.replace(tmp, path)
    except OSError as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise InputError("-o", str(path), f"cannot be written: {e.strerror or e}") from None


def _pairs(z) -> np.ndarray:
    z = np.asarray(z, dtype=complex)
    return np.stack([z.real, z.imag], axis=-1)


def write_shoot(path, orbit, result, verdict: str, *, top: int = 16, source: str = "") -> None:
    """One converged (or last) state of ``vibsand.shoot.newton`` and its multipliers."""
    fl = result.floquet

    def extra(f):
        g = f.create_group("shoot")
        g.create_dataset("residuals", data=np.asarray(result.residuals, dtype=np.float64))
        g.create_dataset("multipliers", data=_pairs(fl.multipliers[:top]))
        g.create_dataset("neutral", data=_pairs([fl.neutral])[0])
        for key, val in dict(converged=int(result.converged), iterations=int(result.iterations),
                             max_multiplier=fl.max_multiplier, stable=int(fl.stable), amplitude=result.amplitude,
                             periods=orbit.periods, reason=result.reason).items():
            g.attrs[key] = val

    t = (1.0 + orbit.strobe_phase) * 2.0 * np.pi / orbit.params["omega"]
    write_states(path, fmt="vibsand-states", orbits=[orbit], U=result.u[None], t=t, verdicts=[verdict],
                 attrs=dict(source=source, periods=orbit.periods), extra=extra)


def write_branch(path, orbit, branch, verdicts, *, top: int = 16, source: str = "") -> None:
    """Every point of a ``vibsand.branch.Branch`` as a member, with the branch's datasets."""
    import h5py

    pts = branch.points
    orbits = [orbit.with_param(branch.param, p.lam) for p in pts]
    k = max(1, min(top, min(p.floquet.multipliers.size for p in pts)))

    def extra(f):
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

    t = (1.0 + orbit.strobe_phase) * 2.0 * np.pi / np.array([o.params["omega"] for o in orbits])
    write_states(path, fmt="vibsand-branch", orbits=orbits, U=np.array([p.u for p in pts]), t=t, verdicts=verdicts,
                 attrs=dict(source=source, periods=orbit.periods), extra=extra)


def read_branch(path) -> dict:
    """A branch file's datasets: param, values, amplitude, stable, max_multiplier, bifurcations
    (list of {param, kind, amplitude}), base_params, stop_reason."""
    import h5py

    try:
        f = h5py.File(path, "r")
    except (OSError, ValueError) as e:
        raise InputError("branch", str(path), f"is not a readable HDF5 file ({e})") from None
    with f:
        fmt = f.attrs.get("format", "")
        fmt = fmt.decode() if isinstance(fmt, bytes) else str(fmt)
        if fmt != "vibsand-branch":
            raise InputError("branch", str(path), "is not a branch file of `vibsand continue` (format 'vibsand-branch')")
        g = f["bifurcations"]
        kinds = [k.decode() if isinstance(k, bytes) else str(k) for k in g["kind"][()]]
        out = dict(param=str(f.attrs["param"]), values=f["values"][()], amplitude=f["amplitude"][()],
                   stable=f["stable"][()].astype(bool), max_multiplier=f["max_multiplier"][()],
                   base_params={k: float(f["base_params"][k][()]) for k in f["base_params"]},
                   stop_reason=str(f.attrs.get("stop_reason", "")),
                   bifurcations=[dict(param=float(p), kind=k, amplitude=float(a))
                                 for p, k, a in zip(g["param"][()], kinds, g["amplitude"][()])])
    return out
