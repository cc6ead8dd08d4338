"""The metric exponent alpha of a radial layer (vibsand.sim.metric, kernels/geometry.py):
face areas r^alpha, cell volumes (r_+^(alpha+1) - r_-^(alpha+1)) / (alpha + 1).

Between the disk (alpha = 1) and the line (alpha = 0) the kernels agree with the NumPy reference,
conserve mass, and the flat layer's multipliers are eq13's at the metric operator's modes. The two
ends against the disk and the planar wall kernels, per kernel, device and precision, are contract
tests (tests/test_contract.py).
"""
import numpy as np
import pytest

from vibsand.errors import InputError
from vibsand.sim import metric
from vibsand.sim.params import RADIAL_OSCILLON, ParamTable
from vibsand.sim.reference import run_reference
from vibsand.sim.solver import Effects, Ensemble

N = 32
RADIAL = Effects.oscillon(geometry="radial", boundary="wall")
PLANAR_WALL = Effects.oscillon(geometry="planar", boundary="wall")
GAMMAS = np.array([2.6, 3.1, 3.5])


def members(**cols):
    """Three radial-oscillon members at GAMMAS (the oscillon IC at r = 0, seeded noise), with `cols`."""
    base = ParamTable({k: np.full(3, v) for k, v in dict(RADIAL_OSCILLON, ic_center=0.0).items()})
    return base.with_columns(gamma=GAMMAS, **{k: np.broadcast_to(np.asarray(v, float), (3,)) for k, v in cols.items()})


def run(pt, effects, *, periods=6, kernel="loop", precision="float64"):
    ens = Ensemble(pt, effects=effects, n_cells=N, precision=precision, kernel=kernel, seeds=np.arange(3))
    start = ens.state()
    win = ens.run(periods)
    return ens, win, start


@pytest.mark.parametrize("alpha", [0.0, 0.3, 0.5, 1.0])
def test_cell_volumes_sum_to_the_volume_of_the_whole_disk(alpha):
    R = 20.0
    w = metric.cell_volumes(64, R / 64, radial=True, alpha=alpha)
    assert w.sum() == pytest.approx(R ** (alpha + 1) / (alpha + 1), rel=1e-13)
    a = metric.face_areas(64, R / 64, radial=True, alpha=alpha)
    assert a[-1] == pytest.approx(R ** alpha, rel=1e-13)


def test_the_general_formulas_at_alpha_one_are_the_disks_to_round_off():
    dx = 20.0 / 64
    for f in (metric.cell_volumes, metric.face_areas):
        disk = f(64, dx, radial=True, alpha=1.0)
        general = f(64, dx, radial=True, alpha=1.0 - 1e-15)
        np.testing.assert_allclose(general, disk, rtol=1e-13)
    assert metric.stability_factor(radial=True, alpha=1.0) == 4.0 / 3.0
    assert metric.stability_factor(radial=True, alpha=0.0) == metric.stability_factor(radial=False)


def test_alpha_one_runs_the_disk_kernel_and_a_metric_kernel_only_where_a_member_needs_it():
    ens, _, _ = run(members(), RADIAL, periods=1)
    assert ens.kernel_flags["alpha_metric"] is False
    ens, _, _ = run(members(alpha=[1.0, 1.0, 0.5]), RADIAL, periods=1)
    assert ens.kernel_flags["alpha_metric"] is True


