"""The stage loop of one time step, written once for array code (NumPy, PyTorch, JAX).

``ssp_step`` runs the stages of a ``vibsand.sim.tableau`` scheme in Shu-Osher form:

    u_0 = u^n,   u_{s+1} = a_s u^n + (1 - a_s) E(u_s),   E(u) = euler(u, rhs(u, t^n + c_s dt), dt)

The state u is a tuple of arrays (h, v); the caller supplies the spatial operator ``rhs`` and
the positivity-limited forward-Euler stage ``euler``. The NumPy reference of the kernels'
scheme (``vibsand.sim.reference``) and the benchmark peers (``vibsand.sim.peers``) both step with it,
so both integrate with the same scheme for every ``time_order`` of ``vibsand.sim.tableau``.
"""
from __future__ import annotations

from vibsand.sim.tableau import Tableau

__all__ = ["blend", "ssp_step"]


def blend(a: float, u0: tuple, ue: tuple) -> tuple:
    """a u0 + (1 - a) ue for each array of the state, as the Warp kernels compute it.

    a = 0 takes ue as it is; equal weights (Heun's 1/2, 1/2) are computed as a (u0 + ue), so
    Heun keeps its historical rounding; other weights as ue + a (u0 - ue), which needs no
    second weight: in float32 the rounded weights of SSP-RK3, 1/3 and 2/3, do not sum to 1,
    and a u0 + (1 - a) ue then drifts (50 periods of the oscillon at 256 cells: 40x the error).
    """
    if a == 0.0:
        return ue
    if a == 1.0 - a:
        return tuple(a * (x0 + xe) for x0, xe in zip(u0, ue))
    return tuple(xe + a * (x0 - xe) for x0, xe in zip(u0, ue))


def ssp_step(tab: Tableau, u0: tuple, t: float, dt: float, rhs, euler, rates0=None) -> tuple:
    """One step of `tab` from state u0 at time t with step dt; returns the new state tuple.

    rhs(u, t_s) -> rates of state u at stage time t_s; euler(u, rates, dt) -> the limited
    forward-Euler state. rates0, where given, is rhs(u0, t) already computed by the caller
    (the reference needs it before the step to choose dt) and is not evaluated again.
    """
    u = u0
    for s in range(tab.stages):
        rates = rates0 if s == 0 and rates0 is not None else rhs(u, t + tab.c[s] * dt)
        u = blend(tab.a[s], u0, euler(u, rates, dt))
    return u
