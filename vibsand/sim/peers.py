"""The solver's discrete step written once for any array library (NumPy, PyTorch, JAX).

Used by the benchmarks to time peers of the *same* scheme side by side with the Warp
kernels: planar periodic layers, staggered finite volumes, the positivity-limited mass
flux, the SSP Runge-Kutta schemes of ``vibsand.sim.tableau`` (Heun by default) stepped by the
stage loop the NumPy reference uses (``vibsand.sim.numpy_step``), one fixed time step per
member, all oscillon effects with the contact acceleration held at a constant gamma for
the step. The per-step stability estimate and
the event logic of the production kernel are left out (they only favour the peers).
"""
from __future__ import annotations

import numpy as np

from vibsand.sim.numpy_step import ssp_step
from vibsand.sim.tableau import tableau

__all__ = ["make_heun_step", "make_step", "namespace"]


def namespace(kind: str):
    """(xp, roll, where, maximum, minimum) for 'numpy', 'torch' or 'jax'."""
    if kind == "numpy":
        return np, (lambda a, s: np.roll(a, s, axis=1)), np.where, np.maximum, np.minimum
    if kind == "torch":
        import torch

        return torch, (lambda a, s: torch.roll(a, s, dims=1)), torch.where, torch.maximum, torch.minimum
    if kind == "jax":
        import jax.numpy as jnp

        return jnp, (lambda a, s: jnp.roll(a, s, axis=1)), jnp.where, jnp.maximum, jnp.minimum
    raise ValueError(kind)


def make_step(kind: str, *, oscillon: bool = True, time_order: int = 2):
    """Return step(h, v, p, gam, dt, dx) -> (h, v) for (M, N) arrays; p holds (M, 1) columns.

    One step of the ``vibsand.sim.tableau`` scheme of `time_order` (1 forward Euler, 2 Heun,
    3 SSP-RK3) through the stage loop of ``vibsand.sim.numpy_step``; gam is held for every stage.
    """
    xp, roll, where, maximum, minimum = namespace(kind)
    tab = tableau(time_order)

    def rhs(h, v, p, gam, dx):
        inv_dx = 1.0 / dx
        hr = roll(h, -1)
        hx = (hr - h) * inv_dx
        hf = 0.5 * (h + hr)
        vl = roll(v, 1)
        if oscillon:
            d1 = p["D1"] * hf
            vc = (0.5 * (v + vl)) / p["v_f"]
            d2 = p["D2"] * h * (1.0 + p["eta"] * xp.exp(-vc * vc))
            s = hx / p["kappa"]
            b = p["B0"] * (1.0 + p["B1"] * xp.exp(-s * s))
        else:
            d1, d2, b = p["D1"], p["D2"], p["B0"]
        flux = v * hf - d1 * hx
        sig = d2 * (v - vl) * inv_dx
        total = (roll(sig, -1) - sig) * inv_dx - b * v
        if oscillon:
            total = total - gam * hx / xp.sqrt(1.0 + hx * hx)
            vr = roll(v, -1)
            nu = maximum(0.5 * dx * abs(v) - minimum(d2, roll(d2, -1)), 0.0 * v)
            total = total + (-v * (vr - vl) * 0.5 + nu * (vr - 2.0 * v + vl) * inv_dx) * inv_dx
        return flux, total

    def euler(h, v, flux, rv, dt, dx):
        out = maximum(flux, 0.0 * flux) + maximum(-roll(flux, 1), 0.0 * flux)
        avail = dx * maximum(h, 0.0 * h)
        need = out * dt
        theta = where(need > avail, avail / where(need > avail, need, 1.0 + 0.0 * need), 1.0 + 0.0 * need)
        g = where(flux > 0, flux * theta, flux * roll(theta, -1))
        hn = maximum(h - dt * (g - roll(g, 1)) / dx, 0.0 * h)
        return hn, v + dt * rv

    def step(h, v, p, gam, dt, dx):
        return ssp_step(tab, (h, v), 0.0, dt, lambda u, ts: rhs(u[0], u[1], p, gam, dx),
                        lambda u, r, dt: euler(u[0], u[1], r[0], r[1], dt, dx))

    return step


def make_heun_step(kind: str, *, oscillon: bool = True):
    """make_step with Heun (time_order 2), the scheme the production kernels run by default."""
    return make_step(kind, oscillon=oscillon, time_order=2)