@pytest.mark.parametrize("alpha", [0.25, 0.5, 0.8])
def test_the_metric_kernel_agrees_with_the_numpy_reference(alpha):
    """float64, 3 periods: the same steps; h to 1e-13 (measured 4e-16), the samples to 1e-10 relative."""
    pt = members(alpha=alpha)
    ens, win, (h0, v0) = run(pt, RADIAL, periods=3)
    obs, hr, vr, steps = run_reference(pt, effects=RADIAL, n_cells=N, initial=(h0, v0), periods=3)
    np.testing.assert_array_equal(win.steps, steps)
    np.testing.assert_allclose(ens.state()[0], hr, rtol=0, atol=1e-13)
    np.testing.assert_allclose(ens.state()[1], vr, rtol=0, atol=1e-12)
    np.testing.assert_allclose(win.obs, obs, rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("alpha", [0.0, 0.3, 0.7, 1.0])
def test_mass_is_conserved_for_every_alpha(alpha):
    """sum_i W_i h_i with the alpha weights: constant to round-off over 6 periods, and equal to the
    host's own weights (vibsand.sim.metric) on the final state."""
    ens, win, _ = run(members(alpha=alpha), RADIAL)
    mass = win.obs[:, :, 2]
    np.testing.assert_allclose(mass, np.repeat(mass[:, :1], mass.shape[1], axis=1), rtol=1e-13)
    h = ens.state()[0]
    w = metric.cell_volumes(N, 20.0 / N, radial=True, alpha=alpha)
    np.testing.assert_allclose(h @ w, mass[:, -1], rtol=1e-13)


def test_a_planar_layer_refuses_a_metric_exponent():
    with pytest.raises(InputError) as e:
        Ensemble(members(alpha=0.5), effects=PLANAR_WALL, n_cells=N)
    assert e.value.field == "alpha" and "radial" in str(e.value)
    with pytest.raises(InputError):
        ParamTable({"alpha": [1.5]})


def _discrete_wavenumbers(n, dx, alpha):
    """q_k = sqrt(mu_k), mu_k the eigenvalues of -Div G of the alpha metric (G: (h_{j+1} - h_j)/dx on the
    inner faces, Div: (a_i f_i - a_{i-1} f_{i-1}) / W_i with no flux through the axis and the wall),
    computed here from the weights alone, ascending; mu_0 = 0 is the mass mode."""
    a = metric.face_areas(n, dx, radial=True, alpha=alpha)
    w = metric.cell_volumes(n, dx, radial=True, alpha=alpha)
    G = (np.eye(n, k=1) - np.eye(n))[: n - 1] / dx                   # cells -> inner faces 0..n-2
    D = np.zeros((n, n - 1))
    for j in range(n - 1):                                           # face j lies between cells j and j+1
        D[j, j] += a[j] / w[j]
        D[j + 1, j] -= a[j] / w[j + 1]
    mu = np.sort(-np.linalg.eigvals(D @ G).real)                     # D G = Div G: mu >= 0
    return np.sqrt(np.maximum(mu, 0.0))


def test_flat_layer_multipliers_at_alpha_half_are_eq13_at_the_metric_operators_modes():
    """The flat layer under the delta kick, alpha = 0.5: the Jacobian's multipliers are eq13's at every
    wavenumber of the discrete operator -Div G of the alpha weights (a separate computation from the
    weights, not the kernels), to 1e-6; and those wavenumbers approach the continuum's, the zeros of
    J_{(1 + alpha)/2}(q R) (modes r^nu J_{-nu}(q r), nu = (1 - alpha)/2), at second order."""
    from scipy.optimize import brentq
    from scipy.special import jv

    from vibsand.orbit.shoot import Orbit, newton
    from vibsand.theory import linear

    alpha, n, omega, R = 0.5, 32, 1.0, 20.0
    prm = dict(omega=omega, D1=2.1, D2=0.12, B0=0.08, v0=6.0, length=R, gamma=0.0, alpha=alpha)
    orb = Orbit(prm, Effects(geometry="radial", boundary="wall"), n, periods=1, drive="delta", safety=0.025)
    res = newton(orb, orb.pack(np.ones(n), np.zeros(n)))
    assert res.converged and res.iterations == 0
    s = res.floquet.multipliers
    q = _discrete_wavenumbers(n, R / n, alpha)
    assert q[0] < 1e-6                                                # the mass mode
    for k in (1, 2, 3, 4, 8):
        for theory in linear.multipliers(q[k], 6.0, 0.08, 2.1, 0.12, 2 * np.pi / omega):
            assert np.abs(s - theory).min() < 1e-6, (k, theory)
    assert abs(res.floquet.neutral - 1.0) < 1e-6
    # the continuum's wavenumbers, and the discrete ones converging to them
    order = 0.5 * (1.0 + alpha)
    xs = np.linspace(0.5, 20.0, 4000)
    f = jv(order, xs)
    zeros = [brentq(lambda x: jv(order, x), xs[i], xs[i + 1]) for i in np.flatnonzero(f[:-1] * f[1:] < 0)][:3]
    errs = [abs(_discrete_wavenumbers(m, R / m, alpha)[1:4] - np.array(zeros) / R).max() for m in (64, 128)]
    assert errs[1] < errs[0] / 3.5                                   # second order: 4x per doubling
