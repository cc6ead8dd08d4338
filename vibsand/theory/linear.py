"""Linear Floquet theory of the flat layer (docs/model.md, "Linear theory of the flat layer").

Linearised about h = 1, v = 0 and driven by delta shocks of strength v0 once per period T, a
mode exp(iqx) relaxes between shocks with sigma1 = -D1 q^2 and sigma2 = -B - D2 q^2 and jumps
at each shock by H_t(+) - H_t(-) = v0 H_xx. Over one period it is multiplied by

    s = rho +- sqrt(rho^2 - s1 s2),  rho = (s1 + s2 - v0 q^2 (s1 - s2) / (sigma1 - sigma2)) / 2,

with s_i = exp(sigma_i T) (eq13). Because rho <= (s1 + s2) / 2 <= (1 + s1 s2) / 2 for v0 >= 0,
no real root exceeds +1, and complex roots have |s|^2 = s1 s2 < 1: the only way out of the
unit circle is through s = -1 (subharmonic). Setting s = -1 gives the neutral curve (e:neutral)

    v0_c(Q) = D1 (1 + e^{Q^2}) (beta + (delta - 1) Q^2) / Q^2 * (1 + e^{-(beta + delta Q^2)})
              / (1 - e^{-(beta + (delta - 1) Q^2)}),

with delta = D2 / D1, beta = B T, Q^2 = D1 q^2 T. Its minimum over Q gives Q_c(beta, delta) and
v0_c; Gamma_c then solves f(Gamma_c) = v0_c omega on the rising branch of the ball's impact
speed (vibsand.theory.ball.impact_speed). The minimum is located as the root of d log v0_c / d Q^2,
which is computed in closed form, bracketed by a scan and solved by Brent's method to full
double precision (the scan only brackets; no grid error remains).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from vibsand.errors import InputError, check_range
from vibsand.theory import ball

__all__ = [
    "multipliers",
    "dominant_multiplier",
    "neutral_v0",
    "neutral_curve",
    "Critical",
    "critical",
    "critical_Q2",
    "dispersion",
    "gamma_for_impact_speed",
    "Q2_BETA_INF",
]

TWO_PI = 2.0 * math.pi
#: beta -> infinity limit of Q_c^2: the root of e^x (x - 1) = 1
Q2_BETA_INF = 1.2784645427610738


def _arr(name, x, lo=None, *, lo_open=False, allowed=None):
    """Validate a scalar or array field; raise InputError naming the first bad element."""
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(name, x, "must be a real number") from None
    bad = ~np.isfinite(a)
    if lo is not None:
        bad |= (a <= lo) if lo_open else (a < lo)
    if bad.any():
        v = a.ravel()[int(np.argmax(bad.ravel()))]
        if allowed is not None and np.isfinite(v):
            raise InputError(name, float(v), allowed)
        check_range(name, float(v), lo, None, lo_open=lo_open)
    return a


_ILL = "allowed range is (0, inf): with {0} <= 0 the model is ill-posed (short waves grow without bound)"


def _coeffs(B, D1, D2):
    B = _arr("B", B, 0.0)
    D1 = _arr("D1", D1, 0.0, lo_open=True, allowed=_ILL.format("D1"))
    D2 = _arr("D2", D2, 0.0, lo_open=True, allowed=_ILL.format("D2"))
    return B, D1, D2


def _ret(x):
    return x[()] if isinstance(x, np.ndarray) and x.ndim == 0 else x


def _h(z):
    """(1 - e^{-z}) / z for z >= 0, with h(0) = 1."""
    z = np.asarray(z, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = -np.expm1(-z) / z
    return np.where(z < 1e-300, 1.0, out)


def multipliers(q, v0, B, D1, D2, T):
    """Both Floquet multipliers (s_plus, s_minus) = rho +- sqrt(rho^2 - s1 s2), eq13.

    Vectorised over broadcast arguments; returns complex arrays (complex scalars for scalar
    input). q >= 0, v0 >= 0, B >= 0, D1 > 0, D2 > 0, T > 0.
    """
    q = _arr("q", q, 0.0)
    v0 = _arr("v0", v0, 0.0)
    B, D1, D2 = _coeffs(B, D1, D2)
    T = _arr("T", T, 0.0, lo_open=True)
    q2 = q * q
    sig1 = -D1 * q2
    sig2 = -B - D2 * q2
    a1 = sig1 * T
    a2 = sig2 * T
    s1 = np.exp(a1)
    s2 = np.exp(a2)
    d = sig1 - sig2
    # (s1 - s2) / (sigma1 - sigma2) = max(s1, s2) T (1 - e^{-|d| T}) / (|d| T): no 0/0, no overflow
    R = np.maximum(s1, s2) * T * _h(np.abs(d) * T)
    m = 0.5 * (s1 + s2)
    k = 0.5 * v0 * q2 * R
    rho = m - k
    # rho^2 - s1 s2 = ((s1 - s2)/2)^2 - 2 m k + k^2, free of the cancellation m^2 - s1 s2
    half_diff = 0.5 * np.exp(np.maximum(a1, a2)) * -np.expm1(-np.abs(a1 - a2))
    disc = half_diff * half_diff - k * (2.0 * m - k)
    real = disc >= 0
    rr = np.sqrt(np.where(real, disc, 0.0))
    ri = np.sqrt(np.where(real, 0.0, -disc))
    # real roots: the larger-modulus one from rho -+ sqrt, the other from the product s1 s2
    big = np.where(rho >= 0, rho + rr, rho - rr)
    prod = s1 * s2
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        small = np.where(big != 0, prod / np.where(big != 0, big, 1.0), 0.0)
    sp_re = np.where(real, np.where(rho >= 0, big, small), rho)
    sm_re = np.where(real, np.where(rho >= 0, small, big), rho)
    sp = sp_re + 1j * ri
    sm = sm_re - 1j * ri
    return _ret(sp), _ret(sm)


def dominant_multiplier(q, v0, B, D1, D2, T):
    """The multiplier of larger modulus (the one that decides stability)."""
    sp, sm = multipliers(q, v0, B, D1, D2, T)
    return _ret(np.where(np.abs(sp) >= np.abs(sm), sp, sm))


def _g(y):
    """log(y / (1 - e^{-y})) (0 at y = 0), any real y."""
    y = np.asarray(y, dtype=np.float64)
    small = np.abs(y) < 1e-6
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        # y > 0: log y - log(1 - e^{-y});  y < 0: log(-y) + y - log(1 - e^{y})  (no overflow)
        pos = np.log(np.abs(y)) - np.log(-np.expm1(-np.abs(y)))
        out = np.where(y > 0, pos, pos + y)
    return np.where(small, 0.5 * y - y * y / 24.0, out)


def _g1(y):
    """d/dy log(y / (1 - e^{-y})) = 1/y - 1/(e^y - 1); 1/2 at y = 0."""
    y = np.asarray(y, dtype=np.float64)
    small = np.abs(y) < 1e-3
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        out = 1.0 / y - 1.0 / np.expm1(y)
    ys = np.where(small, y, 0.0)
    ser = 0.5 - ys / 12.0 + ys**3 / 720.0
    return np.where(small, ser, out)


def _log1pexp(x):
    return np.logaddexp(0.0, x)


def _sigmoid(x):
    x = np.asarray(x, dtype=np.float64)
    with np.errstate(over="ignore"):
        return np.where(x >= 0, 1.0 / (1.0 + np.exp(-np.abs(x))), np.exp(-np.abs(x)) / (1.0 + np.exp(-np.abs(x))))


def _log_F(x, beta, delta):
    """log(v0_c / D1) as a function of x = Q^2 > 0 (e:neutral)."""
    y = beta + (delta - 1.0) * x
    w = beta + delta * x
    return _log1pexp(x) + _g(y) - np.log(x) + _log1pexp(-w)


def _dlog_F(x, beta, delta):
    """d log(v0_c / D1) / d x."""
    y = beta + (delta - 1.0) * x
    w = beta + delta * x
    return _sigmoid(x) - 1.0 / x + (delta - 1.0) * _g1(y) - delta * _sigmoid(-w)


def neutral_v0(q, B, D1, D2, T):
    """The neutral curve v0_c(q) (e:neutral): the kick at which the dominant multiplier is -1.

    Vectorised; +inf at q = 0 (the uniform mode is never driven).
    """
    q = _arr("q", q, 0.0)
    B, D1, D2 = _coeffs(B, D1, D2)
    T = _arr("T", T, 0.0, lo_open=True)
    x = D1 * q * q * T
    beta = B * T
    delta = D2 / D1
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        out = D1 * np.exp(_log_F(x, beta, delta))
    return _ret(np.where(x > 0, out, np.inf))


def neutral_curve(q, *, B, D1, D2, omega):
    """v0_c(q) and the drive f = v0_c omega needed, for plotting (omega > 0)."""
    omega = _arr("omega", omega, 0.0, lo_open=True)
    v0 = neutral_v0(q, B, D1, D2, TWO_PI / omega)
    return v0, v0 * omega


def _bisect(fun, a: float, b: float, *, xtol: float, rtol: float = 8.9e-16, args=()) -> float:
    """The root of ``fun`` in the bracket [a, b] (fun(a), fun(b) of opposite signs) by bisection, until
    the bracket is below xtol + rtol |x| or no double lies between its ends.

    Bisection is exact for a continuous fun and needs about 60 evaluations for a double-precision
    root; it is written here rather than taken from scipy.optimize, whose import (about 1 s) would be
    most of a `vibsand theory` command's time."""
    fa = fun(a, *args)
    if fa == 0.0:
        return float(a)
    for _ in range(2200):    # each halving gains one bit; 2200 covers the whole double exponent range
        m = 0.5 * (a + b)
        if not a < m < b or abs(b - a) <= xtol + rtol * abs(m):
            return float(m)
        fm = fun(m, *args)
        if fm == 0.0:
            return float(m)
        if (fm < 0.0) == (fa < 0.0):
            a, fa = m, fm
        else:
            b = m
    return float(0.5 * (a + b))  # pragma: no cover - the loop ends long before


