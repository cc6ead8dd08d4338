"""Curves of folds (and period doublings) of periodic states in two parameters.

A fold of a branch of periodic states (``vibsand.orbit.branch``) is a point where the state's
linearisation is singular: a Floquet multiplier of the constant-mass map passes +1 and the
branch turns back in its parameter. Moving a second parameter moves the fold: the folds form
a curve in the plane of two parameters (a, b), the boundary of the region where the state
exists. This module follows that curve by the minimally augmented system (Govaerts,
*Numerical Methods for Bifurcations of Dynamical Equilibria*, SIAM 2000; the method of MatCont
and BifurcationKit), with the unknowns X = (u, mu, a, b):

    G(u; a, b) + mu w = 0          G = P^p(u; a, b) - u, the periodic-state equations
    w . u - m0 = 0                 the mass is kept, as in ``vibsand.orbit.shoot.newton``
    sigma(u; a, b) = 0             the state's linearisation is singular

w is the vector of cell volumes (the mass M = w . u is conserved, so w^T G = 0 and w^T DP = w^T;
mu is an unfolding unknown that is 0 at every solution and makes the system square). sigma is
the last entry of the solution of the bordered system

    [[A, B], [C^T, 0]] [v; sigma] = [0; 1],     A = [[DP - I, w], [w^T, 0]]   (fold)
                                                A = DP + I                    (period doubling)

with B and C fixed vectors near A's left and right null vectors (the last point's): sigma = 0
exactly where A is singular, and v is then A's null vector. Its derivative in any unknown x is
sigma_x = -wa^T A_x v, with wa from the transposed system. The only second derivatives of P it
needs, wa^T (d/dx DP) v, are the derivative of the Jacobian along v: the Jacobian at u and at
u + eps v are taken in ONE launch (``vibsand.orbit.shoot.linearise``: 2 (n + 3) members, the base
states, n columns each and the two parameter columns), v being the last iterate's null vector.

The curve is followed by pseudo-arclength continuation (tangent predictor, Newton corrector on
the hyperplane normal to the tangent), so it is followed through cusps, where it turns back in
the plane. At a **cusp** (a codimension-2 point) the fold's quadratic coefficient
c2 = wa^T D^2 P[v, v] vanishes: a sign change of c2 between two points is located by secant
steps in the arclength. At a period doubling the same machinery follows the curve on which a
multiplier passes -1 (no cusps are sought there).

The problem's map only needs ``flow``, ``params``, ``with_param``, ``mass_weights``, ``size``,
``admissible`` and ``amplitude`` (``vibsand.orbit.shoot.Orbit``); a test passes a closed-form map.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from vibsand.errors import InputError
from vibsand.orbit import branch
from vibsand.orbit.shoot import Floquet, floquet, linearise
from vibsand.sim.metric import check_param
from vibsand.vocabulary import CURVE_PARAMS

__all__ = ["FOLD_KINDS", "CURVE_PARAMS", "MID_FLIGHT", "FoldPoint", "FoldCurve", "locate", "fold_curve", "start",
           "states_at"]

#: the curves this module follows
FOLD_KINDS = ("fold", "period-doubling")
#: parameters a fold curve may be followed in (any pair)
#: the strobe phase fold curves of the ball-driven layer are followed at: mid-flight, where no kick or
#: take-off falls for 1 <= Gamma <= 3.7242 (at phase 0 the landing crosses the sample at Gamma = 2.9735,
#: and the stroboscopic map jumps there, though the orbit does not)
MID_FLIGHT = 0.5
#: second-difference step along the null vector, relative to max(1, |u|)
EPS2 = 1e-3


@dataclass
class FoldPoint:
    """One converged point of a fold curve: parameters (a, b), the state and its linearisation."""

    a: float
    b: float
    u: np.ndarray
    floquet: Floquet
    residual: float               # ||G|| / ||u|| at the last evaluated iterate (the point is it + the last
    #                               Newton increment, of weighted size <= xtol)
    sigma: float                  # the test function (0 up to the Jacobian's error)
    c2: float                     # the fold's quadratic coefficient (its sign change marks a cusp)
    amplitude: float
    s: float = 0.0                # arclength from the start
    tangent: np.ndarray | None = field(default=None, repr=False)
    newton: int = 0               # Newton iterations (= launches) this point took
    increment: float = 0.0        # the weighted size of the last Newton increment: floquet and residual
    #                               are those of the iterate this far from the point (u is the point's)

    @property
    def stable(self) -> bool:
        """The stability of the point's state apart from the critical multiplier (as on a branch)."""
        return self.floquet.stable

    @property
    def critical_multiplier(self) -> tuple:
        """(the multiplier nearest +1, the one nearest -1): on a fold curve the first sits at +1,
        on a period-doubling curve the second at -1."""
        s = self.floquet.multipliers
        return complex(s[int(np.argmin(np.abs(s - 1.0)))]), complex(s[int(np.argmin(np.abs(s + 1.0)))])


