"""Gamma ramps for hysteresis (scene table ``[ramp]``): onset and decay Gamma of each member.

Every member of a ramp scene runs the same Gamma sequence (its other parameters and seed are
its own): Gamma goes up from ``gamma_min`` to ``gamma_max`` and then (``down = true``, the
default) back down, holding each level for a dwell of K periods.

    mode = "steps"       levels linspace(gamma_min, gamma_max, n), n = round(span/step) + 1
                         (or ``levels = n``), each held ``dwell`` periods
    mode = "continuous"  a slow continuous ramp of ``rate`` dGamma per period, realised as
                         levels ``rate * update_every`` apart held ``update_every`` periods
                         each (the drive schedule is recomputed at every level)

``reinject_noise = true`` (the default) adds the member's seeded initial noise again at the start
of every level after the first (``Ensemble.perturb(noise, salt=level index)``: the scene's
``noise`` amplitude, mass-neutral, a different but reproducible draw per level and seed).
Without it the initial noise decays while the layer is stable and an unstable level has to
regrow the pattern from whatever is left (round-off in float32, where no onset appears at
all); with it every level starts from the same perturbation amplitude, so the onset is a
property of the level's Gamma and the dwell, not of the ramp's history of decay.

At the end of each level the member is *flat* when its amplitude (max h - min h) stayed below
the verdict threshold ``flat_amp`` over the level's last L = min(verdict.last, dwell) periods;
``amp`` of the level is the mean amplitude over those periods.

    onset  Gamma of the first level on the way up where the member is not flat (NaN: never)
    decay  Gamma of the first level on the way down where it is flat again, for a member that
           was not flat at the top (NaN otherwise, or if it never comes back to flat)

Statistics over seeds group the members by parameter point (members that differ only in the
seed): count, mean, standard deviation, min and max of onset and decay, and histograms over
the ramp's levels.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vibsand.errors import InputError
from vibsand.scan.schema import RAMP_MAX_LEVELS as MAX_LEVELS
from vibsand.scan.schema import RampTable, validate

__all__ = ["RampSpec", "step_summary", "onset_decay", "seed_stats"]



@dataclass(frozen=True)
class RampSpec:
    mode: str
    gamma_min: float
    gamma_max: float
    dwell: int
    down: bool
    gammas: tuple         # the level values, in order (up, then down)
    direction: tuple      # +1 on the way up (the top level included), -1 on the way down
    reinject_noise: bool = True  # add the seeded initial noise again at every level after the first

    @property
    def n_levels(self) -> int:
        """The number of Gamma levels (up and down)."""
        return len(self.gammas)

    @property
    def periods(self) -> int:
        """The ramp's length in drive periods: levels x dwell."""
        return self.n_levels * self.dwell

    def level_starts(self) -> np.ndarray:
        """The period at which each level starts (n_levels,)."""
        return np.arange(self.n_levels, dtype=np.int64) * self.dwell

    @classmethod
    def from_dict(cls, d, where: str = "ramp") -> RampSpec:
        """The ramp of a ``[ramp]`` table (validated here)."""
        return cls.from_table(validate(RampTable, d, where), where)

    @classmethod
    def from_table(cls, t, where: str = "ramp") -> RampSpec:
        """The ramp of a validated ``[ramp]`` table (vibsand.scan.schema.RampTable): its levels and dwell."""
        g0, g1 = t.gamma_min, t.gamma_max
        if not g1 > g0:
            raise InputError(f"{where}.gamma_max", g1, f"must be greater than gamma_min = {g0!r}")
        span = g1 - g0
        if t.mode == "steps":
            for k in ("rate", "update_every"):
                if t.given(k):
                    raise InputError(f"{where}.{k}", getattr(t, k), 'only for mode = "continuous"')
            if not t.given("dwell"):
                raise InputError(f"{where}.dwell", None, "missing: periods held at each level")
            dwell = t.dwell
            if t.given("step") == t.given("levels"):
                raise InputError(f"{where}.step", t.step, "give exactly one of step (Gamma spacing) or levels (count)")
            if t.given("step"):
                if t.step > span:
                    raise InputError(f"{where}.step", t.step, f"allowed range is (0, {span:g}] (gamma_max - gamma_min)")
                ratio = span / t.step
                if ratio > MAX_LEVELS:
                    raise InputError(f"{where}.step", t.step, f"gives more than {MAX_LEVELS} levels")
                n = int(round(ratio)) + 1
            else:
                n = t.levels
        else:
            for k in ("step", "levels", "dwell"):
                if t.given(k):
                    raise InputError(f"{where}.{k}", getattr(t, k), 'only for mode = "steps" (continuous uses rate '
                                     "and update_every)")
            if not t.given("rate"):
                raise InputError(f"{where}.rate", None, "missing: dGamma per drive period")
            if t.rate > span:
                raise InputError(f"{where}.rate", t.rate, f"allowed range is (0, {span:g}] (gamma_max - gamma_min)")
            dwell = t.update_every
            step = t.rate * dwell
            if step > span:
                raise InputError(f"{where}.rate", t.rate, "rate * update_every exceeds gamma_max - gamma_min")
            if span / step > MAX_LEVELS:
                raise InputError(f"{where}.rate", t.rate, f"gives more than {MAX_LEVELS} levels")
            n = int(round(span / step)) + 1
        down, reinject = t.down, t.reinject_noise
        up = np.linspace(g0, g1, n)
        up[0], up[-1] = g0, g1
        levels = list(up)
        dirs = [1] * n
        if down:
            levels += list(up[::-1][1:])
            dirs += [-1] * (n - 1)
        if len(levels) * dwell > 10**8:
            raise InputError(where, f"{len(levels)} levels x {dwell} periods", "a ramp of more than 1e8 periods")
        return cls(mode=t.mode, gamma_min=g0, gamma_max=g1, dwell=dwell, down=down,
                   gammas=tuple(float(g) for g in levels), direction=tuple(dirs), reinject_noise=reinject)