def critical_Q2(beta: float, delta: float) -> float:
    """Q_c^2(beta, delta): the minimiser of e:neutral over Q^2, to full double precision."""
    beta = check_range("beta", beta, 0.0)
    delta = check_range("delta", delta, 0.0, lo_open=True)
    xs = np.logspace(-8, 3, 441)
    d = _dlog_F(xs, beta, delta)
    idx = np.flatnonzero((d[:-1] < 0) & (d[1:] >= 0))
    if idx.size == 0:  # pragma: no cover - not reached for beta >= 0, delta > 0
        raise InputError("delta", delta, f"no minimum of the neutral curve found for beta = {beta:g}")
    best, best_val = None, np.inf
    for i in idx:
        r = _bisect(_dlog_F, float(xs[i]), float(xs[i + 1]), args=(beta, delta), xtol=1e-300)
        val = float(_log_F(r, beta, delta))
        if val < best_val:
            best, best_val = r, val
    return float(best)


def gamma_for_impact_speed(f_target):
    """Gamma on the rising branch 1 < Gamma <= sqrt(1 + pi^2) whose impact speed is f_target.

    Scalar input: a float, or None where f_target > 2 pi (more than the period-1 drive gives),
    solved by bisection (xtol 1e-14). Array input: an array with NaN where unreachable,
    solved by vectorised bisection to 1e-15.
    """
    if np.ndim(f_target) == 0:
        f_target = check_range("f", f_target, 0.0)
        if f_target > TWO_PI:
            return None
        if f_target == 0.0:
            return 1.0
        if f_target == TWO_PI:
            return ball.GAMMA_LOCK
        fun = lambda g: float(ball.impact_speed(g)) - f_target  # noqa: E731
        return _bisect(fun, 1.0, ball.GAMMA_LOCK, xtol=1e-14)
    ft = _arr("f", f_target, 0.0)
    flat = ft.ravel()
    out = np.full(flat.size, np.nan)
    ok = flat <= TWO_PI
    if ok.any():
        lo = np.full(int(ok.sum()), 1.0)
        hi = np.full(lo.size, ball.GAMMA_LOCK)
        tgt = flat[ok]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            below = ball.impact_speed(mid) < tgt
            lo = np.where(below, mid, lo)
            hi = np.where(below, hi, mid)
            if np.all(hi - lo < 1e-15):
                break
        out[ok] = 0.5 * (lo + hi)
    return out.reshape(ft.shape)