@dataclass(repr=False)
class FoldCurve:
    """A curve of folds (or period doublings) in the plane (param, param2); `verdicts`, `states` (K, n) at
    the source's strobe phase, `source`, `member` and `output` where ``vibsand.fold_curve`` filled them."""

    kind: str
    param: str
    param2: str
    points: list = field(default_factory=list)
    cusps: list = field(default_factory=list)        # dicts: param, param2, s, amplitude
    landings: list = field(default_factory=list)     # FoldPoints at the param2 values asked for (``at2``)
    stopped: str = ""
    launches: int = 0
    wall_s: float = 0.0
    verdicts: list = field(default_factory=list)
    states: np.ndarray | None = None
    source: str = ""
    member: int | None = None
    output: str | None = None

    def __repr__(self) -> str:
        c = self.curve
        span = (f"({self.param}, {self.param2}) from ({c[0, 0]:.6g}, {c[0, 1]:.6g}) to ({c[-1, 0]:.6g}, "
                f"{c[-1, 1]:.6g})") if len(c) else "no points"
        return (f"FoldCurve({self.kind}, {len(self.points)} points {span}; {len(self.cusps)} cusps; "
                f"stopped: {self.stopped}; {self.launches_per_point:.2f} launches a point)")

    @property
    def curve(self) -> np.ndarray:
        """(K, 2): [param, param2] of every point."""
        return np.array([[p.a, p.b] for p in self.points]).reshape(-1, 2)

    def joined(self, other: FoldCurve) -> FoldCurve:
        """One curve of this one reversed and `other` (both from the same start, in opposite
        directions): its points in order along the curve, the arclength from this one's far end."""
        if (self.kind, self.param, self.param2) != (other.kind, other.param, other.param2):
            raise InputError("curve", other.param2, "joins only curves of one kind in the same plane")
        far = self.points[-1].s
        pts = [dataclasses.replace(p, s=far - p.s) for p in reversed(self.points)]
        pts += [dataclasses.replace(p, s=far + p.s) for p in other.points[1:]]
        return FoldCurve(kind=self.kind, param=self.param, param2=self.param2, points=pts,
                         cusps=self.cusps + other.cusps, stopped=f"{self.stopped}; {other.stopped}",
                         launches=self.launches + other.launches, wall_s=self.wall_s + other.wall_s)

    @property
    def launches_per_point(self) -> float:
        """Jacobian launches the curve took per point (Newton steps and tangents together)."""
        return self.launches / max(1, len(self.points))

    def to_json(self) -> dict:
        """The curve as JSON-ready numbers: its points (param, param2), cusps, why it stopped, launches."""
        return dict(kind=self.kind, param=self.param, param2=self.param2, curve=self.curve.tolist(),
                    states=len(self.points),
                    cusps=[[c["param"], c["param2"]] for c in self.cusps],
                    stopped=self.stopped, launches=self.launches,
                    launches_per_point=self.launches_per_point, wall_s=self.wall_s,
                    amplitude=[p.amplitude for p in self.points], stable=[bool(p.stable) for p in self.points],
                    max_multiplier=[p.floquet.max_multiplier for p in self.points])


