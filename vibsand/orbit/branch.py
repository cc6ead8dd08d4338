"""Pseudo-arclength continuation of periodic states in one parameter, with their stability.

The unknowns are x = (u, lam): the state u of the p-period stroboscopic map (``vibsand.orbit.shoot``)
and one parameter lam (gamma, B1, eta, kappa, v_f, D1, D2, omega, ...). Along the branch

    G(u, lam) = P^p(u; lam) - u = 0,     w . u = m0           (the mass is kept)

is followed by a tangent predictor and a corrector on the hyperplane through the predicted
point normal to the tangent t (Keller's pseudo-arclength condition), so the branch is
followed around folds where lam turns back. The arclength is measured in the norm
|x|^2 = |u|^2 / n + lam^2.

* The tangent t spans the null space of [[DP - I, dP/dlam], [w^T, 0]]: the mass row removes
  the neutral mass direction (see ``vibsand.orbit.shoot``).
* The corrector is the chord method: the bordered Jacobian of the last converged point is
  reused, and each iteration costs one member's launch; the Jacobian itself (n + 2 members,
  one launch) is taken once per converged point, where it also gives the Floquet multipliers.
* Bifurcations are located by bisection in the arclength between two converged points where
  a test function changes sign: ``fold`` (t's lam-component changes sign; a real multiplier
  passes +1), ``period-doubling`` (a real multiplier passes -1), ``torus`` (a complex pair
  leaves the unit circle).
* The drive: for lam = gamma the ball's motion is period 1 only up to Gamma = sqrt(4 + pi^2)
  = 3.7242 (``vibsand.theory.ball.GAMMA_PD``), where it period-doubles. Continuation in gamma stops
  there, with the point marked ``drive-period-doubling``: beyond it one drive period is no
  longer the map's period, and the one-period map the branch is made of no longer exists.
  Crossing Gamma = sqrt(1 + pi^2) = 3.2969 (``GAMMA_LOCK``), where the rest phase between
  landing and take-off vanishes, the drive stays period 1 and the branch goes on; the
  crossing is marked ``drive-lock``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from vibsand.errors import InputError, check_range
from vibsand.orbit.shoot import Floquet, Orbit, floquet, jacobian, newton
from vibsand.sim.metric import check_param
from vibsand.sim.params import SPECS
from vibsand.theory.ball import GAMMA_LOCK, GAMMA_PD
from vibsand.vocabulary import CONTINUABLE

__all__ = ["Point", "Branch", "continue_branch", "CONTINUABLE", "BIFURCATION_KINDS"]

#: parameters a branch may be continued in
BIFURCATION_KINDS = ("fold", "period-doubling", "torus", "drive-lock", "drive-period-doubling")


@dataclass
class Point:
    """One converged point of a branch."""

    lam: float
    u: np.ndarray
    tangent: np.ndarray          # (n + 1,) unit tangent (u part, lam part)
    floquet: Floquet
    residual: float
    amplitude: float
    s: float = 0.0               # arclength from the start
    bordered: np.ndarray | None = field(default=None, repr=False)   # [[DP - I, dP/dlam], [w^T, 0]]

    @property
    def stable(self) -> bool:
        """True where every non-neutral Floquet multiplier lies inside the unit circle."""
        return self.floquet.stable


@dataclass(repr=False)
class Branch:
    """A branch of periodic states in one parameter: its points in arclength order, the bifurcations
    located between them and why it ended; `verdicts` (one per point) and `output` (the file written)
    where ``vibsand.continue_branch`` filled them."""

    param: str
    points: list = field(default_factory=list)
    bifurcations: list = field(default_factory=list)   # dicts: param, kind, s, amplitude, multiplier (and the
    #                                                    located Point as "point", where bisection found one)
    stop_reason: str = ""
    jacobians: int = 0
    wall_s: float = 0.0
    verdicts: list = field(default_factory=list)
    output: str | None = None

    def __repr__(self) -> str:
        v = self.values
        span = f"{self.param} {v[0]:.6g} -> {v[-1]:.6g}" if v.size else "no points"
        stab = f", {int(self.stable.sum())} stable" if v.size else ""
        bif = ", ".join(f"{b['kind']} at {b['param']:.6g}" for b in self.bifurcations) or "no bifurcations"
        return (f"Branch({len(self.points)} points, {span}{stab}; {bif}; stopped: {self.stop_reason}; "
                f"{self.jacobians} Jacobians in {self.wall_s:.1f} s)")

    @property
    def values(self) -> np.ndarray:
        """The continued parameter at every point (K,)."""
        return np.array([p.lam for p in self.points])

    @property
    def amplitude(self) -> np.ndarray:
        """The state's amplitude max h - min h at every point (K,)."""
        return np.array([p.amplitude for p in self.points])

    @property
    def stable(self) -> np.ndarray:
        """The stability of every point (K,) bool."""
        return np.array([p.stable for p in self.points])

    def to_json(self) -> dict:
        """The branch as JSON-ready numbers: values, amplitudes, stability, bifurcations, why it stopped."""
        return dict(param=self.param, values=self.values.tolist(), amplitude=self.amplitude.tolist(),
                    stable=[bool(s) for s in self.stable],
                    max_multiplier=[p.floquet.max_multiplier for p in self.points],
                    bifurcations=[{k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in b.items()
                                   if k != "point"} for b in self.bifurcations],
                    stop_reason=self.stop_reason, points=len(self.points), jacobians=self.jacobians,
                    wall_s=self.wall_s)


