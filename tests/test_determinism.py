"""Determinism on one device (issue 7, item 4; CPU here, the CUDA half is in test_solver.py).

The same scene and seeds must give bit-identical results whatever the batch size, the member
order or the chunking of the run into launch windows: members never interact, their drive and
noise are functions of their own parameters and seed only, and window boundaries are exact
event instants. Each test runs one reference batch and compares every variant to it with
np.array_equal (h, v, every stroboscopic sample, snapshots, step counts, status).

The drive schedule of a member is solved per distinct Gamma, so it too is batch-independent;
the last test proves it (docs/reliability.md).
"""
import numpy as np
import pytest

from vibsand.sim.params import PAPER_OSCILLON, ParamTable
from vibsand.sim.solver import Effects, Ensemble

M = 8
N = 32
# rest cycles (2.2, 2.5), the locked no-rest state (3.5), period doubling (3.9), one flight per
# two periods (4.8), a four-period cycle (6.6) and a chaotic sample (7.44): the no-rest ones
# were batch-dependent before f1cc279 (see the last test)
GAMMAS = np.array([2.2, 2.5, 3.5, 3.9, 2.5, 4.8, 6.6, 7.44])


def _table():
    rng = np.random.default_rng(20261214)
    cols = {k: np.full(M, v) for k, v in PAPER_OSCILLON.items()}
    cols.update(gamma=GAMMAS, omega=rng.uniform(1.2, 2.0, M), D1=rng.uniform(0.3, 0.45, M),
                B1=rng.choice([0.0, 19.0], M), length=np.full(M, 20.0), ic_amp=rng.uniform(0.2, 2.0, M),
                ic_width=rng.uniform(1.0, 3.0, M), ic_depth=rng.uniform(0.1, 0.8, M), noise=np.full(M, 0.03))
    return ParamTable(cols), np.array([11, 12, 13, 14, 15, 16, 17, 11])   # two members share seed 11


def _run(pt, seeds, idx, windows, *, precision="float32", kernel="loop", snapshot_every=3):
    idx = np.asarray(idx)
    ens = Ensemble(pt.take(idx), effects=Effects.oscillon(), n_cells=N, seeds=seeds[idx], ic="oscillon",
                   precision=precision, kernel=kernel)
    obs, sh, sv = [], [], []
    for k in windows:
        w = ens.advance(k, snapshot_every=snapshot_every)
        obs.append(w.obs)
        sh.append(w.snap_h)
        sv.append(w.snap_v)
    h, v = ens.state()
    return dict(h=h, v=v, obs=np.concatenate(obs, axis=1), snap_h=np.concatenate(sh, axis=1),
                snap_v=np.concatenate(sv, axis=1), steps=ens.total_steps.copy(), status=ens.status.numpy().copy(),
                t=ens.time)


def _assert_same(ref, got, idx, what):
    for key in ("h", "v", "obs", "snap_h", "snap_v", "steps", "status", "t"):
        a, b = ref[key][idx], got[key]
        assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True), f"{what}: {key} differs"


def _gather(parts):
    """Concatenate the results of several batches (their members in the order given)."""
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


@pytest.mark.parametrize("precision,kernel", [("float32", "loop"), ("float64", "loop"), ("float32", "tiled")])
def test_batch_size_member_order_and_chunking_leave_every_member_bit_identical(precision, kernel):
    pt, seeds = _table()
    windows = [12]
    ref = _run(pt, seeds, np.arange(M), windows, precision=precision, kernel=kernel)
    assert np.all(ref["status"] == 0) and ref["obs"][:, -1, 1].max() > 1e-3   # something nontrivial moved
    # member order
    perm = np.random.default_rng(1).permutation(M)
    _assert_same(ref, _run(pt, seeds, perm, windows, precision=precision, kernel=kernel), perm, "permuted")
    # batch sizes: 3 + 1 + 4 of a permuted order, and every member alone
    cuts = np.split(perm, [3, 4])
    got = _gather([_run(pt, seeds, c, windows, precision=precision, kernel=kernel) for c in cuts])
    _assert_same(ref, got, perm, "batches of 3, 1, 4")
    for k in (0, 5, 7):
        _assert_same(ref, _run(pt, seeds, [k], windows, precision=precision, kernel=kernel), [k], f"member {k} alone")
    # chunking: periods per launch
    for chunks in ([1, 2, 3, 6], [5, 7], [1] * 12):
        _assert_same(ref, _run(pt, seeds, np.arange(M), chunks, precision=precision, kernel=kernel), np.arange(M),
                     f"windows {chunks}")
    # all three at once
    got = _gather([_run(pt, seeds, c, [4, 1, 7], precision=precision, kernel=kernel) for c in np.split(perm[::-1], [5])])
    _assert_same(ref, got, perm[::-1], "reversed order, batches of 5 + 3, windows 4 + 1 + 7")


def test_given_initial_state_with_noise_is_batch_and_order_independent():
    pt, seeds = _table()
    rng = np.random.default_rng(4)
    x = (np.arange(N) + 0.5) / N
    h0 = 1.0 + 0.4 * np.sin(2 * np.pi * (x[None, :] * rng.integers(1, 4, (M, 1)) + rng.random((M, 1))))
    v0 = 0.3 * rng.standard_normal((M, N))

    def run(idx, windows):
        idx = np.asarray(idx)
        ens = Ensemble(pt.take(idx), effects=Effects.oscillon(), n_cells=N, seeds=seeds[idx], ic="given",
                       initial=(h0[idx], v0[idx]))
        obs = np.concatenate([ens.advance(k).obs for k in windows], axis=1)
        h, v = ens.state()
        return dict(h=h, v=v, obs=obs, snap_h=np.zeros((idx.size, 0)), snap_v=np.zeros((idx.size, 0)),
                    steps=ens.total_steps.copy(), status=ens.status.numpy().copy(), t=ens.time)

    ref = run(np.arange(M), [8])
    perm = np.array([6, 2, 7, 0, 3, 5, 1, 4])
    _assert_same(ref, _gather([run(perm[:2], [3, 5]), run(perm[2:], [8])]), perm, "given IC, split and chunked")