@dataclass
class _Eval:
    """The extended system at one X: residuals, its Jacobian and the linear algebra behind it."""

    H: np.ndarray          # (n + 2,) [G + mu w, w.u - m0, sigma]
    HX: np.ndarray         # (n + 2, n + 3) dH/dX, X = (u, mu, a, b)
    v: np.ndarray          # A's (approximate) null vector
    wa: np.ndarray         # A's (approximate) left null vector
    J: np.ndarray          # DP at u
    c2: float
    residual: float
    second: _Second


@dataclass
class _Second:
    """The second-derivative terms: D = d/de DP(u + e vdir), Da, Db = d/de dP/da, dP/db (u + e vdir)."""

    D: np.ndarray
    Da: np.ndarray
    Db: np.ndarray
    vdir: np.ndarray


class _System:
    def __init__(self, orbit, kind: str, param: str, param2: str, m0: float, eps2: float = EPS2):
        if kind not in FOLD_KINDS:
            raise InputError("--kind", kind, "must be one of " + ", ".join(FOLD_KINDS))
        self.orbit, self.kind, self.pa, self.pb, self.m0, self.eps2 = orbit, kind, param, param2, m0, eps2
        self.w = orbit.mass_weights()
        self.n = orbit.size
        self.launches = 0
        self.members = 0

    def orbit_at(self, a, b):
        return self.orbit.with_param(self.pa, a).with_param(self.pb, b)

    def matrix(self, J) -> np.ndarray:
        n = self.n
        if self.kind == "fold":
            return np.block([[J - np.eye(n), self.w[:, None]], [self.w[None, :], np.zeros((1, 1))]])
        return J + np.eye(n)

    def evaluate(self, X, B, C, vdir, second=None) -> _Eval:
        """H and dH/dX at X = (u, mu, a, b); B, C the bordering vectors; vdir (n,) the direction of
        the second base state (the last null vector's u part). One launch: of both base states, or,
        given `second` (an earlier _Eval's second-derivative terms), of u alone, with sigma's
        derivatives from there (a chord in those terms)."""
        n, w = self.n, self.w
        u, mu, a, b = X[:n], X[n], X[n + 1], X[n + 2]
        if not self.orbit.admissible(u):
            raise InputError("fold", "state", "an iterate left the admissible states (h < 0 or non-finite)")
        scale = max(1.0, float(np.abs(u).max()))
        e = self.eps2 * scale / max(float(np.abs(vdir).max()), 1e-300)
        over = {self.pa: a, self.pb: b}
        bases = [(u, over)] if second is not None else [(u, over), (u + e * vdir, over)]
        lins, _ = linearise(self.orbit, bases, params=(self.pa, self.pb))
        l0 = lins[0]
        self.launches += 1
        self.members += len(bases) * (n + 3)
        A = self.matrix(l0.J)
        m = A.shape[0]
        M = np.block([[A, B[:, None]], [C[None, :], np.zeros((1, 1))]])
        rhs = np.r_[np.zeros(m), 1.0]
        sol = np.linalg.solve(M, rhs)
        adj = np.linalg.solve(M.T, rhs)
        v, sigma, wa = sol[:m], sol[m], adj[:m]
        vu, wu = v[:n], wa[:n]
        if second is None:
            # d/de DP(u + e vdir): with vdir ~ v_u, wa^T (d/dx DP) v = (D^T wa)_x (DP's second derivatives are symmetric)
            l1 = lins[1]
            second = _Second(D=(l1.J - l0.J) / e, Da=(l1.dP[self.pa] - l0.dP[self.pa]) / e,
                             Db=(l1.dP[self.pb] - l0.dP[self.pb]) / e, vdir=vdir.copy())
        D, vd = second.D, second.vdir
        ratio = float(vu @ vd) / float(vd @ vd)       # v_u = ratio vdir + (a part the next iterate corrects)
        s_u = -ratio * (D.T @ wu)
        s_a = -ratio * wu @ second.Da
        s_b = -ratio * wu @ second.Db
        c2 = float(ratio * ratio * wu @ (D @ vd))
        G = l0.P - u + mu * w
        H = np.r_[G, w @ u - self.m0, sigma]
        HX = np.zeros((n + 2, n + 3))
        HX[:n, :n] = l0.J - np.eye(n)
        HX[:n, n] = w
        HX[:n, n + 1] = l0.dP[self.pa]
        HX[:n, n + 2] = l0.dP[self.pb]
        HX[n, :n] = w
        HX[n + 1, :n] = s_u
        HX[n + 1, n + 1] = s_a
        HX[n + 1, n + 2] = s_b
        return _Eval(H=H, HX=HX, v=v, wa=wa, J=l0.J, c2=c2, second=second,
                     residual=float(np.linalg.norm(l0.P - u) / np.linalg.norm(u)))


