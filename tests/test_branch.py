"""vibsand.orbit.branch: pseudo-arclength continuation, fold and period-doubling location."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vibsand.io.orbit_io import read_branch, write_branch
from vibsand.io.states import load_state
from vibsand.orbit.branch import Branch, Point, continue_branch
from vibsand.orbit.shoot import Orbit, floquet, newton
from vibsand.theory.ball import GAMMA_PD


@dataclasses.dataclass(frozen=True)
class ToyMap:
    """A two-component map u = (x, m) with a conserved 'mass' m, standing in for an Orbit:
    x -> step(x, lam), m -> m. Its fixed points and their bifurcations are known exactly."""

    params: dict
    step: object
    param: str = "B1"
    cells: int = 0
    periods: int = 1
    strobe_phase: float = 0.0

    size = 2

    def with_param(self, name, value):
        return dataclasses.replace(self, params={**self.params, name: float(value)})

    def flow(self, U, *, params=None, periods=None):
        U = np.atleast_2d(U)
        lam = np.full(U.shape[0], self.params[self.param])
        if params:
            lam = np.asarray(params[self.param], dtype=float)
        out = np.column_stack([self.step(U[:, 0], lam), U[:, 1]])
        return out, np.zeros(U.shape[0], dtype=np.int64), np.zeros(U.shape[0], dtype=np.int32)

    def mass_weights(self):
        return np.array([0.0, 1.0])

    def admissible(self, u):
        return bool(np.isfinite(u).all())

    def amplitude(self, u):
        return 1.0 + np.asarray(u)[..., 0]


def test_fold_is_located_on_a_map_whose_fold_is_known():
    """x -> x + (lam - x^2)/2 has the fixed points x = +-sqrt(lam), multiplier 1 - x: a fold at
    lam = 0, stable for x > 0, unstable for x < 0. The continuation goes round it and locates it."""
    toy = ToyMap({"B1": 0.25}, lambda x, lam: x + 0.5 * (lam - x * x))
    br = continue_branch(toy, np.array([0.5, 1.0]), "B1", -1.0, ds=0.05, ds_max=0.1, max_points=30)
    folds = [b for b in br.bifurcations if b["kind"] == "fold"]
    assert len(folds) == 1 and abs(folds[0]["param"]) < 1e-4, br.bifurcations
    x = np.array([p.u[0] for p in br.points])
    assert np.allclose(x * x, br.values, atol=1e-8)          # every point is on the branch
    assert (br.stable == (x > 0)).all() and (x < 0).any()    # stable before the fold, unstable after
    assert all(abs(p.u[1] - 1.0) < 1e-12 for p in br.points)  # the mass never moved


def test_a_branch_started_at_its_fold_follows_the_side_its_orientation_picks():
    """From the fold x = 0, lam = 1 of x -> x + (lam - 1 - x^2)/2 itself (converged: Newton's matrix is
    singular there), the first tangent is the null vector (1, 0): oriented along +x the branch is the stable
    x = +sqrt(lam - 1), along -x the unstable x = -sqrt(lam - 1); both reach lam = 1.04."""
    toy = ToyMap({"B1": 1.0}, lambda x, lam: x + 0.5 * (lam - 1.0 - x * x))
    for sign in (1.0, -1.0):
        br = continue_branch(toy, np.array([0.0, 1.0]), "B1", 1.04, ds=0.05, max_points=20, converged=True,
                             orient=np.array([sign, 0.0]))
        x = np.array([p.u[0] for p in br.points])
        assert br.stop_reason == "B1 reached 1.04" and np.allclose(x * x, br.values - 1.0, atol=1e-8)
        assert (np.sign(x[1:]) == sign).all() and len(x) >= 3
        assert br.stable[1:].all() if sign > 0 else not br.stable[1:].any()
    with pytest.raises(ValueError, match="orient"):
        continue_branch(toy, np.array([0.0, 1.0]), "B1", 1.04, converged=True, orient=np.array([1.0]))


def test_period_doubling_is_located_on_a_map_whose_flip_is_known():
    """x -> -(1 + lam) x + x^3 keeps x = 0 with the multiplier -(1 + lam): it passes -1 at lam = 0."""
    toy = ToyMap({"B1": -0.4}, lambda x, lam: -(1.0 + lam) * x + x ** 3)
    br = continue_branch(toy, np.array([0.0, 2.0]), "B1", 0.4, ds=0.05, max_points=40)
    pd = [b for b in br.bifurcations if b["kind"] == "period-doubling"]
    assert len(pd) == 1 and abs(pd[0]["param"]) < 1e-3, br.bifurcations
    assert abs(pd[0]["multiplier"][0] + 1.0) < 1e-3
    assert br.stable[br.values < -1e-3].all() and not br.stable[br.values > 1e-3].any()
    assert br.stop_reason.startswith("B1 reached")


def test_gamma_continuation_stops_where_the_drive_period_doubles():
    """In gamma the one-period map ends at sqrt(4 + pi^2): the branch stops there, marked."""
    toy = ToyMap({"gamma": 3.6}, lambda x, lam: x + 0.5 * (lam - 3.0 - x * x), param="gamma")
    br = continue_branch(toy, np.array([np.sqrt(0.6), 1.0]), "gamma", GAMMA_PD, ds=0.05, max_points=100)
    assert br.values.max() <= GAMMA_PD
    assert br.bifurcations[-1]["kind"] == "drive-period-doubling" and "sqrt(4 + pi^2)" in br.stop_reason


@pytest.mark.heavy
def test_branch_file_round_trip_and_each_point_is_a_state(tmp_path):
    """write_branch/read_branch keep the branch; load_state(member=k) gives point k's state."""
    st = load_state("radial-oscillon")
    orb = Orbit(st.params, st.effects, st.cells, periods=2, drive=st.drive)
    res = newton(orb, orb.pack(st.h, st.v))
    u = res.u
    fl = floquet(orb, np.eye(orb.size) * 0.5)
    pts = [Point(lam=3.1 + 0.01 * k, u=u + k * 1e-3, tangent=np.r_[np.zeros(orb.size), 1.0], floquet=fl,
                 residual=0.0, amplitude=float(orb.amplitude(u + k * 1e-3)), s=0.01 * k) for k in range(3)]
    br = Branch(param="gamma", points=pts, stop_reason="test",
                bifurcations=[dict(param=3.105, kind="fold", s=0.005, amplitude=0.7, multiplier=[1.0, 0.0])])
    out = tmp_path / "b.h5"
    write_branch(out, orb, br, ["oscillon"] * 3)
    got = read_branch(out)
    assert got["param"] == "gamma" and np.array_equal(got["values"], br.values)
    assert got["bifurcations"] == [dict(param=3.105, kind="fold", amplitude=0.7)]
    assert got["base_params"]["B1"] == orb.params["B1"]
    k = load_state(str(out), member=2)
    assert k.params["gamma"] == pytest.approx(3.12) and np.array_equal(orb.pack(k.h, k.v), pts[2].u)


@pytest.mark.parametrize("to", [0.0, 1.0])
def test_a_branch_in_alpha_lands_on_the_end_of_alphas_range_and_stops(to):
    """alpha lives in [0, 1]: a branch whose steps would leave the range lands on its end (the line at
    alpha = 0, the disk at 1) and stops there, with every point inside the range."""
    toy = ToyMap({"alpha": 0.6}, lambda x, lam: x + 0.5 * (lam - x), param="alpha")
    br = continue_branch(toy, np.array([0.6, 1.0]), "alpha", to, ds=0.07, ds_max=0.3, max_points=50)
    vals = np.asarray(br.values)
    assert ((vals >= 0.0) & (vals <= 1.0)).all()
    assert abs(vals[-1] - to) < 1e-6 and "alpha reached" in br.stop_reason, (vals[-3:], br.stop_reason)
    assert len(vals) < 50
