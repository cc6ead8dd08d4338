"""vibsand.orbit.fold: curves of folds and period doublings in two parameters.

The method is checked on closed-form maps whose fold curve is known (a cusp normal form in
rotated coordinates, with a conserved 'mass' direction like the layer's), then on the radial
oscillon against one-parameter continuations (heavy)."""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from dataclasses import dataclass

import numpy as np
import pytest

from vibsand.orbit.fold import fold_curve, locate, states_at
from vibsand.orbit.fold import start as fold_start


def _rotation():
    q, _ = np.linalg.qr(np.array([[1.0, 0.3, -0.2], [0.1, 1.0, 0.4], [-0.3, 0.2, 1.0]]))
    return q


@dataclass(frozen=True)
class CuspMap:
    """u = R y; y1 -> y1 + k (a + b y1 - y1^3), y2 -> y2 (conserved, the 'mass' w . u = y2),
    y3 -> 0.5 y3 + 0.1 y1^2. Fixed points: a + b y1 = y1^3; folds where b = 3 y1^2, i.e. on
    a = -2 y1^3, b = 3 y1^2: a = -+2 (b / 3)^(3/2), with the cusp at (0, 0).
    ``flip``: y1 -> (b - 1 - a) y1 + y1^2 instead, whose fixed point 0 period-doubles on a = b."""

    params: dict
    k: float = 0.5
    flip: bool = False
    periods: int = 1
    size: int = 3

    def __post_init__(self):
        object.__setattr__(self, "params", {k: float(v) for k, v in self.params.items()})

    def with_param(self, name, value):
        return dataclasses.replace(self, params={**self.params, name: float(value)})

    def mass_weights(self):
        return _rotation()[:, 1].copy()

    def admissible(self, u):
        return bool(np.isfinite(u).all())

    def amplitude(self, u):
        return float(np.abs(u).max())

    def flow(self, U, *, params=None, periods=None):
        U = np.atleast_2d(U)
        m = U.shape[0]
        cols = {k: np.full(m, v) for k, v in self.params.items()}
        for k, c in (params or {}).items():
            cols[k] = np.broadcast_to(np.asarray(c, dtype=np.float64), (m,))
        R = _rotation()
        y1, y2, y3 = (U @ R).T
        a, b = cols["a"], cols["b"]
        z1 = (b - 1 - a) * y1 + y1 ** 2 if self.flip else y1 + self.k * (a + b * y1 - y1 ** 3)
        Y = np.stack([z1, y2, 0.5 * y3 + 0.1 * y1 ** 2], axis=1)
        return Y @ R.T, np.zeros(m, dtype=np.int64), np.zeros(m, dtype=np.int32)


def _cusp_start():
    y1 = 1 / np.sqrt(3)
    m = CuspMap({"a": -2 * y1 ** 3 + 0.01, "b": 1.0})    # a little off the fold: locate finds it
    return m, _rotation() @ np.array([y1 + 0.02, 0.7, 0.2 * y1 ** 2])


def test_fold_curve_of_the_cusp_normal_form_matches_its_closed_form_and_finds_the_cusp():
    """Every point of the computed curve lies on |a| = 2 (b/3)^(3/2) to 1e-6; the curve runs through
    the cusp at (0, 0), found to 1e-6, and out along the other branch (a > 0); a multiplier sits at +1 (to
    the distance between the point and the iterate whose linearisation it keeps)."""
    m, u0 = _cusp_start()
    cur = fold_curve(m, u0, "a", "b", -1.0, ds=0.05, ds_max=0.1, max_points=80, bounds={"b": (-1.0, 1.2)},
                     tol=1e-10, xtol=1e-8)
    c = cur.curve
    assert len(c) > 20 and cur.stopped.startswith("b left")
    err = np.abs(np.abs(c[:, 0]) - 2 * (np.clip(c[:, 1], 0, None) / 3) ** 1.5)
    assert err.max() < 1e-6, err.max()
    assert (c[:, 0] < -0.1).any() and (c[:, 0] > 0.1).any()      # both branches of the cusp
    assert len(cur.cusps) == 1
    cusp = cur.cusps[0]
    assert abs(cusp["param"]) < 1e-6 and abs(cusp["param2"]) < 1e-6, cusp
    for p in cur.points:   # the multipliers are the last iterate's, within one Newton increment of the point
        assert p.increment <= 1e-5 and abs(p.critical_multiplier[0] - 1.0) <= 1e-9 + 5 * p.increment, p


def test_the_mass_is_kept_along_the_curve():
    """w . u stays at its starting value at every point (the conserved direction is not a fold)."""
    m, u0 = _cusp_start()
    cur = fold_curve(m, u0, "a", "b", 0.2, ds=0.05, max_points=10, tol=1e-10, xtol=1e-8)
    w = m.mass_weights()
    assert max(abs(w @ p.u - w @ u0) for p in cur.points) < 1e-12