def step_summary(amp, spec: RampSpec, last: int, flat_amp: float):
    """Per level: mean amplitude and the flat flag over its last L = min(last, dwell) periods.

    amp: (M, P) stroboscopic amplitude, P = spec.periods. Returns amp_level (M, n) float64 and
    flat_level (M, n) bool (False where the samples are not finite).
    """
    amp = np.asarray(amp, dtype=np.float64)
    m = amp.shape[0]
    n, dw = spec.n_levels, spec.dwell
    if amp.shape[1] != n * dw:
        raise ValueError(f"amp has {amp.shape[1]} periods, the ramp {n * dw}")
    L = max(1, min(int(last), dw))
    a = amp.reshape(m, n, dw)[:, :, dw - L:]
    ok = np.isfinite(a).all(axis=2)
    with np.errstate(all="ignore"):
        amp_level = np.where(ok, a.mean(axis=2), np.nan)
        flat_level = ok & (np.where(ok, a.max(axis=2), np.inf) < flat_amp)
    return amp_level, flat_level


def onset_decay(flat_level, gammas, direction):
    """onset (M,) and decay (M,) Gamma from the per-level flat flags (see the module docstring).

    A level whose samples are not finite counts as neither flat nor excited: an invalid member
    gets NaN from the level it went bad.
    """
    flat = np.asarray(flat_level, dtype=bool)
    g = np.asarray(gammas, dtype=np.float64)
    dirs = np.asarray(direction)
    m = flat.shape[0]
    up = np.flatnonzero(dirs > 0)
    dn = np.flatnonzero(dirs < 0)
    onset = np.full(m, np.nan)
    decay = np.full(m, np.nan)
    if up.size:
        excited = ~flat[:, up]
        has = excited.any(axis=1)
        first = np.argmax(excited, axis=1)
        onset[has] = g[up][first[has]]
    if dn.size and up.size:
        top = up[-1]
        was_up = ~flat[:, top]
        back = flat[:, dn]
        has = back.any(axis=1) & was_up
        first = np.argmax(back, axis=1)
        decay[has] = g[dn][first[has]]
    return onset, decay


def onset_decay_valid(onset, decay, status):
    """Drop (NaN) the onset/decay of members that went invalid."""
    bad = np.asarray(status) != 0
    return np.where(bad, np.nan, onset), np.where(bad, np.nan, decay)


def seed_stats(onset, decay, point, gammas):
    """Statistics over seeds per parameter point.

    Returns {"points": (P,) point ids, "n": (P,), "onset_mean", "onset_std", "onset_min",
    "onset_max", "onset_count" (members with an onset), and the same for decay;
    "levels": the sorted distinct level values, "onset_hist" / "decay_hist": (P, n_levels)
    counts of members whose onset / decay is that level}.
    """
    onset = np.asarray(onset, dtype=np.float64)
    decay = np.asarray(decay, dtype=np.float64)
    point = np.asarray(point)
    pts = np.unique(point)
    levels = np.unique(np.asarray(gammas, dtype=np.float64))
    out = {"points": pts, "n": np.zeros(pts.size, dtype=np.int64), "levels": levels}
    for name in ("onset", "decay"):
        for stat in ("mean", "std", "min", "max"):
            out[f"{name}_{stat}"] = np.full(pts.size, np.nan)
        out[f"{name}_count"] = np.zeros(pts.size, dtype=np.int64)
        out[f"{name}_hist"] = np.zeros((pts.size, levels.size), dtype=np.int64)
    for j, p in enumerate(pts):
        sel = point == p
        out["n"][j] = int(sel.sum())
        for name, val in (("onset", onset), ("decay", decay)):
            x = val[sel]
            x = x[np.isfinite(x)]
            out[f"{name}_count"][j] = x.size
            if x.size:
                out[f"{name}_mean"][j] = x.mean()
                out[f"{name}_std"][j] = x.std(ddof=1) if x.size > 1 else 0.0
                out[f"{name}_min"][j] = x.min()
                out[f"{name}_max"][j] = x.max()
                idx = np.searchsorted(levels, x)
                idx = np.clip(idx, 0, levels.size - 1)
                np.add.at(out[f"{name}_hist"][j], idx, 1)
    return out
