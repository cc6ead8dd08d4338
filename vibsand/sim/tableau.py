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
is one ``add_scheme(Tableau(...))`` (in the manner of Dedalus's ``@add_scheme``). A tableau checks
itself when it is made (as Diffrax's ``ButcherTableau`` does): its Butcher form (A, b) follows from
the Shu-Osher weights, its stage times c must be A's row sums, and b must meet the order
conditions of the order it claims (sum b = 1; b . c = 1/2; b . c^2 = 1/3 and b . A c = 1/6).
No Warp needed to import this module.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Tableau", "TABLEAUS", "TIME_ORDERS", "tableau", "add_scheme"]

#: tolerance of the consistency and order conditions (exact in binary for the schemes here, up to rounding)
_TOL = 1e-12


@dataclass(frozen=True)
class Tableau:
    """One SSP Runge-Kutta scheme in Shu-Osher form (see the module docstring).

    name: label used in docs and benchmarks; order: the order in dt for smooth solutions;
    a[s]: weight of the step's start state in stage s's result (0 for the first stage);
    c[s]: the time of stage s as a fraction of the step; source: where the scheme comes from.
    Made, it checks c against its Butcher form and the order conditions up to `order` (ValueError).
    """

    name: str
    order: int
    a: tuple[float, ...]
    c: tuple[float, ...]
    source: str = ""

    def __post_init__(self):
        if len(self.a) != len(self.c) or not self.a:
            raise ValueError(f"tableau {self.name}: a and c need one entry per stage")
        if self.a[0] != 0.0 or self.c[0] != 0.0:
            raise ValueError(f"tableau {self.name}: the first stage starts from u^n at t^n")
        if not all(0.0 <= x < 1.0 for x in self.a):
            raise ValueError(f"tableau {self.name}: every blend weight must lie in [0, 1)")
        A, b = self.butcher()
        rows = [sum(r) for r in A]
        if any(abs(r - c) > _TOL for r, c in zip(rows, self.c, strict=True)):
            raise ValueError(f"tableau {self.name}: stage times c = {self.c} are not the row sums of A ({rows})")
        if not 1 <= self.order <= 3:
            raise ValueError(f"tableau {self.name}: order {self.order}: the conditions are checked for 1-3 only")
        bc = sum(x * c for x, c in zip(b, rows, strict=True))
        conditions = [("sum b = 1", sum(b), 1.0), ("b . c = 1/2", bc, 0.5),
                      ("b . c^2 = 1/3", sum(x * c * c for x, c in zip(b, rows, strict=True)), 1.0 / 3.0),
                      ("b . A c = 1/6", sum(x * sum(a * c for a, c in zip(r, rows, strict=True))
                                            for x, r in zip(b, A, strict=True)), 1.0 / 6.0)]
        need = {1: 1, 2: 2, 3: 4}[self.order]
        for what, got, want in conditions[:need]:
            if abs(got - want) > _TOL:
                raise ValueError(f"tableau {self.name}: order {self.order} needs {what}, has {got!r}")

    def butcher(self) -> tuple[tuple[tuple[float, ...], ...], tuple[float, ...]]:
        """(A, b): the Butcher form of the Shu-Osher stages. With Y_0 = u^n and
        Y_{s+1} = a_s u^n + (1 - a_s)(Y_s + dt L(Y_s)): A[s+1][j] = (1 - a_s)(A[s][j] + [j == s]), and b is
        the row after the last stage; A is S x S, strictly lower triangular."""
        S = len(self.a)
        rows = [[0.0] * S]
        for s, a in enumerate(self.a):
            rows.append([(1.0 - a) * (rows[s][j] + (1.0 if j == s else 0.0)) for j in range(S)])
        return tuple(tuple(r) for r in rows[:S]), tuple(rows[S])

    @property
    def stages(self) -> int:
        """The number of stages."""
        return len(self.a)

    def blend(self, s: int) -> tuple[float, float]:
        """(weight of u^n, weight of E(u_s)) after stage s."""
        return self.a[s], 1.0 - self.a[s]


#: the registered schemes, by order (``add_scheme``)
TABLEAUS: dict[int, Tableau] = {}


def add_scheme(t: Tableau) -> Tableau:
    """Register the scheme `t` under its order (ValueError if that order has one); returns it."""
    if t.order in TABLEAUS:
        raise ValueError(f"time_order {t.order} already has the scheme {TABLEAUS[t.order].name}")
    TABLEAUS[t.order] = t
    return t


EULER = add_scheme(Tableau("forward Euler", 1, a=(0.0,), c=(0.0,), source="Euler (1768)"))
HEUN = add_scheme(Tableau("Heun (SSP-RK2)", 2, a=(0.0, 0.5), c=(0.0, 1.0),
                          source="Gottlieb & Shu, Math. Comp. 67, 73 (1998), the optimal two-stage SSP scheme"))
SSP_RK3 = add_scheme(Tableau("SSP-RK3", 3, a=(0.0, 0.75, 1.0 / 3.0), c=(0.0, 1.0, 0.5),
                             source="Shu & Osher, J. Comput. Phys. 77, 439 (1988)"))

TIME_ORDERS = tuple(TABLEAUS)


def tableau(time_order: int) -> Tableau:
    """The scheme of `time_order`; ValueError naming the allowed orders otherwise."""
    try:
        return TABLEAUS[int(time_order)]
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"time_order = {time_order!r}: allowed {', '.join(map(str, TIME_ORDERS))}") from None