def _unit(x):
    return x / np.linalg.norm(x)


def _metric(n: int, sa: float, sb: float) -> np.ndarray:
    """The arclength metric's diagonal on X = (u, mu, a, b): 1/n on the state, 1 on mu, 1/s^2 on a, b."""
    return np.r_[np.full(n, 1.0 / n), 1.0, 1.0 / sa ** 2, 1.0 / sb ** 2]


def _initial_vectors(sysm: _System, J):
    """B, C and the second base's direction from the multiplier nearest +1 (fold) or -1 (PD) of DP."""
    orb = sysm.orbit
    fl = floquet(orb, J)
    target = 1.0 if sysm.kind == "fold" else -1.0
    k = fl.right.shape[1]
    j = int(np.argmin(np.abs(fl.multipliers[:k] - target)))
    r = np.real(fl.right[:, j])
    lft = np.real(fl.left[:, j])
    if sysm.kind == "fold":
        return _unit(np.r_[lft, 0.0]), _unit(np.r_[r, 0.0]), _unit(r)
    return _unit(lft), _unit(r), _unit(r)


class _Tracker:
    """Newton on the extended system; keeps B, C and the null direction between points."""

    def __init__(self, sysm: _System, B, C, vdir, tol: float, xtol: float, max_iter: int, chord: bool = True):
        self.s, self.B, self.C, self.vdir, self.chord = sysm, B, C, vdir, chord
        self.tol, self.xtol, self.max_iter = tol, xtol, max_iter
        self.theta = np.nan
        self.increment = 0.0         # the weighted size of the accepted point's last increment

    def newton(self, X0, *, fix_b: bool = False, arc=None):
        """Converge X from X0: with b fixed (``fix_b``), or on the hyperplane arc = (t, X_pred, metric).
        Returns (X, _Eval, iterations) or None if it fails."""
        n = self.s.n
        X = X0.copy()
        prev = prev_step = np.inf
        second = None
        self.theta = np.nan          # the contraction of the last two increments, for the caller's next step
        for it in range(1, self.max_iter + 1):
            try:
                ev = self.s.evaluate(X, self.B, self.C, self.vdir, second=second)
            except InputError:
                return None
            r = max(ev.residual, abs(ev.H[n]) / max(abs(self.s.m0), 1e-300))
            if not np.isfinite(ev.H).all() or (it > 2 and r > 4 * prev and r > self.tol):
                return None
            if fix_b:
                Jm = ev.HX[:, :n + 2]
                dX = np.r_[np.linalg.solve(Jm, -ev.H), 0.0]
            else:
                t, Xp, wt = arc
                Jm = np.vstack([ev.HX, (wt * t)[None, :]])
                dX = np.linalg.solve(Jm, -np.r_[ev.H, (wt * t) @ (X - Xp)])
            self.vdir = _unit(ev.v[:n])
            second = ev.second if self.chord else None
            wX = _metric(n, 1.0, 1.0) if arc is None else arc[2]
            step = float(np.sqrt(np.sum(wX * dX * dX)))
            # converged: the last increment is below xtol (the stored point is X + dX, its linearisation
            # and residual those of X); or the increments stopped shrinking within 10 xtol, the floor
            # that the finite-difference Jacobian's error sets (the state along the null vector is
            # only known to that)
            floor = it >= 3 and step <= 10 * self.xtol and step >= 0.5 * prev_step
            # or, from the second iteration on, the contraction says X + dX is within xtol and tol: Newton
            # here converges linearly (a chord in the second derivatives, a finite-difference Jacobian), at
            # the rate theta of the last two increments, so X + dX lies within theta / (1 - theta) |dX| of the
            # solution and its residual is about theta_r r (Deuflhard, Newton Methods for Nonlinear Problems,
            # 2004, sec. 2.1); this saves the launch that would only confirm it
            th, th_r = step / prev_step, r / prev
            self.theta = th if it >= 2 else np.nan
            contracted = (it >= 2 and th < 0.5 and th / (1.0 - th) * step <= self.xtol and th_r < 0.5
                          and th_r * r <= self.tol)
            if ((step <= self.xtol or floor) and r <= self.tol) or contracted:
                self.increment = step
                return X + dX, ev, it
            # diverging, or contracting too slowly to come within the floor (10 xtol) in the iterations left:
            # give up now, and the caller retries a shorter step, rather than spend those launches
            if it >= 2 and (th >= 1.0 or step * th ** (self.max_iter - it) > 10 * self.xtol):
                return None
            prev, prev_step = r, step
            X = X + dX
        return None

    def accept(self, ev: _Eval) -> None:
        """The new bordering vectors: the accepted point's null vectors."""
        self.B, self.C = _unit(ev.wa), _unit(ev.v)