def test_period_doubling_curve_of_a_flip_map_is_the_line_a_equals_b():
    """y1 -> (b - 1 - a) y1 + y1^2 has the fixed point 0 with multiplier b - 1 - a: it passes -1 on a = b
    (to 1e-7: the forward-difference Jacobian's own error, eps d^2P/dy1^2 = 1.5e-8, shifts it by that)."""
    m = CuspMap({"a": 0.3, "b": 0.35}, flip=True)
    u0 = _rotation() @ np.array([0.0, 0.5, 0.0])
    cur = fold_curve(m, u0, "a", "b", 1.0, kind="period-doubling", ds=0.05, max_points=15, tol=1e-10, xtol=1e-8)
    c = cur.curve
    assert len(c) == 15 and np.abs(c[:, 0] - c[:, 1]).max() < 1e-7
    assert c[-1, 1] > 0.6 and not cur.cusps
    for p in cur.points:
        assert abs(p.critical_multiplier[1] + 1.0) < 1e-6


def test_landing_solves_the_fold_at_the_asked_value():
    """A value of param2 passed as at2 gets the fold at exactly that value: a = -2 (b/3)^(3/2)."""
    m, u0 = _cusp_start()
    cur = fold_curve(m, u0, "a", "b", 0.2, ds=0.05, max_points=40, at2=(0.5,), tol=1e-10, xtol=1e-8)
    (pt,) = cur.landings
    assert pt.b == 0.5 and abs(pt.a + 2 * (0.5 / 3) ** 1.5) < 1e-9


def test_locate_refuses_a_state_far_from_any_fold_in_one_line():
    from vibsand.errors import InputError

    m = CuspMap({"a": -2.0, "b": 1.0})
    with pytest.raises(InputError, match="no fold near this state"):
        locate(m, _rotation() @ np.array([-1.52, 0.7, 0.0]), "a", "b")


def test_two_bases_in_one_launch_equal_two_launches_bit_for_bit():
    """vibsand.orbit.shoot.linearise: the Jacobians and parameter columns of two base states taken in
    one launch equal those of one launch each, bit for bit (the ensemble is batched bit for bit)."""
    from vibsand.orbit.shoot import Orbit, linearise
    from vibsand.sim.solver import Effects

    prm = dict(omega=1.0, D1=2.1, D2=0.12, B0=0.08, v0=6.0, length=20.0, gamma=0.0)
    orb = Orbit(prm, Effects(), 16, periods=1, drive="delta", safety=0.025)
    x = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    u1 = orb.pack(1 + 0.1 * np.cos(x), 0.05 * np.sin(x))
    u2 = orb.pack(1 + 0.1 * np.cos(2 * x), 0.02 * np.sin(x))
    both, _ = linearise(orb, [(u1, {"D1": 2.0}), (u2, None)], params=("D1", "B0"))
    one, _ = linearise(orb, [(u1, {"D1": 2.0})], params=("D1", "B0"))
    two, _ = linearise(orb, [(u2, None)], params=("D1", "B0"))
    for a, b in ((both[0], one[0]), (both[1], two[0])):
        assert np.array_equal(a.P, b.P) and np.array_equal(a.J, b.J)
        assert all(np.array_equal(a.dP[k], b.dP[k]) for k in ("D1", "B0"))


# --------------------------------------------------------------------------- the radial oscillon
@pytest.fixture(scope="module")
def oscillon_fold():
    """The built-in radial oscillon's low-Gamma fold, located from its branch (at mid-flight)."""
    from vibsand.io.states import load_state
    from vibsand.orbit.shoot import Orbit

    st = load_state("radial-oscillon")
    orb = Orbit(st.params, st.effects, st.cells, periods=2, drive=st.drive)
    first, orbit = fold_start(orb, orb.pack(st.h, st.v), "gamma", "B1", search_to=2.9)
    return orb, orbit, first


@pytest.mark.heavy
def test_oscillon_fold_curve_passes_through_the_one_parameter_folds(oscillon_fold):
    """The fold curve in (Gamma, B1) through the radial oscillon passes the folds that one-parameter
    continuations in Gamma found at B1 = 13.6, 13.669 and 13.7 (2.99790, 3.03631, 3.05728), to 1e-4,
    at no more than 2.5 launches a point on average over the way there (3 with the start's and retries')."""
    _, orbit, first = oscillon_fold
    p0 = first[0]
    assert abs(p0.a - 3.03631) < 1e-4
    for to2, at, want in ((13.55, 13.6, 2.99790), (13.75, 13.7, 3.05728)):
        fresh, _ = fold_start(orbit, p0.u, "gamma", "B1")
        cur = fold_curve(orbit, None, "gamma", "B1", to2, start=fresh, max_points=8, at2=(at,))
        (land,) = cur.landings
        assert land.b == at and abs(land.a - want) < 1e-4, (land.a, want)
        pts = [p for p in cur.points[1:]]
        # the contraction test ends a point's Newton after two launches where the curve is smooth; with the
        # start's and every retry's launches, the whole curve's average stays within 3
        assert sum(p.newton for p in pts) / len(pts) <= 2.5, [p.newton for p in pts]
        assert cur.launches_per_point <= 3.0, (cur.launches, len(cur.points))


