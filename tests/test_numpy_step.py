"""The one stage loop (vibsand.sim.numpy_step) runs the schemes of vibsand.sim.tableau.

* Heun through the loop is bit for bit the hand-written Heun the NumPy reference and the
  peers ran before the loop existed (0.5 (u + E(E(u))), dt from the first stage's rate);
* each scheme, run by the NumPy reference on a smooth problem, converges in dt with the order
  its tableau claims (measured, printed);
* the peers' schemes are their forward-Euler stage composed by hand, bit for bit.
"""
from __future__ import annotations

import numpy as np
import pytest

from vibsand.sim.numpy_step import blend, ssp_step
from vibsand.sim.params import PAPER_OSCILLON, ParamTable
from vibsand.sim.peers import make_heun_step, make_step
from vibsand.sim.reference import ReferenceLayer, run_reference
from vibsand.sim.solver import Effects
from vibsand.sim.tableau import TABLEAUS


def _same_bits(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def test_blend_of_equal_weights_is_the_half_sum_and_zero_weight_keeps_the_euler_state():
    rng = np.random.default_rng(3)
    u0, ue = (rng.standard_normal(7),), (rng.standard_normal(7),)
    assert _same_bits(blend(0.5, u0, ue)[0], 0.5 * (u0[0] + ue[0]))
    assert blend(0.0, u0, ue)[0] is ue[0]
    assert _same_bits(blend(0.75, u0, ue)[0], ue[0] + 0.75 * (u0[0] - ue[0]))


def test_the_stage_loop_evaluates_each_stage_at_its_tableau_time():
    seen = []

    def rhs(u, ts):
        seen.append(ts)
        return (np.zeros_like(u[0]),)

    for order, tab in TABLEAUS.items():
        seen.clear()
        ssp_step(tab, (np.ones(3),), 2.0, 0.5, rhs, lambda u, r, dt: u)
        assert seen == [2.0 + c * 0.5 for c in tab.c], order


# -- the reference: Heun unchanged ---------------------------------------------------------

def _hand_written_step_to(lay, h, v, t, te, in_contact, dt_floor):
    """ReferenceLayer.step_to as written before the stage loop: Euler or Heun spelled out (the step size is
    the layer's own ``step_size``: the stages are what the loop replaced)."""
    steps = 0
    while t < te:
        flux, rv, rate = lay.rhs(h, v, lay.gamma(t, in_contact))
        dt, remaining = lay.step_size(rate, t, te, dt_floor)
        h1, v1 = lay.euler(h, v, flux, rv, dt)
        if lay.time_order == 1:
            h, v = h1, v1
        else:
            flux, rv, _ = lay.rhs(h1, v1, lay.gamma(t + dt, in_contact))
            h2, v2 = lay.euler(h1, v1, flux, rv, dt)
            h, v = 0.5 * (h + h2), 0.5 * (v + v2)
        t = te if dt == remaining else t + dt
        steps += 1
    return h, v, t, steps


@pytest.mark.parametrize("time_order", [2, 1])
@pytest.mark.parametrize("geometry,boundary", [("planar", "periodic"), ("planar", "wall"), ("radial", "wall")])
def test_reference_euler_and_heun_equal_the_hand_written_steps_bit_for_bit(geometry, boundary, time_order):
    n = 32
    params = dict(PAPER_OSCILLON, length=20.0)
    lay = ReferenceLayer(params, Effects.oscillon(geometry=geometry, boundary=boundary), n, time_order=time_order)
    x = (np.arange(n) + 0.5) * lay.dx
    h = 1.0 + 0.6 * np.exp(-((x - 6.0) / 2.0) ** 2)
    v = 0.4 * np.sin(2 * np.pi * x / 20.0)
    h[13], v[12], v[13] = 1e-3, -6.0, 6.0     # cell 13 drains through both faces: the limiter acts
    if boundary == "wall":
        v[-1] = 0.0
    t0, te = 0.3, 0.3 + 2.5                   # in contact: gamma changes within every step
    flux, _, rate = lay.rhs(h, v, lay.gamma(t0, True))
    out = np.maximum(flux, 0.0) + np.maximum(-np.roll(flux, 1), 0.0)
    assert np.any(out * lay.safety / rate > lay.vol * h), "the limiter never acts: the test would not see it"
    new = lay.step_to(h.copy(), v.copy(), t0, te, True, 1e-12)
    old = _hand_written_step_to(lay, h.copy(), v.copy(), t0, te, True, 1e-12)
    assert new[3] == old[3] > 20
    assert new[2] == old[2] == te
    assert _same_bits(new[0], old[0]) and _same_bits(new[1], old[1])
    assert np.max(np.abs(new[0] - h)) > 1e-2


# -- the reference: measured order in dt ---------------------------------------------------

SMOOTH = Effects(height_diffusion=True, fluidization=True, advection=True)   # no contact, no stiff repose
SAFETIES = (0.4, 0.2, 0.1)


def _smooth_run(time_order, safety, n=16):
    pt = ParamTable(dict(omega=[1.6], D1=[0.376], D2=[0.08], B0=[0.1], v0=[2.0], length=[10.0]))
    x = (np.arange(n) + 0.5) / n
    h0 = 1.0 + 0.1 * np.cos(2 * np.pi * x) + 0.05 * np.sin(4 * np.pi * x)
    v0 = 0.1 * np.sin(2 * np.pi * x)
    _, h, v, steps = run_reference(pt, effects=SMOOTH, n_cells=n, initial=(h0[None], v0[None]), periods=1,
                                   drive="delta", safety=safety, time_order=time_order)
    return np.concatenate([h[0], v[0]]), int(steps[0]), np.concatenate([h0, v0])


def test_each_reference_scheme_converges_in_dt_with_the_order_of_its_tableau():
    # one period of a smooth layer (delta kick, smooth effects, h near 1 so the limiter and the
    # hybrid differencing stay off); the exact solution of the same grid is SSP-RK3 at safety/8
    exact, steps_exact, start = _smooth_run(3, SAFETIES[-1] / 8)
    assert np.max(np.abs(exact - start)) > 0.1           # the layer moved
    for order, tab in TABLEAUS.items():
        errs, steps = [], []
        for s in SAFETIES:
            u, k, _ = _smooth_run(order, s)
            errs.append(np.max(np.abs(u - exact)))
            steps.append(k)
        errs = np.array(errs)
        observed = np.log(errs[:-1] / errs[1:]) / np.log(np.array(SAFETIES[:-1]) / SAFETIES[1:])
        print(f"{tab.name}: steps {steps}, max error {errs}, observed order {observed}")
        assert steps[-1] > 1.8 * steps[-2] > 3.2 * steps[0]          # dt halves with the safety factor
        assert errs[-1] > 1e5 * np.finfo(float).eps                  # time error, far above round-off
        # the exact run's own error is ~ (1/8)^3 of RK3's smallest: a few tenths of a percent
        assert np.all(np.abs(observed - tab.order) < 0.3), (tab.name, observed)


def test_time_order_three_runs_in_the_reference_and_an_unknown_order_is_refused():
    u2, _, _ = _smooth_run(2, 0.4)
    u3, _, _ = _smooth_run(3, 0.4)
    assert 0.0 < np.max(np.abs(u3 - u2)) < 1e-3
    with pytest.raises(ValueError, match="time_order = 4: allowed 1, 2, 3"):
        ReferenceLayer(dict(PAPER_OSCILLON, length=10.0), SMOOTH, 8, time_order=4)


# -- the peers -----------------------------------------------------------------------------

def _peer_layers(dtype, m=3, n=64):
    rng = np.random.default_rng(11)
    x = np.arange(n) / n
    h = 1.0 + 0.3 * np.cos(2 * np.pi * x)[None, :] + 0.05 * rng.standard_normal((m, n))
    v = 0.3 * np.sin(2 * np.pi * x)[None, :] + 0.05 * rng.standard_normal((m, n))
    h[:, 10], v[:, 9], v[:, 10] = 1e-3, -5.0, 5.0     # the limiter acts in cell 10
    cols = {k: np.full((m, 1), val, dtype=dtype) for k, val in PAPER_OSCILLON.items()}
    return h.astype(dtype), v.astype(dtype), cols


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("oscillon", [True, False])
def test_numpy_peer_schemes_are_their_euler_stage_composed_by_hand_bit_for_bit(oscillon, dtype):
    h, v, cols = _peer_layers(dtype)
    dx, gam, dt = 10.0 / h.shape[1], 0.7, 2e-3
    euler = make_step("numpy", oscillon=oscillon, time_order=1)
    E = lambda a, b: euler(a, b, cols, gam, dt, dx)  # noqa: E731
    h1, v1 = E(h, v)
    h2, v2 = E(h1, v1)
    heun = (0.5 * (h + h2), 0.5 * (v + v2))
    ha, va = E(h1, v1)
    ha, va = ha + 0.75 * (h - ha), va + 0.75 * (v - va)
    hb, vb = E(ha, va)
    third = 1.0 / 3.0
    rk3 = (hb + third * (h - hb), vb + third * (v - vb))
    for order, want in ((2, heun), (3, rk3)):
        got = make_step("numpy", oscillon=oscillon, time_order=order)(h, v, cols, gam, dt, dx)
        assert _same_bits(got[0], want[0]) and _same_bits(got[1], want[1]), order
    assert np.max(np.abs(heun[0] - h)) > 1e-4
    assert np.max(np.abs(rk3[0] - heun[0])) > 0.0


def test_make_heun_step_is_make_step_of_time_order_two():
    h, v, cols = _peer_layers(np.float64)
    args = (cols, 0.7, 2e-3, 10.0 / h.shape[1])
    a = make_heun_step("numpy")(h, v, *args)
    b = make_step("numpy", time_order=2)(h, v, *args)
    assert _same_bits(a[0], b[0]) and _same_bits(a[1], b[1])
    with pytest.raises(ValueError, match="time_order"):
        make_step("numpy", time_order=0)