def _tangent(ev: _Eval, wt, prev=None, direction=None, index=None):
    """The unit tangent (metric wt) of the curve: the null vector of dH/dX."""
    t = np.linalg.svd(ev.HX)[2][-1]
    t = t / np.sqrt(np.sum(wt * t * t))
    if prev is not None:
        if np.sum(wt * t * prev) < 0:
            t = -t
    elif direction is not None and t[index] * direction < 0:
        t = -t
    return t


def _point(tr: _Tracker, X, ev: _Eval, s: float, it: int) -> FoldPoint:
    sysm = tr.s
    n = sysm.n
    u, a, b = X[:n], float(X[n + 1]), float(X[n + 2])
    orb = sysm.orbit_at(a, b)
    return FoldPoint(a=a, b=b, u=u.copy(), floquet=floquet(orb, ev.J), residual=ev.residual, sigma=float(ev.H[n + 1]),
                     c2=ev.c2, amplitude=float(orb.amplitude(u)), s=s, newton=it, increment=tr.increment)


def locate(orbit, u0, param: str, param2: str, *, kind: str = "fold", a0: float | None = None,
           tol: float = 1e-6, xtol: float = 1e-5, max_iter: int = 20):
    """The fold (or period doubling) nearest the state u0 with param2 held at the orbit's value.

    Newton on (u, mu, a) from u0 at a = a0 (default: the orbit's value of `param`), bordered by
    the Floquet vectors of the multiplier nearest +1 (-1). Returns (FoldPoint, tracker data) as
    ``(point, X, ev, tracker)``; raises InputError if Newton does not converge.
    """
    u0 = np.asarray(u0, dtype=np.float64)
    a0 = float(orbit.params[param] if a0 is None else a0)
    b0 = float(orbit.params[param2])
    w = orbit.mass_weights()
    sysm = _System(orbit, kind, param, param2, float(w @ u0))
    lin, _ = linearise(orbit, [(u0, {param: a0, param2: b0})])
    sysm.launches += 1
    B, C, vdir = _initial_vectors(sysm, lin[0].J)
    tr = _Tracker(sysm, B, C, vdir, tol, xtol, max_iter)
    X0 = np.r_[u0, 0.0, a0, b0]
    out = tr.newton(X0, fix_b=True)
    if out is None:
        raise InputError("fold", f"{param} = {a0:g}", f"Newton's method found no {kind} near this state at "
                         f"{param2} = {b0:g}: start from a point of a branch near one (vibsand continue FILE "
                         f"--param {param} --to VALUE -o BRANCH.h5, then the branch file)")
    X, ev, it = out
    tr.accept(ev)
    return _point(tr, X, ev, 0.0, it), X, ev, tr


