"""Per-member parameters: names, defaults, units and allowed ranges, validated at construction.

All quantities are dimensionless (docs/model.md, "Units"): lengths in h0, times in
tau = sqrt(h0/g), velocities in sqrt(g h0), diffusivities in h0^2/tau, rates in 1/tau.

A :class:`ParamTable` holds one column per parameter, each of shape (M,), the ensemble axis
first. :class:`LayerParams` is the same for one layer. Both are frozen and validated when
built: every bad value raises :class:`vibsand.errors.InputError` naming the field, the value
and the allowed range.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from vibsand.errors import InputError

__all__ = ["ParamSpec", "SPECS", "IC_PARAMS", "PARAM_COLUMNS", "SYMBOLS", "ParamTable", "LayerParams", "PAPER_OSCILLON", "RADIAL_OSCILLON",
           "markdown_table"]


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    lo: float | None
    hi: float | None
    lo_open: bool
    hi_open: bool
    unit: str
    doc: str

    def allowed(self) -> str:
        """The allowed range as text, e.g. "(0, inf)"."""
        left = "(" if self.lo_open else "["
        right = ")" if self.hi_open else "]"
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return f"allowed range is {left}{lo}, {hi}{right}"

    def beyond(self, x: float):
        """The end of the allowed range that x lies past (lo or hi), or None where x is allowed: continuation
        lands on it, and difference quotients step away from it."""
        if self.lo is not None and (x <= self.lo if self.lo_open else x < self.lo):
            return float(self.lo)
        if self.hi is not None and (x >= self.hi if self.hi_open else x > self.hi):
            return float(self.hi)
        return None

    def room(self, x: float) -> float:
        """The distance from x to the nearer end of the range (inf where there is none)."""
        ends = [abs(x - e) for e in (self.lo, self.hi) if e is not None]
        return min(ends) if ends else float("inf")

    def check(self, values, where: str = "") -> np.ndarray:
        """`values` as a float64 array, or InputError naming the parameter, the first bad value and the range."""
        a = np.asarray(values, dtype=np.float64)
        label = where + self.name
        bad = ~np.isfinite(a)
        if self.lo is not None:
            bad |= (a <= self.lo) if self.lo_open else (a < self.lo)
        if self.hi is not None:
            bad |= (a >= self.hi) if self.hi_open else (a > self.hi)
        if bad.any():
            idx = int(np.flatnonzero(bad.ravel())[0])
            val = a.ravel()[idx]
            suffix = f" (member {idx})" if a.size > 1 else ""
            extra = ""
            if self.name in ("D1", "D2"):
                extra = "; the model is ill-posed for D1 <= 0 or D2 <= 0 (short waves grow without bound)"
            raise InputError(label + suffix, float(val), self.allowed() + extra)
        return a


_INF = None
SPECS: dict[str, ParamSpec] = {
    s.name: s
    for s in [
        ParamSpec("gamma", 2.5, 0.0, 8.0, False, False, "1", "plate acceleration Gamma = A w^2 / g"),
        ParamSpec("omega", 1.6, 0.0, 100.0, True, False, "1", "drive frequency w sqrt(h0/g)"),
        ParamSpec("D1", 0.376, 0.0, _INF, True, False, "h0^2/tau", "height diffusion D1_0"),
        ParamSpec("D2", 0.08, 0.0, _INF, True, False, "h0^2/tau", "viscosity D2_0"),
        ParamSpec("B0", 0.1, 0.0, _INF, False, False, "1/tau", "bottom friction B0"),
        ParamSpec("B1", 19.0, 0.0, _INF, False, False, "1", "repose friction enhancement B1"),
        ParamSpec("kappa", 0.2, 0.0, _INF, True, False, "1", "repose slope scale kappa"),
        ParamSpec("eta", 6.0, 0.0, _INF, False, False, "1", "fluidization viscosity enhancement eta"),
        ParamSpec("v_f", 0.4, 0.0, _INF, True, False, "sqrt(g h0)", "fluidization velocity scale v_f"),
        ParamSpec("p1", 1.0, 0.0, 4.0, False, False, "1", "exponent of D1 = D1_0 h^p1"),
        ParamSpec("p2", 1.0, 0.0, 4.0, False, False, "1", "exponent of D2 = D2_0 h^p2"),
        ParamSpec("alpha", 1.0, 0.0, 1.0, False, False, "1", "metric exponent of a radial layer: face areas r^alpha "
                  "(1 a disk, 0 a planar layer with a mirror wall at r = 0)"),
        ParamSpec("length", 40.0, 0.0, 1.0e6, True, False, "h0", "domain length L (planar) or radius R (radial)"),
        ParamSpec("v0", 0.0, 0.0, 1.0e3, False, False, "sqrt(g h0)", "kick strength for drive = 'delta'"),
        ParamSpec("ic_amp", 0.0, 0.0, 1.0e3, False, False, "sqrt(g h0)", "peak inward velocity of the localized IC"),
        ParamSpec("ic_width", 2.0, 0.0, 1.0e6, True, False, "h0", "width of the localized IC"),
        ParamSpec("ic_depth", 0.0, 0.0, 1.0, False, True, "h0", "thinning of the layer at the IC centre"),
        ParamSpec("ic_center", 0.5, 0.0, 1.0, False, False, "L", "centre of the localized IC (planar), fraction of L"),
        ParamSpec("noise", 0.0, 0.0, 1.0, False, True, "h0", "amplitude of the seeded uniform noise on h"),
    ]
}

#: the parameters of the initial condition (a scene's [initial] table): the last ones of SPECS
IC_PARAMS = ("ic_amp", "ic_width", "ic_depth", "ic_center", "noise")

#: the columns of the kernels' per-member parameter table par[M, NPAR] (vibsand.kernels.step):
#: every parameter in SPECS order, with the IC kind's integer code (vocabulary.IC_KINDS) in
#: front of the IC parameters
PARAM_COLUMNS = (*tuple(SPECS)[:len(SPECS) - len(IC_PARAMS)], "ic_kind", *IC_PARAMS)

#: the symbol of each parameter in docs/model.md's equations
SYMBOLS = {
    "gamma": "Gamma", "omega": "omega", "D1": "D1_0", "D2": "D2_0", "B0": "B0", "B1": "B1", "kappa": "kappa",
    "eta": "eta", "v_f": "v_f", "p1": "p1", "p2": "p2", "alpha": "alpha", "length": "L (R)", "v0": "v0", "ic_amp": "a",
    "ic_width": "w", "ic_depth": "d", "ic_center": "x_c / L", "noise": "epsilon",
}


def markdown_table() -> str:
    """The parameter table of docs/model.md, generated from SPECS (tests/test_params.py keeps them equal)."""
    rows = ["| name | symbol | meaning | unit | default | allowed |", "|---|---|---|---|---|---|"]
    for name, s in SPECS.items():
        allowed = s.allowed().replace("allowed range is ", "")
        rows.append(f"| `{name}` | {SYMBOLS[name]} | {s.doc} | {s.unit} | {s.default:g} | {allowed} |")
    return "\n".join(rows)


#: The paper's Fig. 5 oscillon (docs/model.md, "The paper's oscillon").
PAPER_OSCILLON = dict(gamma=2.5, omega=1.6, D1=0.376, D2=0.08, B0=0.1, B1=19.0, kappa=0.2, eta=6.0, v_f=0.4, p1=1.0, p2=1.0)

#: The radial oscillon of docs/radial-oscillon.md: member 368 (noise seed 368) of the ensemble
#: search, weaker hysteresis than PAPER_OSCILLON, in a disk of radius 20 h0, grown from the
#: ``oscillon`` initial condition with its ic_* values.
RADIAL_OSCILLON = dict(PAPER_OSCILLON, gamma=3.115026, B1=13.668741, eta=3.186249, kappa=0.180653, ic_amp=2.173701,
                       ic_width=1.827341, ic_depth=0.247601, length=20.0, noise=0.01)


@dataclass(frozen=True)
class ParamTable:
    """Columns of per-member parameters, each (M,) float64; missing columns take defaults."""

    columns: dict = field(default_factory=dict)

    def __post_init__(self):
        cols = dict(self.columns)
        unknown = sorted(set(cols) - set(SPECS))
        if unknown:
            raise InputError("parameters." + unknown[0], cols[unknown[0]] if np.ndim(cols[unknown[0]]) == 0 else "...",
                             "unknown parameter; known: " + ", ".join(SPECS))
        sizes = {np.size(v) for v in cols.values() if np.ndim(v) > 0}
        if len(sizes) > 1:
            raise InputError("parameters", sorted(sizes), "all parameter columns must have the same length")
        m = sizes.pop() if sizes else 1
        if m < 1:
            raise InputError("parameters", 0, "need at least one member")
        out = {}
        for name, spec in SPECS.items():
            val = cols.get(name, spec.default)
            a = np.broadcast_to(np.asarray(val, dtype=np.float64), (m,)).copy() if np.ndim(val) == 0 else np.asarray(val, dtype=np.float64).ravel()
            out[name] = spec.check(a)
            out[name].setflags(write=False)
        object.__setattr__(self, "columns", out)

    @property
    def size(self) -> int:
        """The number of rows M."""
        return int(next(iter(self.columns.values())).size)

    def __len__(self):
        return self.size

    def __getitem__(self, name) -> np.ndarray:
        return self.columns[name]

    def take(self, index) -> ParamTable:
        """The rows `index` as a new table."""
        return ParamTable({k: np.asarray(v)[index] for k, v in self.columns.items()})

    def with_columns(self, **cols) -> ParamTable:
        """A new table with the given columns replaced or added."""
        new = dict(self.columns)
        new.update(cols)
        return ParamTable(new)

    @staticmethod
    def concat(tables) -> ParamTable:
        """The rows of several tables one after another."""
        return ParamTable({k: np.concatenate([t[k] for t in tables]) for k in SPECS})


@dataclass(frozen=True)
class LayerParams:
    """One layer's parameters (scalars), validated at construction."""

    gamma: float = SPECS["gamma"].default
    omega: float = SPECS["omega"].default
    D1: float = SPECS["D1"].default
    D2: float = SPECS["D2"].default
    B0: float = SPECS["B0"].default
    B1: float = SPECS["B1"].default
    kappa: float = SPECS["kappa"].default
    eta: float = SPECS["eta"].default
    v_f: float = SPECS["v_f"].default
    p1: float = SPECS["p1"].default
    p2: float = SPECS["p2"].default
    alpha: float = SPECS["alpha"].default
    length: float = SPECS["length"].default
    v0: float = SPECS["v0"].default
    ic_amp: float = SPECS["ic_amp"].default
    ic_width: float = SPECS["ic_width"].default
    ic_depth: float = SPECS["ic_depth"].default
    ic_center: float = SPECS["ic_center"].default
    noise: float = SPECS["noise"].default

    def __post_init__(self):
        for f in dataclasses.fields(self):
            val = getattr(self, f.name)
            try:
                x = float(val)
            except (TypeError, ValueError):
                raise InputError(f.name, val, "must be a real number") from None
            if not math.isfinite(x):
                raise InputError(f.name, val, "must be a finite number")
            SPECS[f.name].check(x)
            object.__setattr__(self, f.name, x)

    def table(self) -> ParamTable:
        """A one-row ParamTable of this layer's parameters."""
        return ParamTable({f.name: np.array([getattr(self, f.name)]) for f in dataclasses.fields(self)})