def _weights(n: int) -> np.ndarray:
    """The arclength metric's diagonal: 1/n on the state, 1 on the parameter."""
    return np.r_[np.full(n, 1.0 / n), 1.0]


def _bordered(J, Jp, w) -> np.ndarray:
    """[[DP - I, dP/dlam], [w^T, 0]]: the linearised branch equations with the mass row."""
    n = J.shape[0]
    return np.block([[J - np.eye(n), Jp[:, None]], [w[None, :], np.zeros((1, 1))]])


def _tangent(J, Jp, w, prev=None, direction=1.0):
    """The branch's unit tangent (weighted norm), signed along `prev` (a tangent, or a state-space
    direction of length n) or, without one, so that the parameter moves in `direction`."""
    n = J.shape[0]
    t = np.linalg.svd(_bordered(J, Jp, w))[2][-1]
    t = t / np.sqrt(np.sum(_weights(n) * t * t))
    if prev is not None:
        if np.sum((_weights(n) * t)[:prev.size] * prev) < 0:
            t = -t
    elif t[-1] * direction < 0:
        t = -t
    return t


class _Continuation:
    def __init__(self, orbit: Orbit, param: str, tol: float, progress):
        self.orbit = orbit
        self.param = param
        self.tol = tol
        self.progress = progress
        self.w = orbit.mass_weights()
        self.jacobians = 0

    def orbit_at(self, lam):
        return self.orbit.with_param(self.param, lam)

    def linearise(self, u, lam):
        """(J, Jp, residual) at (u, lam): one launch."""
        Pu, J, Jp, _ = jacobian(self.orbit_at(lam), u, param=self.param)
        self.jacobians += 1
        return J, Jp, float(np.linalg.norm(Pu - u) / np.linalg.norm(u))

    def residual(self, u, lam):
        Pu, _, status = self.orbit_at(lam).flow(u[None])
        if status[0] != 0:
            return None
        return Pu[0] - u

    def correct(self, x_pred, t, A, m0, max_iter=12):
        """Chord iterations on G = 0, w.u = m0, weighted t.(x - x_pred) = 0; None if they fail."""
        n = x_pred.size - 1
        x = x_pred.copy()
        wt = _weights(n) * t
        # the chord matrix is the same every iteration: factor it once (full column rank n + 1)
        q, rr = np.linalg.qr(np.vstack([A, wt[None, :]]))
        prev = np.inf
        for _ in range(max_iter):
            u, lam = x[:n], x[n]
            if not self.orbit.admissible(u):
                return None
            try:
                F = self.residual(u, lam)
            except InputError:
                return None
            if F is None:
                return None
            r = float(np.linalg.norm(F) / np.linalg.norm(u))
            if r <= self.tol:
                return x, r
            if r > 4 * prev or not np.isfinite(r):
                return None
            prev = r
            rhs = -np.concatenate([F, [self.w @ u - m0], [wt @ (x - x_pred)]])
            x = x + np.linalg.solve(rr, q.T @ rhs)
        return None

    def point(self, x, r, prev_t, s):
        n = x.size - 1
        u, lam = x[:n], x[n]
        J, Jp, _ = self.linearise(u, lam)
        t = _tangent(J, Jp, self.w, prev=prev_t)
        orb = self.orbit_at(lam)
        pt = Point(lam=float(lam), u=u.copy(), tangent=t, floquet=floquet(orb, J), residual=r,
                   amplitude=float(orb.amplitude(u)), s=s)
        pt.bordered = _bordered(J, Jp, self.w)
        return pt

    def step(self, p: Point, ds: float, m0: float):
        """The next converged point at arclength ds from p, or None."""
        x0 = np.r_[p.u, p.lam]
        out = self.correct(x0 + ds * p.tangent, p.tangent, p.bordered, m0)
        if out is None:
            return None
        x, r = out
        return self.point(x, r, p.tangent, p.s + ds)