def fold_curve(orbit, u0, param: str, param2: str, to2: float, *, kind: str = "fold", a0: float | None = None,
               ds: float = 0.02, ds_min: float = 1e-4, ds_max: float = 0.2, max_points: int = 40,
               tol: float = 1e-6, xtol: float = 1e-5, max_iter: int = 6, bounds: dict | None = None,
               scales: tuple | None = None, cusp_tol: float = 1e-7, at2=(), start=None, progress=None) -> FoldCurve:
    """Follow the curve of folds (or period doublings) through the state u0 in (param, param2).

    The first point is ``locate``'s (or ``start``, a tuple it returned). The curve is followed
    towards param2 = to2 by pseudo-arclength steps ds in the metric |du|^2/n + (da/sa)^2 +
    (db/sb)^2 (scales (sa, sb), default max(|value|, 0.1) at the start), adapted between ds_min
    and ds_max. Stops where param2 passes to2, after max_points points, where a parameter leaves
    `bounds` ({name: (lo, hi)}), where the state becomes flat, or where Newton fails at ds_min.
    Cusps (fold curves only) are located to cusp_tol in the arclength. Where the curve passes a
    value of ``at2``, the point at exactly that param2 is solved for too (``FoldCurve.landings``).
    """
    t0 = time.perf_counter()
    if param == param2:
        raise InputError("--param2", param2, "must differ from --param")
    for opt, name in (("--param", param), ("--param2", param2)):
        check_param(name, getattr(getattr(orbit, "effects", None), "geometry", "radial"), opt)
    p0, X, ev, tr = start if start is not None else locate(orbit, u0, param, param2, kind=kind, a0=a0, tol=tol,
                                                           xtol=xtol)
    sysm = tr.s
    tr.max_iter = max_iter
    n = sysm.n
    to2 = float(to2)
    if to2 == p0.b:
        raise InputError("--to2", to2, f"must differ from the start, {param2} = {p0.b:g}")
    sa, sb = scales or (max(abs(p0.a), 0.1), max(abs(p0.b), 0.1))
    wt = _metric(n, sa, sb)
    direction = np.sign(to2 - p0.b)
    bounds = bounds or {}
    cur = FoldCurve(kind=kind, param=param, param2=param2)
    p0.tangent = _tangent(ev, wt, direction=direction, index=n + 2)
    cur.points.append(p0)
    _report(progress, p0)
    p, Xp = p0, X
    hist = [(0.0, X)]                      # (arclength, X) of the last points: the quadratic predictor's
    h = ds
    while len(cur.points) < max_points:
        # near a cusp (c2 -> 0) sigma's derivative along the null vector vanishes: fresh second
        # derivatives every iteration there, a chord in them elsewhere
        tr.chord = abs(p.c2) > 0.25 * abs(p0.c2)
        Xpred = _predict(hist, p.s + h) if len(hist) >= 3 else Xp + h * p.tangent
        out = tr.newton(Xpred, arc=(p.tangent, Xpred, wt))
        if out is None:
            # the contraction grows about as h^2: aim the retry at theta = 0.1 (between a tenth and half the step)
            th = tr.theta
            h *= float(np.clip(np.sqrt(0.1 / th), 0.1, 0.5)) if np.isfinite(th) and th > 0 else 0.5
            if h < ds_min:
                cur.stopped = f"Newton failed at the smallest step ({ds_min:g}) after {param2} = {p.b:.6g}"
                if kind == "fold":
                    _cusp_ahead(cur)
                break
            continue
        Xq, evq, it = out
        tr.accept(evq)
        q = _point(tr, Xq, evq, p.s + h, it)
        q.tangent = _tangent(evq, wt, prev=p.tangent)
        if kind == "fold" and np.sign(q.c2) != np.sign(p.c2) and p.c2 != 0.0:
            _cusp(cur, tr, p, Xp, q, wt, cusp_tol)
        for target in at2:
            if (target - p.b) * (target - q.b) <= 0 and target not in [m.b for m in cur.landings]:
                _land(cur, tr, Xp, p, Xq, q, float(target))
        cur.points.append(q)
        _report(progress, q)
        if (q.b - to2) * direction >= 0:
            cur.stopped = f"{param2} reached {to2:g}"
            break
        off = [nm for nm, val in ((param, q.a), (param2, q.b)) if nm in bounds
               and not (bounds[nm][0] <= val <= bounds[nm][1])]
        if off:
            lo, hi = bounds[off[0]]
            cur.stopped = f"{off[0]} left [{lo:g}, {hi:g}]"
            break
        if q.amplitude < 1e-3:
            cur.stopped = f"the state became flat (amplitude {q.amplitude:.2g})"
            break
        p, Xp = q, Xq
        hist = (hist + [(q.s, Xq)])[-3:]
        h = min(ds_max, h * (1.5 if it <= 2 else 1.0 if it <= 3 else 0.7))
    else:
        cur.stopped = f"max_points = {max_points} reached"
    cur.launches = sysm.launches
    cur.wall_s = time.perf_counter() - t0
    return cur


