"""The attractor of the completely inelastic ball at each Gamma: its cycle, or a seeded sample where it is chaotic.

The flights are those of ``vibsand.theory.flight`` (conventions: ``vibsand.theory.ball``).

Attractor. Every rest ends with a take-off at the same phase arcsin(1/Gamma) (the take-off
map is superstable there), so an orbit that rests twice is exactly periodic: the cycle runs
from one rest to the next. Orbits that never rest (the locked state 3.30 < Gamma < 3.72, its
period doublings, and the two-period locked state near Gamma = 6.4) are iterated past a
transient; the smallest cycle found in the take-off phases (mod 2 pi) is refined by Newton's
method on the n-flight return map (its derivative is known in closed form,
d phi1 / d phi0 = tau (1 - Gamma sin phi0) / f) and accepted only if it is stable. Members
without an accepted cycle of at most `max_period` drive periods are chaotic: they get a
seeded sample of about `sample_periods` drive periods instead.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vibsand.errors import check_range
from vibsand.theory.flight import TWO_PI, _check_gamma, _flight_tau

__all__ = ["Attractor", "attractor"]

# drive periods followed from rest in the first pass; longer rest cycles are found in a second pass
_FIRST_PASS = 4


# --------------------------------------------------------------------------------------------
# flight iteration with bookkeeping: phase = TWO_PI * k + theta, theta in [0, 2 pi)


class _Log:
    """Flights of many members, appended step by step, gathered per member at the end."""

    def __init__(self):
        self.parts = []

    def add(self, ids, k, theta, tau, f, rest):
        self.parts.append((ids, k, theta, tau, f, rest))

    def gather(self):
        if not self.parts:
            e = np.zeros(0)
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), e, e, e, np.zeros(0, dtype=bool)
        cols = [np.concatenate([p[i] for p in self.parts]) for i in range(6)]
        order = np.argsort(cols[0], kind="stable")
        return tuple(c[order] for c in cols)


def _step(gam, a, k, theta, rest_takeoff):
    """One flight from take-off (k, theta) for each member. Returns tau, f, rested, next (k, theta)."""
    am1 = np.where(rest_takeoff, 0.0, gam * np.sin(theta) - 1.0)
    tau, f = _flight_tau(gam, theta, am1)
    land = theta + tau
    rested = gam * np.sin(land) <= 1.0
    # next take-off, rest: next a + 2 pi m >= landing (tolerating landings 1e-10 rad past it)
    m = np.ceil((land - a) / TWO_PI - 1e-10)
    kr = k + m.astype(np.int64)
    # immediate take-off at the landing phase
    w = np.floor(land / TWO_PI)
    ki = k + w.astype(np.int64)
    ti = land - TWO_PI * w
    ti = np.where(ti >= TWO_PI, ti - TWO_PI, ti)
    k_next = np.where(rested, kr, ki)
    th_next = np.where(rested, a, ti)
    return tau, f, rested, k_next, th_next


def _u01(gamma, seed):
    """Deterministic uniform numbers in [0, 1) from (Gamma, seed): a splitmix64 hash."""
    with np.errstate(over="ignore"):
        x = gamma.view(np.uint64) ^ np.uint64((seed * 0x9E3779B97F4A7C15) & 0xFFFFFFFFFFFFFFFF)
        x = x + np.uint64(0x9E3779B97F4A7C15)
        z = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * 2.0**-53


def _rest_cycles(gam, a, max_period, k0=None, th0=None, started=None, limit=None):
    """Follow each member until it has rested twice (start counts as a rest if `started`).

    Returns (done, seqs, state): done (bool), seqs[i] = (k, theta, tau, f, rested) arrays of the
    cycle of member i if done; state = (k, theta, rest_takeoff) where the others stopped.
    """
    n = gam.size
    k = np.zeros(n, dtype=np.int64) if k0 is None else k0.copy()
    th = a.copy() if th0 is None else th0.copy()
    started = np.ones(n, dtype=bool) if started is None else started.copy()
    rt = started.copy()                 # current take-off is a rest take-off
    kstart = k.copy()
    kfirst = k.copy()
    done = np.zeros(n, dtype=bool)
    log = _Log()
    idx = np.arange(n)
    limit = max_period if limit is None else min(limit, max_period)
    while idx.size:
        tau, f, rested, kn, thn = _step(gam[idx], a[idx], k[idx], th[idx], rt[idx])
        st = started[idx]
        log.add(idx[st], k[idx][st], th[idx][st], tau[st], f[st], rested[st])
        fin = st & rested & (kn - kstart[idx] <= limit)
        done[idx[fin]] = True
        # members resting for the first time start their cycle at the next (rest) take-off
        new = ~st & rested
        started[idx[new]] = True
        kstart[idx[new]] = kn[new]
        k[idx] = kn
        th[idx] = thn
        rt[idx] = rested
        # stop: finished, or too long without closing the cycle (or without any rest)
        ref = np.where(started[idx], kstart[idx], kfirst[idx])
        keep = ~fin & (kn - ref <= limit)
        idx = idx[keep]
    ids, kk, tt, ta, ff, rr = log.gather()
    seqs = {}
    if ids.size:
        bounds = np.flatnonzero(np.diff(ids)) + 1
        starts = np.concatenate(([0], bounds))
        ends = np.concatenate((bounds, [ids.size]))
        for s0, e0 in zip(starts, ends):
            i = int(ids[s0])
            if done[i]:
                # keep only the flights of the final cycle (from the last rest take-off)
                sel = slice(s0, e0)
                kk_i, tt_i, ta_i, ff_i, rr_i = kk[sel], tt[sel], ta[sel], ff[sel], rr[sel]
                prev = np.flatnonzero(rr_i[:-1])
                if prev.size:
                    j = prev[-1] + 1
                    kk_i, tt_i, ta_i, ff_i, rr_i = kk_i[j:], tt_i[j:], ta_i[j:], ff_i[j:], rr_i[j:]
                seqs[i] = (kk_i, tt_i, ta_i, ff_i, rr_i, int(k[i]))
    return done, seqs, (k, th, rt)


def _cycle_map(gam, theta0, nfl, record=False):
    """Apply the no-rest map n_i times from take-off phase theta0 (mod 2 pi) per member.

    Returns total phase advance, product of map derivatives, any-rest flag, and if record the
    per-flight (theta, tau, f) lists.
    """
    n = gam.size
    th = theta0.copy()
    adv = np.zeros(n)
    lam = np.ones(n)
    anyrest = np.zeros(n, dtype=bool)
    nmax = int(nfl.max()) if n else 0
    rec = [] if record else None
    for j in range(nmax):
        idx = np.flatnonzero(nfl > j)
        g = gam[idx]
        t0 = th[idx]
        am1 = g * np.sin(t0) - 1.0
        illegal = am1 < -1e-9          # a Newton iterate outside the take-off window: reject
        if illegal.any():
            anyrest[idx[illegal]] = True
            t0 = np.where(illegal, np.arcsin(1.0 / g), t0)
            am1 = np.where(illegal, 0.0, am1)
        tau, f = _flight_tau(g, t0, am1)
        land = t0 + tau
        anyrest[idx] |= g * np.sin(land) <= 1.0
        with np.errstate(divide="ignore", invalid="ignore"):
            lam[idx] *= tau * (-am1) / f
        adv[idx] += tau
        th[idx] = np.mod(land, TWO_PI)
        if record:
            rec.append((idx, t0, tau, f))
    return adv, lam, anyrest, rec


def _refine(gam, theta_raw, nfl, per):
    """Newton on the n-flight return map. Returns ok, theta*, multiplier."""
    th = theta_raw.copy()
    ok = np.zeros(gam.size, dtype=bool)
    lam = np.full(gam.size, np.nan)
    for _ in range(12):
        adv, lam, anyrest, _ = _cycle_map(gam, th, nfl)
        r = adv - TWO_PI * per
        with np.errstate(divide="ignore", invalid="ignore"):
            d = r / (lam - 1.0)
        d = np.clip(np.nan_to_num(d, nan=0.0), -0.1, 0.1)
        th = np.mod(th - d, TWO_PI)
        conv = np.abs(r) < 1e-12
        ok = conv & ~anyrest
        if np.all(conv | anyrest | (np.abs(r) > 1.0)):
            break
    dist = np.abs(np.angle(np.exp(1j * (th - theta_raw))))
    ok &= np.isfinite(lam) & (np.abs(lam) <= 1.0 + 1e-9) & (dist < 0.2)
    return ok, th, lam


def _circ(x):
    return np.abs(np.mod(x + np.pi, TWO_PI) - np.pi)


@dataclass(frozen=True)
class Attractor:
    """The ball's attractor per Gamma (see module docstring for the conventions).

    Contact intervals are [landing_k, takeoff_{k+1}] with takeoff_n := takeoff_0 + 2 pi span
    (zero length where the ball leaves at once). The stored sequence repeats every 2 pi span.
    """

    gamma: np.ndarray      # (G,)
    period: np.ndarray     # (G,) int: drive periods per ball cycle; -1 where chaotic
    span: np.ndarray       # (G,) int: drive periods covered by the stored sequence
    n_flights: np.ndarray  # (G,) int: flights (impacts) in the stored sequence; 0 for Gamma <= 1
    takeoff: np.ndarray    # (G, K) absolute phases (rad), NaN-padded; takeoff[:, 0] in [0, 2 pi)
    landing: np.ndarray    # (G, K) absolute phases (rad)
    f: np.ndarray          # (G, K) relative impact speeds (units g/omega_bar), NaN-padded
    chaotic: np.ndarray    # (G,) bool

    def f_mean(self) -> np.ndarray:
        """Mean impact speed over the impacts of the stored sequence (0 for Gamma <= 1)."""
        out = np.zeros(self.gamma.size)
        has = self.n_flights > 0
        if has.any():
            out[has] = np.nanmean(self.f[has], axis=1)
        return out

    def contact(self) -> tuple[np.ndarray, np.ndarray]:
        """Contact intervals (start, end), (G, K) each, NaN-padded: [landing_k, takeoff_{k+1}]."""
        nxt = np.full_like(self.takeoff, np.nan)
        nxt[:, :-1] = self.takeoff[:, 1:]
        n = self.n_flights
        rows = np.flatnonzero(n > 0)
        nxt[rows, n[rows] - 1] = self.takeoff[rows, 0] + TWO_PI * self.span[rows]
        return self.landing.copy(), nxt

    def member(self, i: int) -> dict:
        """Plain-Python description of member i (what `vibsand theory bounce --json` prints)."""
        n = int(self.n_flights[i])
        ch = bool(self.chaotic[i])
        return {
            "gamma": float(self.gamma[i]),
            "period": None if ch else int(self.period[i]),
            "chaotic": ch,
            "span": int(self.span[i]),
            "n_flights": n,
            "impact_speeds": [float(x) for x in self.f[i, :n]],
            "takeoff_phases": [float(x) for x in self.takeoff[i, :n]],
            "landing_phases": [float(x) for x in self.landing[i, :n]],
            "f_mean": float(self.f_mean()[i]),
        }


def attractor(gamma, *, seed: int = 0, max_period: int = 64, sample_periods: int = 256,
              transient: int = 256) -> Attractor:
    """The ball's attractor for each Gamma in [0, 8] (vectorised).

    seed = 0 starts the ball at rest on the plate (first take-off at arcsin(1/Gamma)); another
    seed starts it leaving the plate at a phase in [arcsin(1/Gamma), pi - arcsin(1/Gamma)]
    drawn deterministically from (Gamma, seed).

    Orbits that rest close exactly at their second rest. Orbits that never rest are searched
    for cycles after 16, 32, 64, 128, ... flights, up to max(`transient`, 2 max_period + 16)
    flights; each candidate is refined by Newton's method and must be stable, so a short
    transient suffices even next to a bifurcation. Members without a cycle of at most
    `max_period` drive periods are flagged `chaotic` (period -1) and get a sample of at least
    `sample_periods` drive periods that starts where the search ended, ending at the landing
    that best closes the loop (span >= sample_periods). Note that for 0 <= Gamma <= 8 nearly
    all such members are in fact long cycles through a rest (longer than max_period), e.g. near
    Gamma = 7.44; genuinely chaotic orbits are rare because every rest resets the phase.
    """
    g = _check_gamma(gamma)
    max_period = int(check_range("max_period", max_period, 1, 4096))
    sample_periods = int(check_range("sample_periods", sample_periods, 1, 100000))
    transient = int(check_range("transient", transient, 0, 100000))
    seed = int(seed)
    G = g.size
    period = np.ones(G, dtype=np.int64)
    span = np.ones(G, dtype=np.int64)
    chaotic = np.zeros(G, dtype=bool)
    seqs: dict[int, tuple] = {}      # member -> (takeoff_abs, landing_abs, f)

    mov = np.flatnonzero(g > 1.0)
    if mov.size:
        gm = g[mov]
        a = np.arcsin(1.0 / gm)
        if seed == 0:
            done, rs, (k, th, rt) = _rest_cycles(gm, a, max_period, limit=_FIRST_PASS)
        else:
            u = _u01(gm, seed)
            th0 = a + u * (np.pi - 2.0 * a)
            done, rs, (k, th, rt) = _rest_cycles(gm, a, max_period, k0=np.zeros(gm.size, dtype=np.int64),
                                                 th0=th0, started=np.zeros(gm.size, dtype=bool), limit=_FIRST_PASS)
        _store_rest(rs, mov, seqs, period, span)
        left = np.flatnonzero(~done)
        if left.size:
            _no_rest(gm[left], a[left], k[left], th[left], rt[left], mov[left], seqs, period, span,
                     chaotic, max_period, sample_periods, transient)

    K = max([len(v[0]) for v in seqs.values()], default=0)
    K = max(K, 1)
    take = np.full((G, K), np.nan)
    land = np.full((G, K), np.nan)
    ff = np.full((G, K), np.nan)
    nfl = np.zeros(G, dtype=np.int64)
    for i, (t0, t1, fv) in seqs.items():
        n = len(t0)
        take[i, :n] = t0
        land[i, :n] = t1
        ff[i, :n] = fv
        nfl[i] = n
    period = np.where(chaotic, -1, period)
    return Attractor(gamma=g, period=period, span=span, n_flights=nfl, takeoff=take, landing=land,
                     f=ff, chaotic=chaotic)


def _store_rest(rs, ids, seqs, period, span):
    for i, (kk, tt, ta, ff, _rr, kend) in rs.items():
        k0 = kk[0]
        take = TWO_PI * (kk - k0) + tt
        land = take + ta
        p = int(kend - k0)
        land = np.minimum(land, take[0] + TWO_PI * p)   # landings within 1e-10 rad of the next take-off
        j = int(ids[i])
        seqs[j] = (take, land, ff)
        period[j] = p
        span[j] = p


def _no_rest(gam, a, k, th, rt, ids, seqs, period, span, chaotic, max_period, sample_periods, transient,
             depth=0):
    """Members whose orbit did not close through a rest: iterate, detect cycles, refine."""
    n = gam.size
    hist_th, hist_k = [], []
    k, th, rt = k.copy(), th.copy(), rt.copy()
    rested_any = np.zeros(n, dtype=bool)
    accepted = np.zeros(n, dtype=bool)
    steps = 0
    chunk = 16
    # flights per member: at least `transient`, and enough to see cycles of max_period periods
    n_search = max(transient, 2 * max_period + 16)
    active = np.arange(n)
    while active.size and steps < n_search:
        for _ in range(chunk):
            tau_a, f_a, rest_a, kn, thn = _step(gam[active], a[active], k[active], th[active], rt[active])
            hist_th.append(th.copy())
            hist_k.append(k.copy())
            rested_any[active] |= rest_a
            k[active], th[active], rt[active] = kn, thn, rest_a
            steps += 1
        active = active[~rested_any[active]]
        # cycle search after 16 and 32 flights and then every 64, on members that never rested
        if (steps in (16, 32) or steps % 64 == 0) and active.size:
            acc = _detect(gam[active], hist_th, hist_k, active, max_period)
            for c, (ok, res) in zip(active, acc):
                if ok:
                    accepted[c] = True
                    t0, t1, fv, p = res
                    j = int(ids[c])
                    seqs[j] = (t0, t1, fv)
                    period[j] = p
                    span[j] = p
            active = active[~accepted[active]]
    # members that rested: their orbit passes through a rest take-off -> exact rest cycle
    rr = np.flatnonzero(rested_any & ~accepted)
    if rr.size:
        done, rs, (k2, th2, rt2) = _rest_cycles(gam[rr], a[rr], max_period)
        _store_rest(rs, ids[rr], seqs, period, span)
        nd = np.flatnonzero(~done)
        if nd.size and depth < 2:
            _no_rest(gam[rr[nd]], a[rr[nd]], k2[nd], th2[nd], rt2[nd], ids[rr[nd]], seqs, period, span,
                     chaotic, max_period, sample_periods, transient, depth + 1)
            # depth-limited members left undone fall through to chaotic sampling below
        elif nd.size:
            _sample(gam[rr[nd]], a[rr[nd]], k2[nd], th2[nd], rt2[nd], ids[rr[nd]], seqs, period, span,
                    chaotic, sample_periods)
    ch = np.flatnonzero(~accepted & ~rested_any)
    if ch.size:
        _sample(gam[ch], a[ch], k[ch], th[ch], rt[ch], ids[ch], seqs, period, span, chaotic, sample_periods)


def _detect(gam, hist_th, hist_k, cand, max_period):
    """Candidate cycles from the recorded take-offs; each refined by Newton and checked."""
    TH = np.stack([h[cand] for h in hist_th], axis=1)   # (C, S)
    KK = np.stack([h[cand] for h in hist_k], axis=1)
    C, S = TH.shape
    PH = TWO_PI * (KK - KK[:, -1:]).astype(np.float64) + TH
    nmax = min(S // 2 - 2, 4 * max_period)
    results = [(False, None)] * C
    tried = np.zeros(C, dtype=int)
    pending = np.ones(C, dtype=bool)
    for nf in range(1, nmax + 1):
        if not pending.any():
            break
        L = max(nf, 4)
        if S - nf - L < 0:
            break
        d = _circ(TH[:, S - L:] - TH[:, S - L - nf:S - nf]).max(axis=1)
        p = np.rint((PH[:, -1] - PH[:, -1 - nf]) / TWO_PI).astype(np.int64)
        sel = np.flatnonzero(pending & (d < 2e-2) & (p >= 1) & (p <= max_period))
        if not sel.size:
            continue
        theta_raw = TH[sel, -1]
        ok, ths, lam = _refine(gam[sel], theta_raw, np.full(sel.size, nf), p[sel])
        good = sel[ok]
        if good.size:
            adv, lam2, anyrest, rec = _cycle_map(gam[good], ths[ok], np.full(good.size, nf), record=True)
            t0s = np.stack([r[1] for r in rec], axis=1)     # (g, nf) take-off theta (mod 2 pi)
            taus = np.stack([r[2] for r in rec], axis=1)
            fs = np.stack([r[3] for r in rec], axis=1)
            for row, c in enumerate(good):
                nfl_c, p_c, t0, tau, fv = _minimal(t0s[row], taus[row], fs[row], nf, int(p[c]))
                take = _unwrap(t0, tau)
                # start the cycle at the take-off with the smallest phase mod 2 pi? keep order,
                # shift so that takeoff[0] lies in [0, 2 pi)
                land = take + tau
                land[-1] = min(land[-1], take[0] + TWO_PI * p_c)
                results[c] = (True, (take, land, fv, p_c))
                pending[c] = False
        tried[sel] += 1
        pending[sel[tried[sel] >= 4]] = False
    return results


def _unwrap(theta, tau):
    """Absolute take-off phases of consecutive no-rest flights starting at theta[0] in [0, 2pi)."""
    take = np.empty_like(tau)
    take[0] = theta[0]
    for j in range(1, tau.size):
        take[j] = take[j - 1] + tau[j - 1]
    return take


def _minimal(t0, tau, f, nf, p):
    """Reduce an nf-flight, p-period cycle to its smallest repeating part."""
    for d in range(1, nf):
        if nf % d:
            continue
        rep = nf // d
        if p % rep:
            continue
        if np.all(_circ(t0[d:] - t0[:-d]) < 1e-6):
            return d, p // rep, t0[:d], tau[:d], f[:d]
    return nf, p, t0, tau, f


def _sample(gam, a, k, th, rt, ids, seqs, period, span, chaotic, sample_periods):
    """Seeded sample of about sample_periods drive periods for members without a found cycle."""
    n = gam.size
    k_start = k.copy()
    extra = 16
    TH = []
    idx = np.arange(n)
    kk, tt, rr = k.copy(), th.copy(), rt.copy()
    while idx.size:
        tau, f, rested, kn, thn = _step(gam[idx], a[idx], kk[idx], tt[idx], rr[idx])
        TH.append((idx, tt[idx].copy(), kk[idx].copy(), tau, f))
        kk[idx], tt[idx], rr[idx] = kn, thn, rested
        idx = idx[(kk[idx] - k_start[idx]) < sample_periods + extra]
    ids_l = np.concatenate([x[0] for x in TH])
    th_l = np.concatenate([x[1] for x in TH])
    k_l = np.concatenate([x[2] for x in TH])
    tau_l = np.concatenate([x[3] for x in TH])
    f_l = np.concatenate([x[4] for x in TH])
    order = np.argsort(ids_l, kind="stable")
    ids_l, th_l, k_l, tau_l, f_l = ids_l[order], th_l[order], k_l[order], tau_l[order], f_l[order]
    bounds = np.flatnonzero(np.diff(ids_l)) + 1
    for s0, e0 in zip(np.concatenate(([0], bounds)), np.concatenate((bounds, [ids_l.size]))):
        i = int(ids_l[s0])
        take = TWO_PI * (k_l[s0:e0] - k_l[s0]) + th_l[s0:e0]
        land = take + tau_l[s0:e0]
        fv = f_l[s0:e0]
        # end the sample at the landing that best closes the loop: landing_{n-1} <= take0 + 2 pi span,
        # span >= sample_periods, with the smallest gap (splice of the repeated sample)
        end_cyc = np.ceil((land - take[0]) / TWO_PI - 1e-12)
        gap = take[0] + TWO_PI * end_cyc - land
        okm = end_cyc >= sample_periods
        if okm.any():
            j = int(np.flatnonzero(okm)[np.argmin(gap[okm])])
        else:
            j = land.size - 1
        sp = int(max(end_cyc[j], 1))
        j = j + 1
        row = int(ids[i])
        seqs[row] = (take[:j], land[:j], fv[:j])
        period[row] = -1
        span[row] = sp
        chaotic[row] = True