@pytest.mark.heavy
def test_states_on_the_curve_are_periodic_at_the_strobe_phase_they_are_stored_at(oscillon_fold):
    """The curve's states carried back to phase 0 (as fold files store them) are fixed points of that
    phase's map, to the Newton tolerance's order."""
    orb0, orbit, first = oscillon_fold
    cur = fold_curve(orbit, None, "gamma", "B1", 13.6, start=first, max_points=2)
    U = states_at(orbit, cur, 0.0)
    for p, u in zip(cur.points, U):
        o = orb0.with_param("gamma", p.a).with_param("B1", p.b)
        P = o.flow(u[None])[0][0]
        assert np.linalg.norm(P - u) / np.linalg.norm(u) < 1e-5


@pytest.mark.heavy
def test_cli_fold_from_a_branch_file_writes_a_curve_that_seeds_and_plots(tmp_path, oscillon_fold):
    """`vibsand continue BRANCH.h5 --fold --param gamma --param2 B1 --to2 V -o FOLD.h5 --json`
    starts at the branch's first fold; the JSON has the documented keys; every point of the fold
    file loads as a state; `vibsand plot` draws it."""
    from vibsand.io.orbit_io import read_fold, write_branch
    from vibsand.io.states import load_state
    from vibsand.orbit.branch import continue_branch

    orb0, _, _ = oscillon_fold
    st = load_state("radial-oscillon")
    br = continue_branch(orb0, orb0.pack(st.h, st.v), "gamma", 2.9, stop_after=("fold",))
    bpath = tmp_path / "branch.h5"
    write_branch(bpath, orb0, br, ["oscillon"] * len(br.points))
    fpath = tmp_path / "fold.h5"
    r = subprocess.run([sys.executable, "-m", "vibsand.cli.main", "continue", str(bpath), "--fold", "--param", "gamma",
                        "--param2", "B1", "--to2", "13.62", "--max-points", "3", "-o", str(fpath), "--json", "-q"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout)
    for key in ("kind", "param", "param2", "curve", "states", "cusps", "stopped"):
        assert key in out
    assert out["kind"] == "fold" and out["param2"] == "B1" and out["states"] == len(out["curve"]) >= 2
    assert abs(out["curve"][0][0] - 3.03631) < 1e-4
    f = read_fold(fpath)
    assert np.allclose(f["values"], [c[0] for c in out["curve"]])
    s = load_state(str(fpath), member=1)
    assert s.params["B1"] == pytest.approx(out["curve"][1][1]) and s.params["gamma"] == pytest.approx(out["curve"][1][0])
    r = subprocess.run([sys.executable, "-m", "vibsand.cli.main", "plot", str(fpath), "-o", str(tmp_path / "p")],
                       capture_output=True, text=True)
    assert r.returncode == 0 and (tmp_path / "p" / "fold.png").is_file(), r.stderr[-2000:]


def test_shifting_a_state_by_half_a_period_twice_equals_one_period():
    """Orbit.shift (Ensemble.advance_fraction over a cut window): 0 -> 0.5 -> 0 lands on the state one
    whole period later, to the adaptive time step's error (the two halves take other steps), and an
    Ensemble advanced by a fraction refuses a whole-period advance."""
    from vibsand.errors import InputError
    from vibsand.orbit.shoot import Orbit
    from vibsand.sim.params import PAPER_OSCILLON
    from vibsand.sim.solver import Effects

    prm = dict(PAPER_OSCILLON, gamma=2.9, length=20.0)
    orb = Orbit(prm, Effects.oscillon(geometry="radial", boundary="wall"), 32, periods=1, drive="ball")
    r = (np.arange(32) + 0.5) * 20.0 / 32
    u = orb.pack(1 + 0.3 * np.exp(-r ** 2 / 4), np.zeros(32))
    half, orb_half = orb.shift(u[None], 0.5)
    assert orb_half.strobe_phase == 0.5 and np.abs(half[0] - u).max() > 1e-3      # it moved
    back, orb_back = orb_half.shift(half, 0.0)
    once = orb.flow(u[None])[0][0]
    assert orb_back.strobe_phase == 0.0
    assert np.abs(back[0] - once).max() < 1e-5 * np.abs(once).max()
    w = orb.mass_weights()
    assert abs(w @ back[0] - w @ u) < 1e-12 * abs(w @ u)
    ens = orb.ensemble(u[None])
    ens.advance_fraction(0.25)
    with pytest.raises(InputError, match="fraction of a period"):
        ens.advance(1)