def _predict(hist, s: float):
    """The quadratic through the last three (arclength, X) points, at arclength s."""
    (s0, x0), (s1, x1), (s2, x2) = hist[-3:]
    l0 = (s - s1) * (s - s2) / ((s0 - s1) * (s0 - s2))
    l1 = (s - s0) * (s - s2) / ((s1 - s0) * (s1 - s2))
    l2 = (s - s0) * (s - s1) / ((s2 - s0) * (s2 - s1))
    return l0 * x0 + l1 * x1 + l2 * x2


def _cusp(cur: FoldCurve, tr: _Tracker, p: FoldPoint, Xp, q: FoldPoint, wt, cusp_tol: float) -> None:
    """Secant steps in the arclength from p for the zero of c2 between p and q."""
    lo, hi, clo, chi = 0.0, q.s - p.s, p.c2, q.c2
    best = (q.s - p.s, q)
    B, C, vdir, chord = tr.B, tr.C, tr.vdir, tr.chord
    tr.chord = False          # c2 from the converged point's own second derivatives
    for _ in range(12):
        s = lo + (hi - lo) * clo / (clo - chi)
        out = tr.newton(Xp + s * p.tangent, arc=(p.tangent, Xp + s * p.tangent, wt))
        if out is None:
            break
        Xm, evm, it = out
        m = _point(tr, Xm, evm, p.s + s, it)
        best = (s, m)
        if abs(evm.c2) == 0.0 or min(abs(s - lo), abs(hi - s)) < cusp_tol:
            break
        if np.sign(evm.c2) == np.sign(clo):
            lo, clo = s, evm.c2
        else:
            hi, chi = s, evm.c2
    tr.B, tr.C, tr.vdir, tr.chord = B, C, vdir, chord
    s, m = best
    cur.cusps.append(dict(param=m.a, param2=m.b, s=m.s, amplitude=m.amplitude, c2=m.c2))


