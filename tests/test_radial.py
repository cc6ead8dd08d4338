"""Radial (axisymmetric) layers: the axis stays regular under refinement."""
import numpy as np
import pytest

from vibsand.sim.params import PAPER_OSCILLON, ParamTable
from vibsand.sim.solver import Effects, Ensemble

RADIAL = Effects.oscillon(geometry="radial", boundary="wall")


def run_bump(n, periods=2):
    """A smooth bump on the axis, full physics, the ball drive; returns (r, h)."""
    radius = 12.0
    r = (np.arange(n) + 0.5) * radius / n
    h0 = (1.0 + 0.4 * np.exp(-(r / 2.0) ** 2))[None, :]
    v0 = np.zeros((1, n))
    pt = ParamTable(dict(PAPER_OSCILLON, length=[radius], B1=[2.0], eta=[1.0]))
    ens = Ensemble(pt, effects=RADIAL, n_cells=n, precision="float64", ic="given", initial=(h0, v0))
    win = ens.advance(periods)
    assert win.status[0] == 0
    return r, ens.state()[0][0]


def axis_value(r, h):
    """h at r = 0 from the two innermost cells (h is even in r: h(r) = a + b r^2)."""
    r0, r1 = r[0], r[1]
    b = (h[1] - h[0]) / (r1 * r1 - r0 * r0)
    return h[0] - b * r0 * r0


@pytest.mark.heavy
def test_central_value_converges_at_second_order_under_refinement():
    ns = [32, 64, 128, 256]
    centre = [axis_value(*run_bump(n)) for n in ns]
    diffs = np.abs(np.diff(centre))
    assert diffs[0] > 1e-6  # the bump actually evolved differently at coarse resolution
    ratios = diffs[:-1] / diffs[1:]
    assert np.all(ratios > 3.0), (centre, ratios)


def test_no_spike_at_the_axis():
    r, h = run_bump(256)
    # h is even in r, so near the axis h - h(0) ~ r^2: the innermost step is the smallest
    steps = np.abs(np.diff(h[:8]))
    assert steps[0] <= steps[1:].max() + 1e-12
    curvature = np.abs(np.diff(h[:16], 2))
    assert curvature[0] < 3.0 * np.median(curvature[1:]) + 1e-12


def test_radial_mode_needs_a_wall_not_a_periodic_boundary():
    from vibsand.errors import InputError

    with pytest.raises(InputError, match="boundary"):
        Effects(geometry="radial", boundary="periodic")


def test_a_radial_oscillon_forms_and_is_localized_period_two_and_steady():
    """The ensemble search's radial oscillon (vibsand.sim.params.RADIAL_OSCILLON) grows from its
    seeded initial condition: localized, period 2, steady, and thinner inside on average."""
    from vibsand.kernels.observe import OBS
    from vibsand.scan.verdict import OSCILLON, Thresholds, classify
    from vibsand.sim.params import RADIAL_OSCILLON

    pt = ParamTable({k: np.full(1, v) for k, v in RADIAL_OSCILLON.items()})
    ens = Ensemble(pt, effects=Effects.oscillon(geometry="radial", boundary="wall"), n_cells=128, device="cpu",
                   precision="float32", seeds=np.full(1, 368), ic="oscillon")
    grow = ens.run(125)
    tail = ens.run(25, snapshot_every=1)                               # the last launch, snapshots every period
    obs, snaps, radius = np.concatenate([grow.obs, tail.obs], axis=1), tail.snap_h, RADIAL_OSCILLON["length"]
    code, st = classify(obs[:, -20:], tail.status, radius, Thresholds(last=20), radial=True)
    assert code[0] == OSCILLON, st
    last = obs[0, -10:]
    assert np.all(last[:, OBS["extent"]] < 0.35 * radius)              # localized
    assert np.all(last[:, OBS["d2"]] < 1e-3 * last[:, OBS["d1"]])      # period 2, steady
    peak, crater = sorted(snaps[0, -2:, 0])[::-1]
    assert peak > 1.3 and crater < 0.7                                 # the two phases at the axis
    mean = snaps[0, -2:].mean(axis=0)
    assert mean[:10].mean() < mean[-30:].mean() - 0.05                 # lower inside, as the paper says
