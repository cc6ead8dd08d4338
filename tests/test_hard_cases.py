"""Hard cases of the batched solver (issue 7, item 1; table in docs/reliability.md).

The catalogue lives in vibsand.sim.hard_cases (scripts/hard_cases.py runs it on its own, with --device).
Every case is a small batch pushed to an extreme; each member must either end ok (no
NaN/Inf, h >= 0, mass drift under the case's stated bound) or end in a clean per-member
invalid status that leaves the other members bit for bit what the batch without it
computes. CI runs the fast set; --runslow adds the long ones (10^4 periods, 4096 cells).
"""
import dataclasses

import numpy as np
import pytest

from vibsand.sim import hard_cases as hc
from vibsand.sim.params import ParamTable
from vibsand.theory.drive import EV_KICK, EV_TAKEOFF, ball_schedule, window_events

pytestmark = pytest.mark.heavy  # compiles kernels or runs whole scripts/scenes: left out by -m "not heavy"

FAST = [c for c in hc.CASES if not c.slow]
SLOW = [c for c in hc.CASES if c.slow]


def _check(case):
    outs, det = hc.run_case(case)
    h, v, status = det["h"], det["v"], det["status"]
    assert det["frozen_ok"], "an invalid member took steps after it was flagged"
    for i, o in enumerate(outs):
        where = f"{case.name} / {o.label}"
        if o.status == "ok":
            assert np.all(np.isfinite(h[i])) and np.all(np.isfinite(v[i])), where
            assert np.all(h[i] >= 0.0) and o.hmin >= 0.0, where
            assert o.drift <= o.bound, f"{where}: mass drift {o.drift:.3g} > {o.bound:.3g}"
        else:
            assert status[i] in (1, 2, 3), where
            assert o.untouched is True, f"{where}: the other members changed"
        if case.expect == "ok":
            assert o.status == "ok", where
        if case.expect == "invalid":
            assert (o.status != "ok") == (i in case.must_fail), where
    return outs


@pytest.mark.parametrize("case", FAST, ids=lambda c: c.name)
def test_hard_case(case):
    _check(case)


@pytest.mark.slow
@pytest.mark.parametrize("case", SLOW, ids=lambda c: c.name)
def test_hard_case_full(case):
    _check(case)


def test_the_catalogue_covers_the_brief():
    """Slopes to 50, h to 1e-3, Gamma to 6, 10x eta and B1, kappa 0.01, 10^4 float32 periods, 32..4096 cells."""
    slopes = [c for c in hc.CASES if c.group == "slopes"]
    for c in slopes:
        h, _ = c.initial(c.n_cells)
        dx = c.params["length"][0] / c.n_cells
        hx = np.abs(np.diff(np.concatenate([h, h[:, :1]], axis=1), axis=1)).max(axis=1) / dx
        assert hx.max() >= 50.0 - 1e-6
    assert {c.effects.saturation for c in slopes} == {True, False}
    thin = [c for c in hc.CASES if c.group == "thin layers" and c.initial is not None]
    assert min(c.initial(c.n_cells)[0].min() for c in thin) <= 1.0001e-3
    gam = np.concatenate([c.params["gamma"] for c in hc.CASES if c.group == "strong drive"])
    assert gam.max() >= 6.0 and np.any((gam > 3.73) & (gam < 4.6))
    pars = [ParamTable(c.params) for c in hc.CASES]
    assert max(p["eta"].max() for p in pars) >= 60.0 and max(p["B1"].max() for p in pars) >= 190.0
    assert min(p["kappa"].min() for p in pars) <= 0.01
    assert max(c.periods for c in hc.CASES if c.precision == "float32") >= 10_000
    assert max(c.periods for c in FAST if c.precision == "float32") >= 1000
    ns = {c.n_cells for c in hc.CASES if c.group == "grids"}
    assert min(ns) == 32 and max(ns) == 4096 and 4096 not in {c.n_cells for c in FAST}


def _small(case, n, periods):
    """The same case on a smaller grid (and domain, for the slope case) for the kernel comparison."""
    kw = dict(n_cells=n, periods=periods, window=max(1, periods // 2))
    if case.group == "slopes":
        length = 0.5        # dx = 0.0156 at N = 32: a slope of 50 needs a jump of 0.78 per cell
        cols = dict(case.params, length=[length] * case.m)
        kw.update(params=cols, initial=lambda n_: hc.stack(*[(hc.plateau(length, n_, 0.3, 1.7, s), np.zeros(n_)) for s in (1, 10, 50)]))
    return dataclasses.replace(case, **kw)


@pytest.mark.parametrize("name", ["slope-D0.01-sat-on", "thin-hole", "gamma-to-6", "eta-B1-10x", "kappa-0.01", "invalid-members"])
def test_tiled_kernel_equals_the_loop_kernel_bit_for_bit_on_hard_cases(name):
    """On the CPU the tiled kernel is built in its one-lane form; with scalar math it computes
    the loop kernel's scheme exactly, invalid members and step counts included (N = 32)."""
    case = _small(next(c for c in hc.CASES if c.name == name), 32, 6)
    res = {}
    for kernel in ("loop", "tiled"):
        ens = hc.case_ensemble(dataclasses.replace(case, kernel=kernel, vector_math=False), np.arange(case.m), "cpu")
        obs, _ = hc.advance_case(ens, case)
        res[kernel] = (ens.state(), obs, ens.total_steps.copy(), ens.status.numpy().copy())
    (hl, vl), ol, sl, stl = res["loop"]
    (ht, vt), ot, st, stt = res["tiled"]
    assert np.array_equal(stl, stt) and np.array_equal(sl, st)
    assert np.array_equal(hl, ht, equal_nan=True) and np.array_equal(vl, vt, equal_nan=True)
    assert np.array_equal(ol, ot, equal_nan=True)
    assert sl.min() > 0 or name == "invalid-members"


@pytest.mark.parametrize("gamma", [3.4, 3.5, 3.8, 6.4])
def test_a_layer_that_lands_and_leaves_at_once_is_never_in_contact_through_a_flight(gamma):
    """Locked (3.30 < Gamma < 3.72), period-doubled and two-period locked drives land and take
    off at the same instant: the kick must come first, then the take-off, in every period."""
    sched = ball_schedule(np.array([gamma]), np.array([1.6]))
    ev = window_events(sched, 0, 100, takeoffs=True)
    k = ev.count[0]
    kind, t = ev.kind[0, :k], ev.t[0, :k]
    T = 2 * np.pi / 1.6
    misordered = [i for i in range(k - 1) if kind[i] == EV_TAKEOFF and kind[i + 1] == EV_KICK and t[i + 1] - t[i] < 1e-9 * T]
    assert misordered == [], f"{len(misordered)} of {int((kind == EV_KICK).sum())} flights start in contact"