def _cusp_ahead(cur: FoldCurve) -> None:
    """Where the curve ends with c2 falling towards 0 (below a quarter of its first value, and
    shrinking), the cusp it was running into: the zero of c2 extrapolated linearly in the arclength
    from the last two points, marked ``extrapolated``."""
    if len(cur.points) < 3:
        return
    p, q = cur.points[-2], cur.points[-1]
    c0 = cur.points[0].c2
    if not (np.sign(p.c2) == np.sign(q.c2) == np.sign(c0) and abs(q.c2) < abs(p.c2) and abs(q.c2) < 0.25 * abs(c0)):
        return
    f = q.c2 / (p.c2 - q.c2)              # the zero lies f (q - p) beyond q
    cur.cusps.append(dict(param=q.a + f * (q.a - p.a), param2=q.b + f * (q.b - p.b), s=q.s + f * (q.s - p.s),
                          amplitude=q.amplitude, c2=0.0, extrapolated=True))
    cur.stopped += f"; the curve was running into a cusp (c2 = {q.c2:.3g}, from {c0:.3g} at the start)"


def _land(cur: FoldCurve, tr: _Tracker, Xp, p: FoldPoint, Xq, q: FoldPoint, target: float) -> None:
    """The curve's point at param2 = target, between p and q (Newton with param2 held)."""
    n = tr.s.n
    f = (target - p.b) / (q.b - p.b) if q.b != p.b else 0.0
    X0 = Xp + f * (Xq - Xp)
    X0[n + 2] = target
    B, C, vdir = tr.B, tr.C, tr.vdir
    out = tr.newton(X0, fix_b=True)
    tr.B, tr.C, tr.vdir = B, C, vdir
    if out is not None:
        X, ev, it = out
        cur.landings.append(_point(tr, X, ev, p.s + f * (q.s - p.s), it))


def _report(progress, p: FoldPoint) -> None:
    if progress:
        progress(p)


def start(orbit, u0, param: str, param2: str, *, kind: str = "fold", a0: float | None = None,
          search_to: float | None = None, progress=None):
    """The first point of a fold curve from a stored state: (locate's tuple, the orbit it is at).

    A ball-driven orbit is first carried to the strobe phase ``MID_FLIGHT`` (``Orbit.shift``). Then
    the fold (period doubling) nearest u0 is located; where Newton finds none and ``search_to`` is
    given, u0 is first continued in `param` towards search_to until the branch's first fold
    (``vibsand.orbit.branch.continue_branch``), and the fold is located from the bisected point.
    """
    u0 = np.asarray(u0, dtype=np.float64)
    if getattr(orbit, "drive", None) == "ball" and orbit.strobe_phase != MID_FLIGHT:
        U, orbit = orbit.shift(u0[None], MID_FLIGHT)
        u0 = U[0]
    if a0 is not None:
        orbit = orbit.with_param(param, a0)
    try:
        return locate(orbit, u0, param, param2, kind=kind), orbit
    except InputError:
        if search_to is None:
            raise
    br = branch.continue_branch(orbit, u0, param, search_to, stop_after=(kind,), progress=progress)
    hits = [b for b in br.bifurcations if b["kind"] == kind and "point" in b]
    if not hits:
        raise InputError("--to", search_to, f"the branch in {param} from this state has no {kind} before "
                         f"{param} = {search_to:g} ({br.stop_reason})")
    pt = hits[0]["point"]
    orbit = orbit.with_param(param, pt.lam)
    return locate(orbit, pt.u, param, param2, kind=kind), orbit


def states_at(orbit, curve: FoldCurve, phase: float) -> np.ndarray:
    """The curve's states (K, n) carried to the strobe phase `phase` (one launch; each point with its
    own parameters): fold files store them at the phase of the state they started from."""
    U = np.array([p.u for p in curve.points])
    if getattr(orbit, "drive", None) != "ball" or orbit.strobe_phase == phase:
        return U
    cols = {curve.param: np.array([p.a for p in curve.points]), curve.param2: np.array([p.b for p in curve.points])}
    return orbit.shift(U, phase, params=cols)[0]
