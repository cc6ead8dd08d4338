"""vibsand.orbit.shoot: Newton's method on the stroboscopic map, and the Floquet multipliers."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from vibsand.io.orbit_io import write_shoot
from vibsand.io.states import load_state
from vibsand.orbit.shoot import Orbit, jacobian, newton
from vibsand.sim.solver import Effects
from vibsand.theory import linear

pytestmark = pytest.mark.heavy  # Newton on the oscillon and CLI runs: left out by -m "not heavy"


@pytest.fixture(scope="module")
def oscillon():
    """The shipped radial oscillon as a 2-period orbit, and its converged Newton result."""
    st = load_state("radial-oscillon")
    orb = Orbit(st.params, st.effects, st.cells, periods=2, drive=st.drive)
    return orb, orb.pack(st.h, st.v), newton(orb, orb.pack(st.h, st.v))


def test_flat_layer_multipliers_equal_eq13_for_the_domains_modes():
    """The flat layer is a fixed point of the delta-kicked map; the Jacobian's multipliers are
    eq13's for every mode of the domain, at the staggered scheme's wavenumber 2 sin(q dx/2)/dx
    (the exact symbol of its centred differences), to 1e-6."""
    q, n, omega = 0.5, 32, 1.0
    length = 2 * (2 * np.pi / q)                      # two wavelengths: modes k q/2, k = 1..
    prm = dict(omega=omega, D1=2.1, D2=0.12, B0=0.08, v0=6.0, length=length, gamma=0.0)
    orb = Orbit(prm, Effects(), n, periods=1, drive="delta", safety=0.025)
    res = newton(orb, orb.pack(np.ones(n), np.zeros(n)))
    assert res.converged and res.iterations == 0 and res.residuals[0] == 0.0
    s = res.floquet.multipliers
    dx = length / n
    for k in (1, 2, 3, 4):
        qk = 2 * np.pi * k / length
        q_scheme = 2 * np.sin(qk * dx / 2) / dx
        for theory in linear.multipliers(q_scheme, 6.0, 0.08, 2.1, 0.12, 2 * np.pi / omega):
            # each mode is there twice (cos and sin): both copies match
            close = np.sort(np.abs(s - theory))[:2]
            assert close.max() < 1e-6, (k, theory, close)
    assert abs(res.floquet.neutral - 1.0) < 1e-6


def test_newton_converges_quadratically_at_constant_mass(oscillon):
    """From the oscillon moved by a mass-neutral perturbation of 1e-3, Newton's first step is
    quadratic (r1 <= 50 r0^2), every step gains at least a factor 500, the residual reaches
    1e-10 in at most 4 steps, and it returns to the same periodic state (the same mass)."""
    orb, u_star, ref = oscillon
    assert ref.converged
    rng = np.random.default_rng(7)
    d = rng.standard_normal(orb.size)
    w = orb.mass_weights()
    d -= (w @ d) / (w @ w) * w                        # keep the mass: the same member of the family
    u0 = ref.u + 1e-3 * d / np.abs(d).max()
    res = newton(orb, u0)
    r = res.residuals
    assert res.converged and r[-1] <= 1e-10 and len(r) <= 5, r
    assert r[1] <= 50 * r[0] ** 2, r
    assert all(b <= 2e-3 * a for a, b in zip(r[:-1], r[1:])), r
    assert np.abs(res.u - ref.u).max() / np.abs(ref.u).max() < 1e-8


def test_radial_oscillon_is_stable_and_a_perturbation_decays_at_the_leading_multiplier(oscillon):
    """The largest non-neutral |s| is below 1, and a small perturbation along the leading Floquet
    vector, time-stepped, shrinks at that multiplier (its left-vector projection), to 1e-3."""
    orb, _, res = oscillon
    fl = res.floquet
    assert fl.stable and fl.max_multiplier < 1.0 and abs(fl.neutral - 1.0) < 1e-6
    s0, right, left = fl.multipliers[0], fl.right[:, 0], fl.left[:, 0]
    x = res.u + 1e-6 * np.real(right)
    c = [left @ (x - res.u)]
    for _ in range(3):
        x = orb.flow(x[None])[0][0]
        c.append(left @ (x - res.u))
    # l^T x_k = s0^k l^T x_0 to linear order: the left vector isolates the mode
    ratios = [c[k + 1] / c[k] for k in range(3)]
    for ratio in ratios:
        assert abs(ratio - s0) / abs(s0) < 1e-3, (ratios, s0)


def test_jacobian_columns_equal_the_difference_of_separate_runs(oscillon):
    """Column j of the one-launch Jacobian is exactly (P(u + e_j eps) - P(u)) / eps computed by
    two separate launches: batching changes no bit."""
    orb, u, _ = oscillon
    pu, J, _, _ = jacobian(orb, u)
    for j in (0, 77, orb.cells + 5):
        du = 1.5e-8 * max(1.0, abs(u[j]))
        e = u.copy()
        e[j] += du
        pj = orb.flow(e[None])[0][0]
        p0 = orb.flow(u[None])[0][0]
        assert np.array_equal(p0, pu)
        assert np.array_equal((pj - p0) / du, J[:, j])


def test_shoot_file_is_a_state_file(oscillon, tmp_path):
    """A shoot output reads back through load_state with the converged state's bits."""
    orb, _, res = oscillon
    out = tmp_path / "s.h5"
    write_shoot(out, orb, res, "oscillon")
    st = load_state(str(out))
    assert st.verdict == "oscillon" and st.cells == orb.cells and st.effects == orb.effects
    assert np.array_equal(orb.pack(st.h, st.v), res.u)
    assert all(st.params[k] == v for k, v in orb.params.items())


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "vibsand", *args], capture_output=True, text=True, timeout=600)


