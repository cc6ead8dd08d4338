"""One flight of the completely inelastic ball, solved to rounding, and the period-1 branch it gives.

The conventions and the flight's equations are those of ``vibsand.theory.ball`` (phase phi = omega t in
radians, plate y_p = Gamma sin(phi), take-off where Gamma sin(phi) rises through 1, impact speed f in
g / omega_bar).

Numerics. Writing tau = phi1 - phi0, the landing equation y_b = y_p divided by tau^2 / 2 is

    F(tau) = Gamma sin(phi0) c(tau) + Gamma cos(phi0) s(tau) - 1 = 0,
    c(tau) = 2 (1 - cos tau) / tau^2,   s(tau) = 2 (tau - sin tau) / tau^2,

which removes the double root at tau = 0 and is well scaled even for Gamma -> 1+, where the
flights become arbitrarily short. The *first* root is found by conservative advancement:
from tau = 0, step by the first positive root of the quadratic lower bound
F(tau + t) >= F + F' t - K t^2 / 2, with K a rigorous bound on |F''| over [tau, inf); the
iterate can never pass the first root, and converges quadratically onto it. All Gammas are
advanced together (vectorised), so f is exact to rounding (about 1e-14), not to a grid.

The period-1 branch: :func:`impact_speed` is f with one flight a drive period (a rest between landing
and take-off up to GAMMA_LOCK, the locked state f = 2 pi above); :func:`bifurcation_points` names the
Gammas where it changes character.
"""
from __future__ import annotations

import math

import numpy as np

from vibsand.errors import InputError, check_range

__all__ = ["flight", "landing_residual", "next_takeoff", "impact_speed", "bifurcation_points", "TWO_PI",
           "GAMMA_MAX", "GAMMA_LOCK", "GAMMA_PD", "GAMMA_LOCK2"]

TWO_PI = 2.0 * np.pi
GAMMA_MAX = 8.0
#: flight time = one period: the locked state (f = 2 pi, no rest) starts here
GAMMA_LOCK = float(np.sqrt(1.0 + np.pi**2))
#: the locked state period-doubles here (its multiplier 1 - sqrt(Gamma^2 - pi^2) reaches -1)
GAMMA_PD = float(np.sqrt(4.0 + np.pi**2))
#: flight time = two periods: the two-period locked state (f = 4 pi) starts here
GAMMA_LOCK2 = float(np.sqrt(1.0 + 4.0 * np.pi**2))

# Taylor coefficients in u = tau^2 of c(tau) - 1 and s(tau) / tau (used for tau < _SMALL)
_C_COEF = np.array([-1 / 12, 1 / 360, -1 / 20160, 1 / 1814400, -2 / 479001600,
                    2 / 87178291200, -2 / 20922789888000])
_S_COEF = np.array([1 / 3, -1 / 60, 1 / 2520, -1 / 181440, 2 / 39916800,
                    -2 / 6227020800, 2 / 1307674368000, -2 / 355687428096000])
_C1_COEF = _C_COEF * 2 * np.arange(1, _C_COEF.size + 1)       # c'(tau) / tau
_S1_COEF = _S_COEF * (2 * np.arange(_S_COEF.size) + 1)        # s'(tau)
_SMALL = 0.5
# sup |c''| and sup |s''| over tau >= 0 (numerically 0.1686 and 0.1472), rounded up
_C2_MAX, _S2_MAX = 0.17, 0.15
_MAX_ADVANCE = 400


def _poly(coef, u):
    out = coef[-1] * u + coef[-2]
    for a in coef[-3::-1]:
        out = out * u + a
    return out


def _cs(t):
    """c - 1, s, c', s' at tau = t (t >= 0), accurate to rounding for all t (caller ignores fp warnings)."""
    h = 0.5 * t
    sh = np.sin(h)
    ch = np.cos(h)
    st = 2.0 * sh * ch
    q = sh / h
    c = q * q
    it = 1.0 / t
    s = 2.0 * (t - st) * it * it
    c1 = 2.0 * it * (st * it - c)
    s1 = c - 2.0 * s * it
    cm1 = c - 1.0
    m = t < _SMALL
    if m.any():
        tm = t[m]
        u = tm * tm
        cm1[m] = u * _poly(_C_COEF, u)
        s[m] = tm * _poly(_S_COEF, u)
        c1[m] = tm * _poly(_C1_COEF, u)
        s1[m] = _poly(_S1_COEF, u)
    return cm1, s, c1, s1


# Envelopes E(t) >= sup_{u >= t} |c''(u)|, |s''(u)|: tabulated on nodes t_j = j * _ENV_DT from a
# dense evaluation (step 1e-3; the third derivatives are below 0.2, so the sampling error is
# below 1e-4), with a margin of 2 % + 2e-4; beyond the table the analytic bounds
# 2/t^2 + 8/t^3 + 24/t^4 (for c'') and 2/t^2 + 12/t^3 + 12/t^4 (for s''), valid for all t > 0.
_ENV_DT = 0.25
_ENV_TMAX = 48.0
_ENV = None