def _tests(p: Point) -> dict:
    """Test functions whose sign changes mark bifurcations between two points."""
    s = p.floquet.multipliers
    real = np.abs(s.imag) < 1e-9 * np.maximum(1.0, np.abs(s))
    cplx_out = int(np.sum((~real) & (np.abs(s) > 1.0)))
    return {"fold": float(np.sign(p.tangent[-1])),
            "period-doubling": float(np.sum(real & (s.real < -1.0))),
            "torus": float(cplx_out)}


def continue_branch(orbit: Orbit, u0, param: str, to: float, *, ds: float = 0.02, ds_min: float = 1e-4,
                    ds_max: float = 0.1, max_points: int = 200, tol: float = 1e-9, bisections: int = 8,
                    newton_tol: float = 1e-10, stop_after: tuple = (), progress=None, converged: bool = False,
                    orient=None) -> Branch:
    """Follow the periodic state u0 of `orbit` in `param` towards `to`.

    The start is first converged by ``vibsand.orbit.shoot.newton``, unless `converged` says u0 is a
    periodic state already (a fold curve's point: at a fold Newton's matrix is singular, so Newton
    converges slowly there, while the arclength corrector does not). The first tangent moves `param`
    towards `to`, or, given `orient` (a state-space direction, length n), has a positive weighted
    product with it: at a fold the tangent is the null vector, and its sign picks the side of the
    branch to follow. ds is the first arclength step,
    adapted between ds_min and ds_max (halved when the corrector fails, grown by 1.5 after an
    easy point). Stops when `param` passes `to`, after max_points points, at the drive's period
    doubling (param gamma), after the first bifurcation of a kind in `stop_after` (e.g.
    ("fold",) to locate one fold), or where the corrector fails at ds_min (the reason is
    recorded).
    """
    if param not in CONTINUABLE:
        raise InputError("--param", param, "must be one of " + ", ".join(CONTINUABLE))
    check_param(param, getattr(getattr(orbit, "effects", None), "geometry", "radial"), "--param")
    lam0 = float(orbit.params[param])
    to = float(to)
    if to == lam0:
        raise InputError("--to", to, f"must differ from the start, {param} = {lam0:g}")
    if param == "gamma":
        check_range("--to", to, 1.0, GAMMA_PD)
    ds = check_range("--step", ds, 0.0, 1.0, lo_open=True)
    t_start = time.perf_counter()
    direction = np.sign(to - lam0)
    c = _Continuation(orbit, param, tol, progress)
    br = Branch(param=param)
    if converged:
        u = np.asarray(u0, dtype=np.float64)
    else:
        start = newton(orbit, u0, tol=newton_tol)
        c.jacobians += len(start.residuals)
        if not start.converged:
            raise InputError("start", "not converged", "Newton's method found no periodic state near the stored "
                             "one: " + start.reason)
        u = start.u
    J, Jp, r = c.linearise(u, lam0)
    orient = None if orient is None else np.asarray(orient, dtype=np.float64)
    if orient is not None and orient.shape != u.shape:
        raise ValueError(f"orient: shape {orient.shape}, the state's is {u.shape}")
    t = _tangent(J, Jp, c.w, prev=orient, direction=direction)
    p = Point(lam=lam0, u=u, tangent=t, floquet=floquet(orbit, J), residual=r, amplitude=float(orbit.amplitude(u)))
    p.bordered = _bordered(J, Jp, c.w)
    m0 = float(c.w @ u)
    br.points.append(p)
    _report(progress, p)
    # the step in the weighted norm: scale the user's step (in param units) to the metric
    h = ds
    # where `to` lies inside param's allowed range, its ends bound the branch: a step that would leave
    # it lands on the end (the homotopy in alpha ends at 0 and 1); a map that does not validate its
    # parameters (a toy map) may be continued through any value
    bounded = _edge_crossed(param, to) is None
    while len(br.points) < max_points:
        if param == "gamma" and p.lam + h * p.tangent[-1] > GAMMA_PD:
            # the one-period map ends at the drive's period doubling: land just short of it, then stop
            if GAMMA_PD - p.lam < 1e-4:
                br.bifurcations.append(dict(param=GAMMA_PD, kind="drive-period-doubling", s=p.s,
                                            amplitude=p.amplitude, multiplier=p.floquet.max_multiplier))
                br.stop_reason = (f"Gamma reached sqrt(4 + pi^2) = {GAMMA_PD:.4f}, where the ball's motion "
                                  "period-doubles: beyond it the one-period stroboscopic map is not the drive's period")
                break
            h = (GAMMA_PD - 5e-5 - p.lam) / p.tangent[-1]
        edge = _edge_crossed(param, p.lam + h * p.tangent[-1]) if bounded else None
        if edge is not None and abs(edge - p.lam) <= 1e-3 * max(1.0, abs(edge)):
            br.stop_reason = f"{param} reached the end of its allowed range, {edge:g}"
            break
        if edge is not None and p.tangent[-1] != 0.0:
            h = (edge - p.lam) / p.tangent[-1]     # land on the end of the range (alpha = 0 or 1)
        try:
            q = c.step(p, h, m0)
        except InputError as e:      # the map is not differentiable at the new point: a smaller step
            q, last_error = None, str(e)
        else:
            last_error = ""
        if q is None:
            h *= 0.5
            if h < ds_min:
                br.stop_reason = (f"the corrector failed at the smallest step ({ds_min:g}) after {param} = {p.lam:.6g}"
                                  + (f" ({last_error})" if last_error else ""))
                break
            continue
        if param == "gamma" and q.lam > GAMMA_PD:
            # back off to the drive's period doubling: the one-period map ends there
            br.bifurcations.append(dict(param=GAMMA_PD, kind="drive-period-doubling", s=q.s, amplitude=p.amplitude,
                                        multiplier=p.floquet.max_multiplier))
            br.stop_reason = (f"Gamma reached sqrt(4 + pi^2) = {GAMMA_PD:.4f}, where the ball's motion period-doubles: "
                              "beyond it the one-period stroboscopic map is not the drive's period")
            break
        _locate(c, br, p, q, m0, bisections)
        if param == "gamma" and (p.lam - GAMMA_LOCK) * (q.lam - GAMMA_LOCK) < 0:
            br.bifurcations.append(dict(param=GAMMA_LOCK, kind="drive-lock", s=0.5 * (p.s + q.s),
                                        amplitude=0.5 * (p.amplitude + q.amplitude), multiplier=float("nan")))
        br.points.append(q)
        _report(progress, q)
        hit = [b["kind"] for b in br.bifurcations if b["kind"] in stop_after]
        if hit:
            br.stop_reason = f"stopped after the first {hit[0]}"
            break
        if (q.lam - to) * direction >= -1e-9 * max(1.0, abs(to)):
            br.stop_reason = f"{param} reached {to:g}"
            break
        if q.amplitude < 1e-3:
            br.stop_reason = f"the state became flat (amplitude {q.amplitude:.2g})"
            break
        p = q
        h = min(ds_max, h * 1.5)
    else:
        br.stop_reason = f"max_points = {max_points} reached"
    br.jacobians = c.jacobians
    br.wall_s = time.perf_counter() - t_start
    return br