def test_shoot_cli_json_has_the_documented_keys():
    p = _cli("shoot", "radial-oscillon", "--member", "0", "--json", "-q")
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    for key in ("converged", "iterations", "residuals", "multipliers", "neutral", "max_multiplier", "stable",
                "amplitude"):
        assert key in out
    assert out["converged"] and out["stable"] and 0 < out["max_multiplier"] < 1
    assert all(len(m) == 2 for m in out["multipliers"])


@pytest.mark.parametrize("args, field", [
    (("shoot", "radial-oscillon", "--member", "3"), "--member"),
    (("shoot", "no-such-file.h5"), "FILE.h5"),
    (("shoot", "radial-oscillon", "--periods", "0"), "--periods"),
    (("continue", "radial-oscillon", "--param", "length", "--to", "3", "-o", "x.h5"), "--param"),
    (("continue", "radial-oscillon", "--param", "gamma", "--to", "3.9", "-o", "x.h5"), "--to"),
])
def test_bad_shoot_input_is_one_line_naming_the_field(args, field, tmp_path):
    p = subprocess.run([sys.executable, "-m", "vibsand", *args], capture_output=True, text=True, cwd=tmp_path,
                       timeout=300)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"vibsand: error: {field} ") and "Traceback" not in p.stderr


def test_continue_cli_writes_a_branch_that_plot_draws(tmp_path):
    """`vibsand continue` prints the documented JSON keys, writes a branch file whose points are
    states, and `vibsand plot` draws it."""
    out = tmp_path / "b.h5"
    p = _cli("continue", "radial-oscillon", "--param", "gamma", "--to", "3.2", "--max-points", "3", "-o", str(out),
             "--json", "-q")
    assert p.returncode == 0, p.stderr
    j = json.loads(p.stdout)
    for key in ("param", "values", "amplitude", "stable", "bifurcations"):
        assert key in j
    assert j["param"] == "gamma" and len(j["values"]) == 3 and j["values"][0] < j["values"][1] < j["values"][2]
    assert all(j["stable"])
    st = load_state(str(out), member=2)
    assert st.params["gamma"] == j["values"][2]
    q = _cli("plot", str(out), "-o", str(tmp_path / "plots"))
    assert q.returncode == 0, q.stderr
    assert (tmp_path / "plots" / "branch.png").stat().st_size > 10000


def test_the_derivative_in_alpha_at_the_disk_steps_inward_and_matches_a_wider_quotient(oscillon):
    """alpha = 1 is the end of alpha's range: dP/dalpha there is the quotient over alpha = 1 - eps
    (no member beyond the range, no error), and it agrees with the quotient over a 100 times wider
    step to the quotients' own truncation error."""
    orb, _, res = oscillon
    u = res.u
    pu, _, dp, _ = jacobian(orb, u, param="alpha")
    wide = 1.5e-6
    p_in = orb.flow(u[None], params={"alpha": [1.0 - wide]})[0][0]
    ref = (pu - p_in) / wide
    assert np.linalg.norm(dp - ref) < 1e-3 * np.linalg.norm(ref)
    assert np.linalg.norm(ref) > 0