def _env_table():
    global _ENV
    if _ENV is None:
        t = np.arange(0.5, _ENV_TMAX + 8.0, 1e-3)
        ct, st = np.cos(t), np.sin(t)
        c2 = np.abs(2 * ct / t**2 - 8 * st / t**3 + 12 * (1 - ct) / t**4)
        s2 = np.abs(4 / t**3 + 2 * st / t**2 + 8 * ct / t**3 - 12 * st / t**4)
        rc = np.maximum.accumulate(c2[::-1])[::-1]
        rs = np.maximum.accumulate(s2[::-1])[::-1]
        nodes = np.arange(0.0, _ENV_TMAX + _ENV_DT / 2, _ENV_DT)
        j = np.minimum(np.searchsorted(t, nodes), t.size - 1)
        ec = np.where(nodes < 0.5, _C2_MAX, rc[j] * 1.02 + 2e-4)
        es = np.where(nodes < 0.5, _S2_MAX, rs[j] * 1.02 + 2e-4)
        _ENV = (np.minimum(ec, _C2_MAX), np.minimum(es, _S2_MAX), np.minimum(ec, _C2_MAX).tolist(),
                np.minimum(es, _S2_MAX).tolist())
    return _ENV


def _envelope(t):
    """Bounds on sup_{u >= t} |c''(u)| and |s''(u)| (non-increasing in t)."""
    ect, est = _env_table()[:2]
    j = np.minimum((t * (1.0 / _ENV_DT)).astype(np.intp), ect.size - 1)
    ec = ect[j]
    es = est[j]
    far = t > _ENV_TMAX
    if far.any():
        it = 1.0 / t[far]
        ec[far] = it * it * (2.0 + it * (8.0 + 24.0 * it))
        es[far] = it * it * (2.0 + 12.0 * it * (1.0 + it))
    return ec, es


def _flight_tau(gam, phi0, am1=None):
    """Flight duration tau and impact speed f for take-off at phase phi0 (arrays, Gamma > 1).

    am1 = Gamma sin(phi0) - 1 (>= 0 at a take-off); pass 0 exactly for a take-off after rest.
    """
    sp = np.sin(phi0)
    cp = np.cos(phi0)
    A = gam * sp
    Bc = gam * cp
    if am1 is None:
        am1 = A - 1.0
    am1 = np.maximum(am1, 0.0)
    if np.any(A <= 0.0):
        raise ValueError("take-off with Gamma sin(phi0) <= 0")
    n = phi0.size
    tau = np.zeros(n)
    if n <= 6:
        for i in range(n):
            tau[i] = _advance_scalar(float(A[i]), float(Bc[i]), float(am1[i]))
    else:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            idx = np.arange(n)
            wt = tau.copy()
            wA, wB, wm = A, Bc, am1
            wAB = np.abs(Bc)
            for _ in range(_MAX_ADVANCE):
                cm1, s, c1, s1 = _cs(wt)
                F = wm + wA * cm1 + wB * s
                F1 = wA * c1 + wB * s1
                ec, es = _envelope(wt)
                K = wA * ec + wAB * es
                step = (F1 + np.sqrt(F1 * F1 + 2.0 * K * np.maximum(F, 0.0))) / K
                wt = wt + step
                live = step > 1e-14 * wt
                nl = np.count_nonzero(live)
                if nl == 0:
                    break
                if nl < 0.7 * wt.size:
                    dead = ~live
                    tau[idx[dead]] = wt[dead]
                    idx, wt, wA, wB, wm, wAB = idx[live], wt[live], wA[live], wB[live], wm[live], wAB[live]
            tau[idx] = wt
    # impact speed f = tau - 2 Gamma sin(phi0 + tau/2) sin(tau/2)  (= Gamma (cos phi1 - cos phi0) + tau)
    f = tau - 2.0 * gam * np.sin(phi0 + 0.5 * tau) * np.sin(0.5 * tau)
    return tau, f


_CL = _C_COEF.tolist()
_SL = _S_COEF.tolist()
_C1L = _C1_COEF.tolist()
_S1L = _S1_COEF.tolist()


def _hornerl(coef, u):
    out = 0.0
    for a in reversed(coef):
        out = out * u + a
    return out