def test_gamma_ramp_is_batch_and_order_independent():
    """set_gamma between windows (the hysteresis ramps): a member follows its own ramp only."""
    pt, seeds = _table()
    ramps = np.linspace(2.0, 3.0, 6)[:, None] + 0.05 * np.arange(M)[None, :]   # (windows, M)

    def run(idx):
        idx = np.asarray(idx)
        ens = Ensemble(pt.take(idx), effects=Effects.oscillon(), n_cells=N, seeds=seeds[idx], ic="oscillon")
        obs = []
        for g in ramps:
            ens.set_gamma(g[idx])
            obs.append(ens.advance(2).obs)
        h, v = ens.state()
        return dict(h=h, v=v, obs=np.concatenate(obs, axis=1), snap_h=np.zeros((idx.size, 0)),
                    snap_v=np.zeros((idx.size, 0)), steps=ens.total_steps.copy(), status=ens.status.numpy().copy(),
                    t=ens.time)

    ref = run(np.arange(M))
    perm = np.array([3, 0, 7, 5, 1, 6, 2, 4])
    _assert_same(ref, _gather([run(perm[:5]), run(perm[5:])]), perm, "ramped, split and permuted")


def test_rerun_in_a_fresh_ensemble_is_bit_identical_including_chaotic_drives():
    """Chaotic drive samples are seeded from (Gamma, ball_seed): the same in every run."""
    pt = ParamTable(dict({k: [v] * 2 for k, v in PAPER_OSCILLON.items()}, gamma=[7.44, 7.44], B1=[0.0, 0.0],
                         length=[20.0, 20.0], ic_amp=[2.0, 1.0], ic_depth=[0.8, 0.5], noise=[0.05, 0.05]))
    out = []
    for _ in range(2):
        ens = Ensemble(pt, effects=Effects.oscillon(), n_cells=N, seeds=[3, 4], ic="oscillon", ball_seed=5)
        assert ens.schedule.chaotic.all()
        w = ens.advance(30)
        out.append((ens.state(), w.obs))
    (h1, v1), o1 = out[0]
    (h2, v2), o2 = out[1]
    assert np.array_equal(h1, h2) and np.array_equal(v1, v2) and np.array_equal(o1, o2, equal_nan=True)


@pytest.mark.heavy
def test_the_time_step_floor_does_not_depend_on_the_other_members():
    """Regression (fixed in c8566d9): the floor was 1e-12 * 2 pi / min(omega) over the batch."""
    # member 0: a short period (omega = 100) and a stiff diffusion, dt ~ 1e-6: fine alone
    # (its floor 6e-14); member 1: omega = 1e-6, whose own floor is 6e-6
    pt = ParamTable(dict(omega=[100.0, 1e-6], D1=[4000.0, 1e-3], D2=[0.08, 1e-3], B0=[0.1, 0.0],
                         length=[1.0, 40.0], v0=[0.0, 0.0], noise=[0.01, 0.01]))
    alone = Ensemble(pt.take([0]), effects=Effects(), n_cells=8, drive="delta", seeds=[1])
    wa = alone.advance(1)
    # more than T0 / floor1 = (2 pi / 100) / (1e-12 * 2 pi / 1e-6) = 1e4 steps: its dt is below member 1's floor
    assert wa.status[0] == 0 and wa.steps[0] > 10_000
    batch = Ensemble(pt, effects=Effects(), n_cells=8, drive="delta", seeds=[1, 2])
    wb = batch.advance(1)
    assert wb.status[0] == 0, "member 0 is flagged 'time step collapsed' only because of member 1"
    assert np.array_equal(batch.state()[0][0], alone.state()[0][0]) and wb.steps[0] == wa.steps[0]


# -- the drive of a member does not depend on its batch ----------------------------------
@pytest.mark.heavy
def test_a_members_drive_does_not_depend_on_the_other_gammas_of_the_batch():
    """ball.attractor's vectorised path converges batch-wise (its last bits depend on the other
    Gammas of the call), so the solver's schedules solve each distinct Gamma alone."""
    from vibsand.theory.drive import ball_schedule

    a = ball_schedule(np.array([3.5]), np.array([1.6]))
    b = ball_schedule(np.array([3.5, 3.6]), np.array([1.6, 1.6]))
    assert np.array_equal(a.landing[0, :1], b.landing[0, :1]) and np.array_equal(a.v0[0, :1], b.v0[0, :1])
    pt = ParamTable(dict({k: [v] * 2 for k, v in PAPER_OSCILLON.items()}, gamma=[3.5, 3.6], length=[20.0, 20.0],
                         ic_amp=[0.5, 0.5], noise=[0.01, 0.01]))
    batch = Ensemble(pt, effects=Effects.oscillon(), n_cells=N, ic="oscillon", seeds=[5, 6], precision="float64")
    batch.advance(20)
    alone = Ensemble(pt.take([0]), effects=Effects.oscillon(), n_cells=N, ic="oscillon", seeds=[5], precision="float64")
    alone.advance(20)
    assert np.array_equal(batch.state()[0][0], alone.state()[0][0])
