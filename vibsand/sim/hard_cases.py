"""The hard-case catalogue of the batched solver (issue 7, item 1; the table is in docs/reliability.md).

Every case is a small batch of layers pushed to an extreme (steep slopes, nearly emptied
layers, strong and period-doubled drives, exaggerated repose/fluidization, very sharp
repose, long float32 runs, fine grids). For each member :func:`run_case` records the outcome:

* ``ok``: no NaN/Inf in h or v, h >= 0 everywhere, and the relative mass drift
  max_k |M_k - M_0| / M_0 over all stroboscopic samples below the case's stated bound
  (M_0 is the mass of the initial state, summed in float64);
* or a clean per-member ``invalid`` status (non-finite, negative h, time step collapsed):
  the member is frozen, and every other member of the same batch is bit for bit what the
  same batch without the invalid members computes (checked by rerunning it).

``scripts/hard_cases.py`` runs it and prints the table; ``tests/test_hard_cases.py`` runs the
fast set in CI and the full set with --runslow.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from vibsand.kernels.observe import OBS
from vibsand.sim.params import PAPER_OSCILLON, ParamTable
from vibsand.sim.recorders import Recorder
from vibsand.sim.solver import STATUS_NAMES, Effects, Ensemble

__all__ = ["Case", "Outcome", "CASES", "run_case", "cases", "case_ensemble", "advance_case", "plateau", "thinned",
           "stack", "table"]

F32_DRIFT_PER_STEP = 1e-8   # float32: sub-ulp increments of h are lost (stagnation), ~1e-9 per step measured
F64_DRIFT = 1e-12


@dataclass
class Case:
    """One hard case: a batch of M layers sharing an effect set.

    params     columns of the ParamTable (lists of length M; scalars broadcast)
    initial    None, or a function (n_cells) -> (h, v), each (M, n_cells), for ic = "given"
    drift_bound  relative mass drift allowed for an ok member: a number, or "f32" for
                 max(1e-6, F32_DRIFT_PER_STEP * steps) (float32 round-off grows with the steps)
    expect     "ok": every member must end ok; "any": ok or a clean invalid status;
               "invalid": each member listed in `must_fail` must end invalid
    """

    name: str
    group: str
    what: str
    params: dict
    effects: Effects = field(default_factory=Effects.oscillon)
    n_cells: int = 64
    periods: int = 10
    window: int = 0               # periods per launch (0: all in one)
    precision: str = "float32"
    drive: str = "ball"
    ic: str = "oscillon"
    initial: object = None
    strobe_phase: float = 0.0
    kernel: str = "auto"          # the solver's choice: tiled where its tiles fit (CPU and CUDA), else loop
    vector_math: bool = True     # the CPU tiled kernel's libmvec calls (False: the loop kernel's bits)
    seeds: tuple | None = None
    drift_bound: object = "f32"
    expect: str = "ok"
    must_fail: tuple = ()
    slow: bool = False
    labels: tuple = ()            # one short label per member, for the table

    @property
    def m(self) -> int:
        """The number of members the case runs."""
        return ParamTable(self.params).size


@dataclass
class Outcome:
    case: str
    label: str
    status: str
    drift: float
    bound: float
    hmin: float
    vmax: float             # max |v| over the samples (NaN if none finite)
    finite: bool
    steps: int
    seconds: float          # wall time of the whole batch (kernel cache warm), not per member
    untouched: object       # True/False: others bit for bit equal without the invalid ones; None: n/a
    expected: str = "ok"    # "ok", "ok or invalid", "invalid"

    @property
    def passed(self) -> bool:
        """Whether the outcome is what the case expects."""
        if self.expected == "ok" and self.status != "ok":
            return False
        if self.expected == "invalid" and self.status == "ok":
            return False
        if self.status == "ok":
            return self.finite and self.hmin >= 0.0 and self.drift <= self.bound
        return self.untouched is not False


# -- initial conditions -------------------------------------------------------------------
def plateau(length: float, n: int, hlo: float, hhi: float, slope: float) -> np.ndarray:
    """A periodic plateau hlo -> hhi -> hlo with tanh edges, its steepest discrete slope
    max_j |h_{j+1} - h_j| / dx equal to `slope` (to 1e-9)."""
    x = (np.arange(n) + 0.5) * length / n
    dx = length / n

    def prof(w):
        return hlo + (hhi - hlo) * 0.5 * (np.tanh((x - 0.3 * length) / w) - np.tanh((x - 0.7 * length) / w))

    def steep(w):
        h = prof(w)
        return np.abs(np.diff(np.r_[h, h[0]])).max() / dx

    if steep(1e-9) < slope:
        raise ValueError(f"a slope of {slope} needs a finer grid (dx = {dx:g}, jump {hhi - hlo:g})")
    lo, hi = 1e-9, length
    for _ in range(200):
        w = 0.5 * (lo + hi)
        lo, hi = (w, hi) if steep(w) > slope else (lo, w)
    return prof(hi)


def thinned(length: float, n: int, hmin: float, width: float, drain: float) -> tuple:
    """A flat-bottomed hole h = hmin over about `width` at the centre (super-Gaussian edges),
    with an outward velocity of peak `drain` that empties it further."""
    x = (np.arange(n) + 0.5) * length / n - 0.5 * length
    xf = (np.arange(n) + 1.0) * length / n - 0.5 * length
    h = 1.0 - (1.0 - hmin) * np.exp(-((x / (0.5 * width)) ** 8))
    v = drain * np.tanh(xf / (0.25 * width)) * np.exp(-((xf / width) ** 2))
    return h, v


def stack(*pairs):
    """(h, v), each (M, N), of M (h, v) pairs."""
    return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])


# -- the catalogue ------------------------------------------------------------------------
def _paper(m, **over):
    cols = {k: [v] * m for k, v in PAPER_OSCILLON.items()}
    cols.update(length=[20.0] * m, ic_amp=[0.5] * m, ic_width=[2.0] * m, ic_depth=[0.3] * m, noise=[0.01] * m)
    for k, v in over.items():
        cols[k] = list(v) if np.ndim(v) else [v] * m
    return cols


# the landing phase of the Gamma = 2.5 drive is 5.79815 rad: start just before it, so the
# first kick hits the initial profile before diffusion has smoothed it
_LAND_25 = 5.798153 / (2 * np.pi) - 1e-6


def _slope_case(sat: bool, slopes, *, D, periods, slow=False, name=None, n=256):
    """D = (D1, D2) per unit h (height diffusion on)."""
    L = 5.0
    m = len(slopes)
    init = lambda n_: stack(*[(plateau(L, n_, 0.3, 1.7, s), np.zeros(n_)) for s in slopes])  # noqa: E731
    sat_s = "on" if sat else "off"
    return Case(
        name=name or f"slope-D{D[0]:g}-sat-{sat_s}", group="slopes",
        what=f"plateau 0.3 -> 1.7 with max h_x = {', '.join(f'{s:g}' for s in slopes)}; L = {L:g}, N = {n}, "
             f"D1 = {D[0]:g} h, D2 = {D[1]:g} h, Gamma = 2.5, starts just before a landing; saturation {sat_s}",
        params=_paper(m, length=L, D1=D[0], D2=D[1], noise=0.0),
        effects=dataclasses.replace(Effects.oscillon(), saturation=sat),
        n_cells=n, periods=periods, ic="given", initial=init, strobe_phase=_LAND_25,
        expect="ok" if sat else "any", slow=slow, labels=tuple(f"h_x={s:g}" for s in slopes),
    )


def _catalogue():
    out = []
    # slopes up to h_x = 50: with the paper's diffusion the step is smoothed within a period,
    # with weak diffusion (D = 0.01 h) it stays steep and is driven for many periods
    paper, weak = (0.376, 0.08), (0.01, 0.01)
    out += [_slope_case(True, (1, 10, 50), D=paper, periods=1),
            _slope_case(False, (1, 10, 50), D=paper, periods=1),
            _slope_case(True, (1, 10, 50), D=weak, periods=5),
            _slope_case(False, (1, 10, 50), D=weak, periods=5)]
    out += [_slope_case(True, (1, 10, 50), D=paper, periods=10, slow=True, name="slope-D0.376-sat-on-long"),
            _slope_case(False, (1, 10, 50), D=paper, periods=10, slow=True, name="slope-D0.376-sat-off-long"),
            _slope_case(True, (50, 100), D=weak, periods=20, slow=True, name="slope-D0.01-sat-on-N512", n=512),
            _slope_case(False, (50, 100), D=weak, periods=20, slow=True, name="slope-D0.01-sat-off-N512", n=512)]

    # layers thinned to h = 1e-3
    L, n = 20.0, 128
    thin_init = lambda n_: stack(thinned(L, n_, 1e-3, 4.0, 0.0), thinned(L, n_, 1e-3, 4.0, 0.5),  # noqa: E731
                                  thinned(L, n_, 1e-3, 4.0, 2.0), thinned(L, n_, 1e-3, 4.0, 0.5))
    thin = dict(length=L, gamma=[2.5, 2.5, 2.5, 3.9], noise=0.0)
    out.append(Case("thin-hole", "thin layers", "flat-bottomed hole h = 1e-3 (width 4, L = 20, N = 128), "
                    "outward drain velocity 0 / 0.5 / 2 (Gamma 2.5) and 0.5 (Gamma 3.9)",
                    params=_paper(4, **thin), n_cells=n, periods=20, ic="given", initial=thin_init,
                    labels=("drain 0", "drain 0.5", "drain 2", "drain 0.5, G3.9")))
    out.append(Case("thin-hole-f64", "thin layers", "the same holes in float64",
                    params=_paper(4, **thin), n_cells=n, periods=20, ic="given", initial=thin_init,
                    precision="float64", drift_bound=F64_DRIFT,
                    labels=("drain 0", "drain 0.5", "drain 2", "drain 0.5, G3.9")))
    out.append(Case("thin-oscillon-ic", "thin layers", "paper's oscillon IC with ic_depth = 0.999 "
                    "(centre h ~ 2e-3 at N = 128), inward velocity 0 / 1 / 3, Gamma 2.5 and 3.9",
                    params=_paper(4, gamma=[2.5, 2.5, 2.5, 3.9], ic_depth=0.999, ic_amp=[0.0, 1.0, 3.0, 1.0]),
                    n_cells=128, periods=20, labels=("amp 0", "amp 1", "amp 3", "amp 1, G3.9")))
    out.append(Case("thin-hole-long", "thin layers", "the holes over 200 periods",
                    params=_paper(4, **thin), n_cells=n, periods=200, window=50, ic="given", initial=thin_init,
                    slow=True, labels=("drain 0", "drain 0.5", "drain 2", "drain 0.5, G3.9")))

    # strong drives: period-doubled (3.73 < Gamma < 4.60), one flight in two periods
    # (4.60 < Gamma <= 6), and beyond the brief: span 4 (6.6), span 20 (7.34), chaotic (7.44).
    # With the paper's repose friction (B1 = 19) a layer relaxes to flat within ~50 periods at
    # every Gamma here; with B1 = 0 finite waves (amplitude ~ 1) persist and are driven hard.
    strong = dict(ic_amp=2.0, ic_depth=0.8, noise=0.05)
    gam = (3.9, 4.5, 4.6, 5.0, 6.0)
    out.append(Case("gamma-to-6", "strong drive", "ball drive with contact, Gamma 3.9 / 4.5 / 4.6 / 5 / 6 "
                    "(period-doubled, then one flight per two periods); B1 = 0, strong IC (amp 2, depth 0.8), N = 64",
                    params=_paper(len(gam), gamma=gam, B1=0.0, **strong), n_cells=64, periods=50, window=10,
                    expect="any", labels=tuple(f"G={g:g}" for g in gam)))
    out.append(Case("gamma-to-6-repose", "strong drive", "the same Gammas with the paper's B1 = 19",
                    params=_paper(len(gam), gamma=gam, **strong), n_cells=64, periods=50, window=10,
                    expect="any", labels=tuple(f"G={g:g}" for g in gam)))
    gam2 = (6.6, 7.34, 7.44)
    out.append(Case("gamma-long-cycle", "strong drive", "Gamma 6.6 (cycle of 4 periods), 7.34 (20 periods), "
                    "7.44 (no cycle <= 64 periods: chaotic sample); B1 = 0, strong IC, N = 64",
                    params=_paper(len(gam2), gamma=gam2, B1=0.0, **strong), n_cells=64, periods=50, window=10,
                    expect="any", labels=tuple(f"G={g:g}" for g in gam2)))
    gam3 = (3.9, 4.5, 4.6, 5.0, 6.0, 6.6, 7.34, 7.44)
    out.append(Case("gamma-long", "strong drive", "all of them over 1000 periods, B1 = 0, strong IC, N = 128",
                    params=_paper(len(gam3), gamma=gam3, B1=0.0, **strong), n_cells=128, periods=1000, window=100,
                    expect="any", slow=True, labels=tuple(f"G={g:g}" for g in gam3)))

    # eta and B1 at 10x the paper's values
    ex = dict(gamma=[2.5, 2.5, 2.5, 3.9, 3.9], eta=[60.0, 6.0, 60.0, 60.0, 60.0], B1=[19.0, 190.0, 190.0, 190.0, 190.0],
              ic_amp=[0.5, 0.5, 0.5, 0.5, 2.0])
    ex_labels = ("eta 60", "B1 190", "both", "both, G3.9", "both, G3.9, amp 2")
    out.append(Case("eta-B1-10x", "10x repose/fluidization", "eta = 60 and/or B1 = 190, Gamma 2.5 and 3.9, N = 64",
                    params=_paper(5, **ex), n_cells=64, periods=20, labels=ex_labels))
    out.append(Case("eta-B1-10x-long", "10x repose/fluidization", "the same over 500 periods",
                    params=_paper(5, **ex), n_cells=64, periods=500, window=100, slow=True, labels=ex_labels))

    # kappa down to 0.01
    kp = dict(kappa=[0.2, 0.05, 0.01, 0.01, 0.01], gamma=[2.5, 2.5, 2.5, 3.9, 2.5], B1=[19.0, 19.0, 19.0, 19.0, 190.0])
    kp_labels = ("kappa 0.2", "kappa 0.05", "kappa 0.01", "kappa 0.01, G3.9", "kappa 0.01, B1 190")
    out.append(Case("kappa-0.01", "sharp repose", "kappa = 0.2 / 0.05 / 0.01, Gamma 2.5 and 3.9, N = 64",
                    params=_paper(5, **kp), n_cells=64, periods=20, labels=kp_labels))
    out.append(Case("kappa-0.01-long", "sharp repose", "the same over 500 periods, N = 128",
                    params=_paper(5, **kp), n_cells=128, periods=500, window=100, slow=True, labels=kp_labels))

    # long float32 runs
    lg = dict(gamma=[2.5, 3.9, 2.5, 3.0], ic_amp=[0.5, 0.5, 2.0, 1.0], ic_depth=[0.3, 0.3, 0.9, 0.5], noise=[0.01, 0.01, 0.05, 0.02])
    lg_labels = ("G2.5", "G3.9", "G2.5 deep IC", "G3.0")
    out.append(Case("long-1e3-f32", "long runs", "10^3 periods in float32, N = 32, windows of 100 periods",
                    params=_paper(4, **lg), n_cells=32, periods=1000, window=100, labels=lg_labels))
    out.append(Case("long-1e4-f32", "long runs", "10^4 periods in float32, N = 64, windows of 1000 periods",
                    params=_paper(4, **lg), n_cells=64, periods=10000, window=1000, slow=True, labels=lg_labels))

    # clean per-member invalid status: absurd inputs in a batch of sound ones (the scheme keeps
    # every physical case above bounded, so these are made to fail): a diffusivity whose
    # stability limit is below the time-step floor, and an initial velocity of 1e30
    Lx, nx = 20.0, 64

    def extreme_init(n_):
        x = (np.arange(n_) + 0.5) * Lx / n_
        h = 1.0 + 0.3 * np.sin(2 * np.pi * x / Lx)
        v = np.zeros(n_)
        vb = v.copy()
        vb[n_ // 3] = 1e30
        return np.stack([h, h, h, h]), np.stack([v, v, v, vb])

    out.append(Case("invalid-members", "invalid", "4 members, Gamma 2.5: sound, D1 = 1e13 (stability limit below the "
                    "time-step floor), sound with eta = 60, v = 1e30 in one cell of the initial state",
                    params=_paper(4, length=Lx, D1=[0.376, 1e13, 0.376, 0.376], eta=[6.0, 6.0, 60.0, 6.0]),
                    n_cells=nx, periods=10, window=5, ic="given", initial=extreme_init, expect="invalid", must_fail=(1, 3),
                    labels=("sound", "D1 = 1e13", "sound, eta 60", "v = 1e30")))

    # grids from 32 to 4096 cells (L = 20, so dx from 0.625 down to 0.0049)
    for n_, per, slow in ((32, 5, False), (128, 5, False), (512, 2, False), (1024, 1, False),
                          (2048, 1, True), (4096, 1, True)):
        out.append(Case(f"grid-{n_}", "grids", f"N = {n_} (dx = {20.0 / n_:.3g}), Gamma 2.5 and 3.9, oscillon IC",
                        params=_paper(2, gamma=[2.5, 3.9], ic_amp=1.0, ic_depth=0.5), n_cells=n_, periods=per,
                        slow=slow, labels=("G2.5", "G3.9")))
    return out


CASES = _catalogue()


def cases(*, slow: bool = False, only: str | None = None):
    """The hard cases to run: the slow ones only with `slow`, and only those whose name contains `only`."""
    return [c for c in CASES if (slow or not c.slow) and (only is None or only in c.name)]


# -- running ------------------------------------------------------------------------------
def case_ensemble(case: Case, index, device: str) -> Ensemble:
    """The members `index` of `case` as one Ensemble on `device`, each with its own seed and initial state."""
    pt = ParamTable(case.params).take(np.asarray(index))
    seeds = np.arange(case.m) if case.seeds is None else np.asarray(case.seeds)
    initial = None
    if case.initial is not None:
        h, v = case.initial(case.n_cells)
        initial = (h[index], v[index])
    return Ensemble(pt, effects=case.effects, n_cells=case.n_cells, seeds=seeds[index], drive=case.drive,
                    precision=case.precision, device=device, ic=case.ic, initial=initial,
                    strobe_phase=case.strobe_phase, kernel=case.kernel, vector_math=case.vector_math)


class _Frozen(Recorder):
    """After each window: did every member that was invalid before it take no step in it?"""

    def __init__(self, m: int):
        self.ok, self.bad_before = True, np.zeros(m, dtype=bool)

    def record(self, ensemble, window, done):
        self.ok &= bool(np.all(window.steps[self.bad_before] == 0))   # an invalid member never steps again
        self.bad_before = window.status != 0


def advance_case(ens: Ensemble, case: Case):
    """Run the case; returns (obs (M, P, NOBS), frozen_ok)."""
    frozen = _Frozen(ens.m)
    w = ens.run(case.periods, periods_per_launch=case.window or case.periods, recorders=[frozen])
    return w.obs, frozen.ok


def _load(ens: Ensemble, device: str):
    ens.step_kernel.module.load(ens.wp.get_device(device))


def run_case(case: Case, device: str = "cpu", *, check_untouched: bool = True):
    """Run one case; returns (outcomes per member, details dict)."""
    m = case.m
    idx = np.arange(m)
    ens = case_ensemble(case, idx, device)
    _load(ens, device)                         # compile outside the timing
    h0, _ = ens.state()
    dx = ParamTable(case.params)["length"] / case.n_cells
    m0 = h0.astype(np.float64).sum(axis=1) * dx
    t0 = time.perf_counter()
    obs, frozen_ok = advance_case(ens, case)
    seconds = time.perf_counter() - t0
    h, v = ens.state()
    status = ens.status.numpy().copy()
    mass = obs[:, :, OBS["mass"]]
    fin = np.isfinite(mass)
    drift = np.array([np.max(np.abs(mass[i, fin[i]] - m0[i]) / m0[i]) if fin[i].any() else np.nan for i in idx])
    vmax = np.array([np.max(obs[i, fin[i], OBS["vmax"]]) if fin[i].any() else np.nan for i in idx])
    hmin_obs = np.array([np.min(obs[i, fin[i], OBS["hmin"]]) if fin[i].any() else np.nan for i in idx])
    finite = np.isfinite(h).all(axis=1) & np.isfinite(v).all(axis=1)
    hmin = np.minimum(np.nanmin(np.where(np.isfinite(h), h, np.inf), axis=1).astype(np.float64),
                      np.where(np.isfinite(hmin_obs), hmin_obs, np.inf))
    hmin = np.minimum(hmin, h0.min(axis=1))
    steps = ens.total_steps.copy()
    bad = status != 0
    untouched = None
    if check_untouched and bad.any() and not bad.all():
        good = idx[~bad]
        ref = case_ensemble(case, good, device)
        obs_r, _ = advance_case(ref, case)
        hr, vr = ref.state()
        untouched = bool(np.array_equal(hr, h[good]) and np.array_equal(vr, v[good])
                         and np.array_equal(obs_r, obs[good], equal_nan=True)
                         and np.array_equal(ref.total_steps, steps[good]) and frozen_ok)
    elif bad.any():
        untouched = frozen_ok
    outs = []
    labels = case.labels or tuple(str(i) for i in idx)
    for i in idx:
        bound = case.drift_bound
        if bound == "f32":
            bound = max(1e-6, F32_DRIFT_PER_STEP * float(steps[i]))
        if case.expect == "invalid":
            expected = "invalid" if i in case.must_fail else "ok"
        else:
            expected = "ok or invalid" if case.expect == "any" else "ok"
        outs.append(Outcome(case=case.name, label=labels[i], status=STATUS_NAMES.get(int(status[i]), str(status[i])),
                            drift=float(drift[i]), bound=float(bound), hmin=float(hmin[i]), vmax=float(vmax[i]), finite=bool(finite[i]),
                            steps=int(steps[i]), seconds=seconds, untouched=untouched if bad[i] else None,
                            expected=expected))
    details = dict(obs=obs, h=h, v=v, status=status, steps=steps, frozen_ok=frozen_ok, seconds=seconds)
    return outs, details


# -- table --------------------------------------------------------------------------------
def _fmt(o: Outcome) -> list:
    un = "" if o.untouched is None else ("others bit-identical" if o.untouched else "OTHERS CHANGED")
    return [o.case, o.label, o.status, f"{o.drift:.1e}", f"{o.bound:.0e}", f"{o.hmin:.2e}", f"{o.vmax:.3g}", str(o.steps),
            f"{o.seconds:.1f}", un, "pass" if o.passed else "FAIL"]


HEAD = ["case", "member", "status", "mass drift", "bound", "min h", "max |v|", "steps", "batch s", "invalid: others", "verdict"]


def table(outcomes, markdown=False) -> str:
    """The outcomes as a text table (or Markdown with `markdown`)."""
    rows = [HEAD] + [_fmt(o) for o in outcomes]
    if markdown:
        lines = ["| " + " | ".join(r) + " |" for r in rows]
        lines.insert(1, "|" + "---|" * len(HEAD))
        return "\n".join(lines)
    widths = [max(len(r[k]) for r in rows) for k in range(len(HEAD))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in rows)