def _edge_crossed(param: str, lam: float):
    """The end of `param`'s allowed range that lam lies beyond, or None inside it (or for a test map's
    parameter, which has no range)."""
    spec = SPECS.get(param)
    return None if spec is None else spec.beyond(lam)


def _report(progress, p: Point) -> None:
    if progress:
        progress(p)


def _locate(c: _Continuation, br: Branch, p: Point, q: Point, m0: float, bisections: int) -> None:
    """Bisect in the arclength for each test function that changed sign between p and q."""
    tp, tq = _tests(p), _tests(q)
    for kind in ("fold", "period-doubling", "torus"):
        if tp[kind] == tq[kind]:
            continue
        lo, hi = 0.0, q.s - p.s
        best = q
        for _ in range(bisections):
            mid = 0.5 * (lo + hi)
            try:
                m = c.step(p, mid, m0)
            except InputError:
                m = None
            if m is None:
                break
            if _tests(m)[kind] == tp[kind]:
                lo = mid
            else:
                hi, best = mid, m
        mult = best.floquet.multipliers
        if kind == "fold":
            j = int(np.argmin(np.abs(mult - 1.0)))
        elif kind == "period-doubling":
            j = int(np.argmin(np.abs(mult + 1.0)))
        else:
            j = 0
        br.bifurcations.append(dict(param=float(best.lam), kind=kind, s=float(best.s), amplitude=float(best.amplitude),
                                    multiplier=[float(mult[j].real), float(mult[j].imag)],
                                    bracket=float(hi - lo), point=best))
