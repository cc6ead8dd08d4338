"""The benchmark's peers compute the solver's discrete step (vibsand.sim.peers).

A throughput ratio means something only if the peer does the same work: one Heun step of the
peer must equal one step of the NumPy reference of the kernels' scheme (vibsand.sim.reference) to
round-off (for every scheme of vibsand.sim.tableau), and the PyTorch and JAX peers, where
installed, must equal the NumPy peer.
"""
from __future__ import annotations

import numpy as np
import pytest

from vibsand.sim.numpy_step import ssp_step
from vibsand.sim.params import PAPER_OSCILLON
from vibsand.sim.peers import make_heun_step, make_step
from vibsand.sim.reference import ReferenceLayer
from vibsand.sim.solver import Effects

N = 64
LENGTH = 10.0


def _layers(rng, m=3):
    x = np.arange(N) / N
    h = 1.0 + 0.3 * np.cos(2 * np.pi * x)[None, :] + 0.05 * rng.standard_normal((m, N))
    v = 0.3 * np.sin(2 * np.pi * x)[None, :] + 0.05 * rng.standard_normal((m, N))
    return h, v


def _columns(m, dtype=np.float64):
    return {k: np.full((m, 1), val, dtype=dtype) for k, val in PAPER_OSCILLON.items()}


def test_numpy_peer_step_equals_the_reference_scheme_to_roundoff(rng):
    h, v = _layers(rng)
    h[:, 10], v[:, 9], v[:, 10] = 1e-3, -5.0, 5.0     # both faces drain cell 10: the limiter acts
    dx = LENGTH / N
    gam, dt = 0.7, 2e-3
    hp, vp = make_heun_step("numpy")(h, v, _columns(h.shape[0]), gam, dt, dx)
    effects = Effects.oscillon()
    assert effects.boundary == "periodic" and effects.geometry == "planar"
    ref = ReferenceLayer(dict(PAPER_OSCILLON, length=LENGTH), effects, N)
    limited = False
    for k in range(h.shape[0]):
        f, r, _ = ref.rhs(h[k], v[k], gam)
        outflow = np.maximum(f, 0.0) + np.maximum(-np.roll(f, 1), 0.0)
        limited = limited or bool(np.any(outflow * dt > dx * h[k]))
        h1, v1 = ref.euler(h[k], v[k], f, r, dt)
        f, r, _ = ref.rhs(h1, v1, gam)
        h2, v2 = ref.euler(h1, v1, f, r, dt)
        np.testing.assert_allclose(hp[k], 0.5 * (h[k] + h2), rtol=0, atol=1e-14)
        np.testing.assert_allclose(vp[k], 0.5 * (v[k] + v2), rtol=0, atol=1e-14)
    assert np.max(np.abs(hp - h)) > 1e-4     # the step did something
    assert limited, "the limiter never acted: the test would not see a peer without it"


@pytest.mark.parametrize("time_order", [1, 3])
def test_numpy_peer_euler_and_rk3_steps_equal_the_reference_scheme_to_roundoff(rng, time_order):
    h, v = _layers(rng)
    h[:, 10], v[:, 9], v[:, 10] = 1e-3, -5.0, 5.0     # the limiter acts
    dx, gam, dt = LENGTH / N, 0.7, 2e-3
    hp, vp = make_step("numpy", time_order=time_order)(h, v, _columns(h.shape[0]), gam, dt, dx)
    ref = ReferenceLayer(dict(PAPER_OSCILLON, length=LENGTH), Effects.oscillon(), N, time_order=time_order)
    for k in range(h.shape[0]):
        hr, vr = ssp_step(ref.tableau, (h[k], v[k]), 0.0, dt, lambda u, ts: ref.rhs(u[0], u[1], gam)[:2],
                          lambda u, r, dt: ref.euler(u[0], u[1], r[0], r[1], dt))
        np.testing.assert_allclose(hp[k], hr, rtol=0, atol=1e-14)
        np.testing.assert_allclose(vp[k], vr, rtol=0, atol=1e-14)
    assert np.max(np.abs(hp - h)) > 1e-4


def _peer(kind):
    if kind == "torch":
        torch = pytest.importorskip("torch")
        return (lambda a: torch.as_tensor(a)), (lambda a: a.numpy())
    jnp = pytest.importorskip("jax.numpy")
    import jax

    jax.config.update("jax_enable_x64", True)
    return (lambda a: jnp.asarray(a)), (lambda a: np.asarray(a))


@pytest.mark.parametrize("time_order", [2, 3])
@pytest.mark.parametrize("kind", ["torch", "jax"])
def test_gpu_peers_compute_the_numpy_peer_step(rng, kind, time_order):
    to, back = _peer(kind)
    h, v = _layers(rng)
    cols = _columns(h.shape[0])
    dx, gam, dt = LENGTH / N, 0.7, 2e-3
    hn, vn = make_step("numpy", time_order=time_order)(h, v, cols, gam, dt, dx)
    hk, vk = make_step(kind, time_order=time_order)(to(h), to(v), {k: to(a) for k, a in cols.items()}, gam, dt, dx)
    np.testing.assert_allclose(back(hk), hn, rtol=0, atol=1e-13)
    np.testing.assert_allclose(back(vk), vn, rtol=0, atol=1e-13)
