"""Periodic states of the stroboscopic map, their Floquet multipliers, and Newton's method.

A layer sampled once per drive period at the strobe phase defines the stroboscopic map
P: u -> u(t + T), with u = (h at the cell centres, v at the faces) the discrete state of
``vibsand.sim.solver`` (at a wall the last face's v is 0 and is left out of u). An oscillon of
period p is a fixed point of P^p:

    F(u) = P^p(u) - u = 0.

Newton's method solves it in float64 with the Jacobian DP^p by forward differences, and
every column of that Jacobian is a member of ONE ensemble launch: the n perturbed states
u + eps_j e_j and the base state u advance together (n + 1 members; n = 2N - 1 at a wall,
2N periodic). The map is the production scheme itself (adaptive time steps, the ball's
kicks and contact phase): a converged state is exactly what long time stepping reaches.

Mass. The scheme conserves M(u) = w . u (w: the cells' volumes on the h entries, 0 on v) to
round-off, so w^T DP^p = w^T: DP^p has the multiplier 1 with left vector w, F's Jacobian is
singular, and the periodic states form a one-parameter family labelled by their mass. Newton
fixes the mass with the constraint w . du = 0, solving the consistent overdetermined system
[J; w^T] du = [-F; 0] in the least-squares sense (J has full rank on the constraint plane).
The multipliers reported as the state's stability are those of DP^p restricted to the
invariant subspace w . x = 0 (Q^T DP^p Q with Q an orthonormal basis of it); the one left
over, trace(DP^p) - trace(Q^T DP^p Q), is the ``neutral`` multiplier of the mass direction
(1 up to the finite-difference error). A planar periodic layer has a second neutral
direction, translation; it stays among the multipliers (close to 1) and is reported as such.

Step counts. Adaptive time steps make P piecewise smooth: where a perturbation changes a
member's number of steps, its difference quotient is not a derivative. Every column is
checked against the base member's step count and retaken with the opposite sign where they
differ (``jacobian``).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from vibsand.errors import InputError, check_range
from vibsand.scan.verdict import VERDICTS, Thresholds, classify
from vibsand.sim.metric import cell_volumes, check_alpha
from vibsand.sim.params import SPECS, ParamTable
from vibsand.sim.solver import DEFAULT_SAFETY, STATUS_NAMES, Effects, Ensemble

__all__ = ["Orbit", "ShootResult", "Floquet", "Linearisation", "floquet", "newton", "jacobian",
           "linearise", "state_verdicts"]

#: relative size of a finite-difference perturbation: sqrt(float64 epsilon), scaled by max(1, |u_j|)
FD_EPS = 1.5e-8


@dataclass(frozen=True)
class Orbit:
    """One layer's periodic-orbit problem: the map P^p of its scheme.

    params      dict of scalars (any vibsand.sim.params.SPECS name; the rest take defaults)
    effects     Effects (effect set, geometry, boundary)
    cells       N, cells of the layer
    periods     p, drive periods of the orbit (2 for the oscillon's peak-crater cycle)
    drive       "ball" or "delta"; safety, strobe_phase, ball_seed as in Ensemble
    device      Warp device of the launches
    """

    params: dict
    effects: Effects
    cells: int
    periods: int = 2
    drive: str = "ball"
    safety: float = DEFAULT_SAFETY
    strobe_phase: float = 0.0
    ball_seed: int = 0
    device: str = "cpu"

    def __post_init__(self):
        p = {k: float(v) for k, v in self.params.items()}
        p["noise"] = 0.0                       # the map is deterministic: no seeded noise
        ParamTable({k: np.array([v]) for k, v in p.items()})   # validated like any member
        check_alpha(p.get("alpha", 1.0), self.effects.geometry)
        object.__setattr__(self, "params", p)
        check_range("--periods", self.periods, 1, 64)
        object.__setattr__(self, "periods", int(self.periods))
        check_range("grid.cells", self.cells, 8, 1 << 16)

    @property
    def wall(self) -> bool:
        """True for a layer with walls (the last face velocity is fixed at 0, not an unknown)."""
        return self.effects.boundary == "wall"

    @property
    def size(self) -> int:
        """n, the length of the state vector u."""
        return 2 * self.cells - (1 if self.wall else 0)

    def with_param(self, name: str, value: float) -> Orbit:
        """The same orbit with one parameter changed (`name` = `value`)."""
        return dataclasses.replace(self, params={**self.params, name: float(value)})

    # -- state vectors -----------------------------------------------------------------
    def pack(self, h, v) -> np.ndarray:
        """u from (h, v), each (..., N): (..., n)."""
        h = np.asarray(h, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        nv = self.cells - 1 if self.wall else self.cells
        return np.concatenate([h, v[..., :nv]], axis=-1)

    def unpack(self, u):
        """(h, v), each (..., N), from u (..., n); v at the wall face is 0."""
        u = np.asarray(u, dtype=np.float64)
        n = self.cells
        h = u[..., :n]
        v = np.zeros(u.shape[:-1] + (n,))
        v[..., : u.shape[-1] - n] = u[..., n:]
        return h, v

    # -- the map -----------------------------------------------------------------------
    def ensemble(self, U, *, params=None) -> Ensemble:
        """An Ensemble (float64, no noise) started from the states U (K, n), one member a row.

        params: optional dict of (K,) columns overriding the orbit's parameters per row
        (a continuation's parameter column, a branch's values)."""
        U = np.atleast_2d(np.asarray(U, dtype=np.float64))
        k = U.shape[0]
        cols = {name: np.full(k, val) for name, val in self.params.items()}
        for name, col in (params or {}).items():
            cols[name] = np.broadcast_to(np.asarray(col, dtype=np.float64), (k,)).copy()
        h, v = self.unpack(U)
        return Ensemble(ParamTable(cols), effects=self.effects, n_cells=self.cells, drive=self.drive,
                        precision="float64", device=self.device, safety=self.safety,
                        strobe_phase=self.strobe_phase, ic="given", initial=(h, v), ball_seed=self.ball_seed)

    def flow(self, U, *, params=None, periods=None):
        """Advance the states U (K, n) by `periods` (default p) drive periods, in one launch.

        Returns (P(U) (K, n), steps (K,), status (K,)); `params` as in ``ensemble``.
        """
        ens = self.ensemble(U, params=params)
        self._check_drive(ens)
        ens.advance(int(periods or self.periods))
        h1, v1 = ens.state()
        return self.pack(h1, v1), ens.total_steps.copy(), ens.status.numpy().copy()

    def shift(self, U, phase: float, *, params=None):
        """The states U (K, n) at this orbit's strobe phase carried forward to the strobe phase
        `phase` (a fraction of a period; the next such instant), and the orbit sampled there:
        (U', orbit'). A periodic state stays periodic (the map at another phase is conjugate to
        this one: the same multipliers); one launch. `params` as in ``ensemble``."""
        check_range("strobe_phase", phase, 0.0, 1.0, hi_open=True)
        frac = (float(phase) - self.strobe_phase) % 1.0
        moved = dataclasses.replace(self, strobe_phase=float(phase))
        if frac == 0.0:
            return np.atleast_2d(np.asarray(U, dtype=np.float64)).copy(), moved
        ens = self.ensemble(U, params=params)
        self._check_drive(ens)
        ens.advance_fraction(frac)
        h1, v1 = ens.state()
        return self.pack(h1, v1), moved

    def _check_drive(self, ens: Ensemble) -> None:
        span = np.asarray(ens.schedule.span)
        if (span > 1).any() or np.asarray(ens.schedule.chaotic).any():
            g = float(np.asarray(ens.params["gamma"])[int(np.argmax(span))])
            raise InputError("gamma", g, "the ball's motion is not period 1 there (it repeats after "
                             f"{int(span.max())} periods or not at all): the stroboscopic map of one drive period "
                             "is not autonomous; shooting needs a period-1 drive (1 <= Gamma <= 3.7242 or "
                             "Gamma < 1)")

    def mass_weights(self) -> np.ndarray:
        """w (n,): M(u) = w . u is the conserved mass (the cell volumes W_i of vibsand.sim.metric; 0 on v)."""
        n = self.cells
        dx = self.params.get("length", SPECS["length"].default) / n
        cell = cell_volumes(n, dx, radial=self.effects.geometry == "radial",
                            alpha=self.params.get("alpha", SPECS["alpha"].default))
        return np.concatenate([cell, np.zeros(self.size - n)])

    def admissible(self, u) -> bool:
        """u is a state the solver accepts: finite, h >= 0."""
        u = np.asarray(u)
        return bool(np.isfinite(u).all() and (u[: self.cells] >= 0).all())

    def amplitude(self, u) -> np.ndarray:
        """max h - min h of u (the stroboscopic amplitude)."""
        h, _ = self.unpack(u)
        return h.max(-1) - h.min(-1)


def jacobian(orbit: Orbit, u, *, param: str | None = None, eps: float = FD_EPS):
    """(P^p(u), DP^p(u), dP^p/dparam or None, launches): the map and its derivatives at u.

    One launch of n + 1 members (n + 2 with `param`): the base state and one forward
    difference per column. A column whose member took a different number of time steps
    than the base member (the perturbation crossed a step-count change) is retaken with
    the opposite sign in a second, small launch (``linearise``).
    """
    (lin,), launches = linearise(orbit, [(u, None)], params=(param,) if param is not None else (), eps=eps)
    return lin.P, lin.J, (lin.dP[param] if param is not None else None), launches


@dataclass(frozen=True)
class Linearisation:
    """The map at one base point and its derivatives there: P (n,), J = DP^p (n, n), dP {name: (n,)}
    (the derivative in each parameter asked for), steps (the base member's time steps)."""

    P: np.ndarray
    J: np.ndarray
    dP: dict
    steps: int


def linearise(orbit: Orbit, bases, *, params=(), eps: float = FD_EPS):
    """The map and its Jacobian at several base points in ONE launch: ([Linearisation], launches).

    bases: a list of (u (n,), overrides) with overrides a dict {name: value} of parameters that
    differ from the orbit's at that base (or None). params: names whose derivative dP/dname is
    taken at every base (one more member each). The launch holds, per base, the base member, n
    perturbed states and one member per parameter: len(bases) (n + 1 + len(params)) members.
    A column whose member took another number of time steps than its base member is retaken with
    the opposite sign in a second, small launch (see ``jacobian``).
    """
    params = tuple(params)
    nb = len(bases)
    us = [np.asarray(u, dtype=np.float64) for u, _ in bases]
    n = us[0].size
    rows = n + 1 + len(params)
    names = sorted({k for _, o in bases for k in (o or {})} | set(params))
    U = np.empty((nb * rows, n))
    cols = {k: np.empty(nb * rows) for k in names}
    du, dpar, p0 = [], [], []
    for b, (u, (_, over)) in enumerate(zip(us, bases)):
        vals = {k: float((over or {})[k] if k in (over or {}) else
                          orbit.params[k] if k in orbit.params else SPECS[k].default) for k in names}
        p0.append(vals)
        d = eps * np.maximum(1.0, np.abs(u))
        du.append(d)
        dpar.append({k: _inward(k, vals[k], eps * max(1.0, abs(vals[k]))) for k in params})
        blk = slice(b * rows, (b + 1) * rows)
        U[blk] = u
        U[b * rows + 1 + np.arange(n), np.arange(n)] += d
        for k in names:
            cols[k][blk] = vals[k]
        for j, k in enumerate(params):
            cols[k][b * rows + n + 1 + j] += dpar[b][k]
    PU, steps, status = orbit.flow(U, params=cols or None)
    launches = 1
    sign = np.ones(nb * rows)
    redo = []
    for b in range(nb):
        base = b * rows
        _raise_on_status(status[base], "the base state" + (f" {b}" if nb > 1 else ""))
        bad = np.flatnonzero((steps[base + 1:base + rows] != steps[base]) | (status[base + 1:base + rows] != 0))
        redo += [(b, int(i)) for i in bad]
    # a parameter at the end of its range (alpha = 1) has no mirrored member: its one-sided quotient
    # stays, since the column only steers the predictor and the chord corrector
    redo = [(b, i) for b, i in redo if i < n or _mirrored_inside(params[i - n], p0[b][params[i - n]],
                                                                 dpar[b][params[i - n]])]
    if redo:
        U2 = np.array([U[b * rows + 1 + i] for b, i in redo])
        cols2 = {k: np.array([p0[b][k] for b, _ in redo]) for k in names}
        for r_, (b, i) in enumerate(redo):
            if i < n:
                U2[r_, i] = us[b][i] - du[b][i]
            else:
                k = params[i - n]
                cols2[k][r_] = p0[b][k] - dpar[b][k]
        P2, steps2, status2 = orbit.flow(U2, params=cols2 or None)
        launches += 1
        for r_, (b, i) in enumerate(redo):
            base, row = b * rows, b * rows + 1 + i
            if steps2[r_] == steps[base] and status2[r_] == 0:
                PU[row] = P2[r_]
                sign[row] = -1.0
                continue
            # both one-sided members changed their step count. A sliver step (an event pair a
            # rounding error apart, as the locked ball's landing and take-off) changes the count
            # but not the map: then the two one-sided quotients agree, and their mean is the
            # central difference. A real jump makes them differ by jump / eps.
            hi = du[b][i] if i < n else dpar[b][params[i - n]]
            fwd = (PU[row] - PU[base]) / hi
            bwd = (PU[base] - P2[r_]) / hi
            scale = max(np.linalg.norm(fwd), np.linalg.norm(bwd), 1e-300)
            if i >= n and status[row] == 0 and status2[r_] == 0 and np.linalg.norm(fwd - bwd) > 1e-3 * scale:
                # a parameter column: where P hardly depends on it (the locked ball's kicks do not
                # depend on Gamma) a step-count change dominates eps-sized quotients; a central
                # difference over 1000 eps makes that error 1000 times smaller. The column only
                # steers the predictor and the chord corrector, which solve P(u) = u exactly.
                k = params[i - n]
                room = SPECS[k].room(p0[b][k]) if k in SPECS else np.inf
                wide = np.copysign(min(1e3 * abs(hi), 0.5 * room), hi)   # inside the range
                wcols = {q: np.full(2, p0[b][q]) for q in names}
                wcols[k] = np.array([p0[b][k] + wide, p0[b][k] - wide])
                Pw, _, stw = orbit.flow(np.vstack([us[b], us[b]]), params=wcols)
                launches += 1
                if (stw == 0).all():
                    PU[row] = PU[base] + 0.5 * (Pw[0] - Pw[1]) / wide * hi
                    continue
            if status[row] != 0 or status2[r_] != 0 or np.linalg.norm(fwd - bwd) > 1e-3 * scale:
                raise InputError("shoot", f"column {int(i)}", "the map is not differentiable there: both "
                                 "one-sided perturbations change the number of time steps and disagree")
            PU[row] = PU[base] + 0.5 * (fwd + bwd) * hi
    out = []
    for b in range(nb):
        base = b * rows
        J = (PU[base + 1:base + n + 1] - PU[base]).T / (sign[base + 1:base + n + 1] * du[b])[None, :]
        dP = {k: (PU[base + n + 1 + j] - PU[base]) / (sign[base + n + 1 + j] * dpar[b][k]) for j, k in enumerate(params)}
        out.append(Linearisation(P=PU[base].copy(), J=J, dP=dP, steps=int(steps[base])))
    return out, launches


def _inward(name: str, value: float, step: float) -> float:
    """The step of a difference quotient in parameter `name` from `value`: `step`, or -step where
    value + step would leave the parameter's allowed range (alpha = 1, gamma = 8). A name outside
    vibsand.sim.params.SPECS (a test map's) has no range."""
    spec = SPECS.get(name)
    return -step if spec is not None and spec.beyond(value + step) is not None else step


def _mirrored_inside(name: str, value: float, step: float) -> bool:
    """value - step is allowed for parameter `name` (always, for a name outside SPECS)."""
    spec = SPECS.get(name)
    return spec is None or spec.beyond(value - step) is None


def _raise_on_status(status: int, what: str) -> None:
    if status != 0:
        raise InputError("shoot", what, f"the solver stopped it ({STATUS_NAMES.get(int(status), status)})")


@dataclass(frozen=True)
class Floquet:
    """Multipliers of DP^p: `multipliers` (restricted to constant mass, sorted by |s| down),
    `neutral` (the mass direction's), and the leading right and left vectors in u-space."""

    multipliers: np.ndarray
    neutral: complex
    right: np.ndarray       # (n, k) leading right eigenvectors (columns), k = min(n - 1, 8)
    left: np.ndarray        # (n, k) the matching left eigenvectors l (l^T DP = s l^T), normalised l^T r = 1

    @property
    def max_multiplier(self) -> float:
        """|s| of the largest non-neutral multiplier."""
        return float(np.abs(self.multipliers[0]))

    @property
    def stable(self) -> bool:
        """True where the largest non-neutral multiplier lies inside the unit circle."""
        return self.max_multiplier < 1.0


def floquet(orbit: Orbit, DP: np.ndarray) -> Floquet:
    """The Floquet multipliers of the p-period map from its Jacobian DP (n, n)."""
    w = orbit.mass_weights()
    n = DP.shape[0]
    # Q: an orthonormal basis of {x : w . x = 0}, the subspace DP leaves invariant (the QR of
    # [w, I] has w's direction first and its orthogonal complement after it)
    Q = np.linalg.qr(np.column_stack([w, np.eye(n)]))[0][:, 1:n]
    R = Q.T @ DP @ Q
    vals, vecs = np.linalg.eig(R)
    order = np.argsort(-np.abs(vals), kind="stable")
    vals, vecs = vals[order], vecs[:, order]
    k = min(n - 1, 8)
    right = Q @ vecs[:, :k]
    lvals, lvecs = np.linalg.eig(R.T)
    left = np.zeros((n, k), dtype=complex)
    for j in range(k):
        i = int(np.argmin(np.abs(lvals - vals[j])))
        lj = Q @ lvecs[:, i]
        left[:, j] = lj / (lj @ right[:, j])
    neutral = complex(np.trace(DP) - np.trace(R))
    return Floquet(multipliers=vals, neutral=neutral, right=right, left=left)


@dataclass
class ShootResult:
    """The outcome of Newton's method on F(u) = P^p(u) - u (see the module docstring)."""

    u: np.ndarray
    converged: bool
    iterations: int
    residuals: list = field(default_factory=list)   # ||F(u_k)|| / ||u_k|| before step k
    floquet: Floquet | None = None
    amplitude: float = float("nan")
    jacobian_s: list = field(default_factory=list)  # wall time of each Jacobian launch [s]
    reason: str = ""

    def to_json(self, orbit: Orbit, top: int = 8) -> dict:
        """The result as JSON-ready numbers: convergence, residuals, amplitude and the `top` leading multipliers."""
        fl = self.floquet
        return dict(
            converged=bool(self.converged), iterations=int(self.iterations),
            residuals=[float(r) for r in self.residuals],
            multipliers=[[float(s.real), float(s.imag)] for s in fl.multipliers[:top]],
            neutral=[float(fl.neutral.real), float(fl.neutral.imag)],
            max_multiplier=fl.max_multiplier, stable=bool(fl.stable), amplitude=float(self.amplitude),
            periods=orbit.periods, cells=orbit.cells, state_size=orbit.size, reason=self.reason,
        )


def newton(orbit: Orbit, u0, *, tol: float = 1e-10, max_iter: int = 12, progress=None) -> ShootResult:
    """Newton's method for P^p(u) = u at constant mass, from u0 (n,), in float64.

    Stops when the relative residual ||P^p(u) - u|| / ||u|| is at most `tol`; a start that
    already satisfies it takes no step and is returned with its multipliers. The multipliers
    are those of the Jacobian at the last iterate. Each iteration is one Jacobian launch.
    """
    import time

    check_range("--tol", tol, 0.0, 1.0, lo_open=True)
    u = np.asarray(u0, dtype=np.float64).copy()
    w = orbit.mass_weights()
    res = ShootResult(u=u, converged=False, iterations=0)
    for it in range(int(max_iter) + 1):
        t0 = time.perf_counter()
        Pu, J, _, _ = jacobian(orbit, u)
        res.jacobian_s.append(time.perf_counter() - t0)
        F = Pu - u
        r = float(np.linalg.norm(F) / np.linalg.norm(u))
        res.residuals.append(r)
        if progress:
            progress(it, r)
        if r <= tol:
            res.converged = True
            res.floquet = floquet(orbit, J)
            break
        if it == max_iter:
            res.floquet = floquet(orbit, J)
            res.reason = f"no convergence in {max_iter} iterations (last relative residual {r:.3g})"
            break
        A = np.vstack([J - np.eye(u.size), w[None, :]])
        step = np.linalg.lstsq(A, np.concatenate([-F, [0.0]]), rcond=None)[0]
        u = u + step
        if not orbit.admissible(u):
            res.floquet = floquet(orbit, J)
            res.reason = "a Newton step left the admissible states (h < 0 or non-finite)"
            break
        res.iterations = it + 1
    res.u = u
    res.amplitude = float(orbit.amplitude(u))
    return res


def state_verdicts(orbit, U, *, param=None, values=None, params=None, periods: int = 8) -> list:
    """The verdicts (vibsand.scan.verdict) of the states U (K, n), each run `periods` periods from
    itself in one launch (with `param` set to `values` per row, for a branch; or `params`, a dict
    of (K,) columns)."""
    U = np.atleast_2d(U)
    cols = dict(params or {})
    if param is not None:
        cols[param] = values
    ens = orbit.ensemble(U, params=cols or None)
    w = ens.advance(max(periods, 4))
    code, _ = classify(w.obs, w.status, ens.params["length"], Thresholds(), radial=orbit.effects.geometry == "radial")
    return [VERDICTS[int(c)] for c in code]