def _advance_scalar(A, B, am1):
    """Scalar form of the conservative advancement (faster than numpy for a handful of members)."""
    ect, est = _env_table()[2:]
    nt = len(ect)
    aB = abs(B)
    t = 0.0
    sin, cos, sqrt = math.sin, math.cos, math.sqrt
    for _ in range(_MAX_ADVANCE):
        if t < _SMALL:
            u = t * t
            cm1 = u * _hornerl(_CL, u)
            s = t * _hornerl(_SL, u)
            c1 = t * _hornerl(_C1L, u)
            s1 = _hornerl(_S1L, u)
        else:
            h = 0.5 * t
            sh, ch = sin(h), cos(h)
            st = 2.0 * sh * ch
            c = (sh / h) ** 2
            it = 1.0 / t
            s = 2.0 * (t - st) * it * it
            c1 = 2.0 * it * (st * it - c)
            s1 = c - 2.0 * s * it
            cm1 = c - 1.0
        F = am1 + A * cm1 + B * s
        F1 = A * c1 + B * s1
        if t > _ENV_TMAX:
            it = 1.0 / t
            ec = it * it * (2.0 + it * (8.0 + 24.0 * it))
            es = it * it * (2.0 + 12.0 * it * (1.0 + it))
        else:
            j = min(int(t / _ENV_DT), nt - 1)
            ec, es = ect[j], est[j]
        K = A * ec + aB * es
        step = (F1 + sqrt(F1 * F1 + 2.0 * K * max(F, 0.0))) / K
        t += step
        if not step > 1e-14 * t:
            break
    return t


def _check_gamma(gamma) -> np.ndarray:
    g = np.atleast_1d(np.asarray(gamma, dtype=np.float64))
    if g.ndim != 1:
        g = g.ravel()
    bad = ~np.isfinite(g) | (g < 0.0) | (g > GAMMA_MAX)
    if bad.any():
        check_range("gamma", g[np.argmax(bad)], 0.0, GAMMA_MAX)
    return g


def flight(gamma, phi0):
    """Landing phase phi1 (absolute, > phi0) and impact speed f for a take-off at phase phi0.

    Vectorised over broadcast (gamma, phi0). The take-off must be legal: Gamma sin(phi0) >= 1
    (up to rounding), Gamma > 1.
    """
    g, p = np.broadcast_arrays(np.asarray(gamma, dtype=np.float64), np.asarray(phi0, dtype=np.float64))
    shape = g.shape
    g = _check_gamma(g.ravel())
    p = p.ravel().astype(np.float64)
    if np.any(g <= 1.0):
        raise InputError("gamma", float(g[np.argmax(g <= 1.0)]), "the ball only leaves the plate for Gamma > 1")
    base = np.floor(p / TWO_PI) * TWO_PI
    loc = p - base
    am1 = g * np.sin(loc) - 1.0
    if np.any(am1 < -1e-9):
        i = int(np.argmax(am1 < -1e-9))
        raise InputError("phi0", float(p[i]), "a take-off needs Gamma sin(phi0) >= 1")
    tau, f = _flight_tau(g, loc, np.maximum(am1, 0.0))
    return (base + loc + tau).reshape(shape), f.reshape(shape)


def landing_residual(gamma, phi0, phi1):
    """y_b(phi1) - y_p(phi1) for the flight from phi0: zero at a landing (units g/omega_bar^2)."""
    gamma, phi0, phi1 = (np.asarray(x, dtype=np.float64) for x in (gamma, phi0, phi1))
    tau = phi1 - phi0
    return gamma * np.sin(phi0) + gamma * np.cos(phi0) * tau - 0.5 * tau * tau - gamma * np.sin(phi1)


def next_takeoff(gamma, phi1):
    """Take-off phase after a landing at phi1: phi1 itself if Gamma sin(phi1) > 1, else the next
    phase >= phi1 where Gamma sin(phi) rises through 1."""
    gamma = np.asarray(gamma, dtype=np.float64)
    phi1 = np.asarray(phi1, dtype=np.float64)
    a = np.arcsin(1.0 / np.maximum(gamma, 1.0))
    m = np.ceil((phi1 - a) / TWO_PI - 1e-10)
    return np.where(gamma * np.sin(phi1) > 1.0, phi1, a + TWO_PI * m)


def impact_speed(gamma) -> np.ndarray:
    """f on the period-1 branch: 0 for Gamma <= 1, the one-flight-per-period value with rest for
    1 < Gamma <= sqrt(1 + pi^2), and 2 pi (the locked state) above. Vectorised.

    Above sqrt(4 + pi^2) the locked state still exists but is unstable (see attractor()).
    """
    g = _check_gamma(gamma)
    out = np.zeros(g.size)
    m = (g > 1.0) & (g <= GAMMA_LOCK)
    if m.any():
        gm = g[m]
        a = np.arcsin(1.0 / gm)
        _, f = _flight_tau(gm, a, np.zeros(gm.size))
        out[m] = f
    out[g > GAMMA_LOCK] = TWO_PI
    if np.ndim(gamma) == 0:
        return out[0]
    return out.reshape(np.shape(gamma))


def bifurcation_points() -> dict:
    """The Gamma values where the period-1 branch changes character (exact)."""
    return {"lift_off": 1.0, "locked": GAMMA_LOCK, "period_doubling": GAMMA_PD, "locked_two_periods": GAMMA_LOCK2}