@dataclass(frozen=True)
class Critical:
    """The onset of subharmonic waves for one (B, D1, D2, omega)."""

    q_c: float          # critical wavenumber (units 1/h0)
    Q2_c: float         # Q_c^2 = D1 q_c^2 T
    v0_c: float         # critical kick (units sqrt(g h0))
    f_c: float          # v0_c * omega: the ball's impact speed needed (units g / omega_bar)
    Gamma_c: float | None
    reason: str | None  # why Gamma_c is None
    wavelength: float   # 2 pi / q_c (units h0)
    B: float
    D1: float
    D2: float
    omega: float

    @property
    def beta(self) -> float:
        """beta = B T, the friction over one drive period."""
        return self.B * TWO_PI / self.omega

    @property
    def delta(self) -> float:
        """delta = D2 / D1."""
        return self.D2 / self.D1

    def as_dict(self) -> dict:
        """The critical point as a dict, beta and delta included."""
        d = asdict(self)
        d["beta"] = self.beta
        d["delta"] = self.delta
        return d


def critical(*, B, D1, D2, omega) -> Critical:
    """Critical wavenumber, kick and Gamma_c of the flat layer (e:neutral, e:Gammac)."""
    B = check_range("B", B, 0.0)
    D1 = float(_arr("D1", D1, 0.0, lo_open=True, allowed=_ILL.format("D1")))
    D2 = float(_arr("D2", D2, 0.0, lo_open=True, allowed=_ILL.format("D2")))
    omega = check_range("omega", omega, 0.0, lo_open=True)
    T = TWO_PI / omega
    beta = B * T
    delta = D2 / D1
    x = critical_Q2(beta, delta)
    v0c = D1 * math.exp(float(_log_F(x, beta, delta)))
    fc = v0c * omega
    qc = math.sqrt(x / (D1 * T))
    g = gamma_for_impact_speed(fc)
    reason = None
    if g is None:
        reason = (
            f"v0_c*omega = {fc:.6g} exceeds the largest impact speed of the period-1 drive, "
            f"f = 2 pi = {TWO_PI:.6g} (the locked state, {ball.GAMMA_LOCK:.4f} <= Gamma <= {ball.GAMMA_PD:.4f}); "
            f"above Gamma = {ball.GAMMA_PD:.4f} the ball period-doubles and the one-kick-per-period "
            f"theory does not apply"
        )
    return Critical(q_c=qc, Q2_c=x, v0_c=v0c, f_c=fc, Gamma_c=g, reason=reason, wavelength=TWO_PI / qc,
                    B=B, D1=D1, D2=D2, omega=omega)


def dispersion(omega, *, B, d1, d2) -> np.ndarray:
    """Critical wavenumber q_c(omega) for the coefficient law D_i = d_i / omega (vectorised)."""
    om = _arr("omega", omega, 0.0, lo_open=True)
    B = check_range("B", B, 0.0)
    d1 = float(_arr("d1", d1, 0.0, lo_open=True, allowed=_ILL.format("d1")))
    d2 = float(_arr("d2", d2, 0.0, lo_open=True, allowed=_ILL.format("d2")))
    flat = np.atleast_1d(om).ravel()
    out = np.empty(flat.size)
    delta = d2 / d1
    for i, w in enumerate(flat):
        T = TWO_PI / w
        x = critical_Q2(B * T, delta)
        out[i] = math.sqrt(x / ((d1 / w) * T))
    return _ret(out.reshape(np.shape(om)))
