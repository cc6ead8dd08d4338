"""The time scheme as data: explicit strong-stability-preserving Runge-Kutta tableaus.

Every scheme here is written in Shu-Osher form, a convex combination of forward-Euler
stages E(u) = u + dt L(u) (L: the spatial operator, positivity-limited per stage):

    u_0 = u^n
    u_{s+1} = a_s u^n + (1 - a_s) E(u_s)      (stage s evaluated at t^n + c_s dt)
    u^{n+1} = u_S

so each stage is one limited forward-Euler step followed by one blend with the step's start.
Because each stage keeps h >= 0 and the blend is convex, the whole step keeps h >= 0.

    time_order 1  forward Euler          a = (0,)            c = (0,)
    time_order 2  Heun (SSP-RK2)         a = (0, 1/2)        c = (0, 1)
    time_order 3  SSP-RK3 (Shu-Osher)    a = (0, 3/4, 1/3)   c = (0, 1, 1/2)

The Warp integrator (``vibsand.kernels.integrator``) and the NumPy step
(``vibsand.sim.reference``, ``vibsand.sim.peers``) both read the stages from here, so adding a scheme
is one entry in ``TABLEAUS``. No Warp needed to import this module.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Tableau", "TABLEAUS", "TIME_ORDERS", "tableau"]


@dataclass(frozen=True)
class Tableau:
    """One SSP Runge-Kutta scheme in Shu-Osher form (see the module docstring).

    name: label used in docs and benchmarks; order: the order in dt for smooth solutions;
    a[s]: weight of the step's start state in stage s's result (0 for the first stage);
    c[s]: the time of stage s as a fraction of the step.
    """

    name: str
    order: int
    a: tuple[float, ...]
    c: tuple[float, ...]

    def __post_init__(self):
        if len(self.a) != len(self.c) or not self.a:
            raise ValueError(f"tableau {self.name}: a and c need one entry per stage")
        if self.a[0] != 0.0 or self.c[0] != 0.0:
            raise ValueError(f"tableau {self.name}: the first stage starts from u^n at t^n")
        if not all(0.0 <= x < 1.0 for x in self.a):
            raise ValueError(f"tableau {self.name}: every blend weight must lie in [0, 1)")

    @property
    def stages(self) -> int:
        """The number of stages."""
        return len(self.a)

    def blend(self, s: int) -> tuple[float, float]:
        """(weight of u^n, weight of E(u_s)) after stage s."""
        return self.a[s], 1.0 - self.a[s]


EULER = Tableau("forward Euler", 1, a=(0.0,), c=(0.0,))
HEUN = Tableau("Heun (SSP-RK2)", 2, a=(0.0, 0.5), c=(0.0, 1.0))
SSP_RK3 = Tableau("SSP-RK3", 3, a=(0.0, 0.75, 1.0 / 3.0), c=(0.0, 1.0, 0.5))

TABLEAUS = {1: EULER, 2: HEUN, 3: SSP_RK3}
TIME_ORDERS = tuple(TABLEAUS)


def tableau(time_order: int) -> Tableau:
    """The scheme of `time_order`; ValueError naming the allowed orders otherwise."""
    try:
        return TABLEAUS[int(time_order)]
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"time_order = {time_order!r}: allowed {', '.join(map(str, TIME_ORDERS))}") from None
