"""Per-member drive schedules: the events one launch window hands to the kernel.

A member's drive is either

* ``"ball"``: the attractor of the completely inelastic ball (``vibsand.theory.ball``) at the
  member's Gamma: kicks of strength v0 = f/omega at each landing, contact from landing to
  the next take-off (docs/model.md, "The drive"); or
* ``"delta"``: the linear theory's drive, one kick of strength v0 (parameter column
  ``v0``) per period at t = j T, no contact phase (docs/model.md, "The drive").

Times are in tau = sqrt(h0/g), phases are omega t. A launch window covers drive periods
[p0, p1) of each member, i.e. times [(p0 + phi_s) T, (p1 + phi_s) T] with phi_s the
stroboscopic phase (fraction of a period); the sample of period k is taken at
t = (k + 1 + phi_s) T. Events at equal times run in the order sample, kick, take-off.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from vibsand.theory import ball
from vibsand.vocabulary import EV_KICK, EV_STROBE, EV_TAKEOFF

__all__ = ["Schedule", "Events", "ball_schedule", "delta_schedule"]

TWO_PI = 2.0 * np.pi
_PRIO_LUT = np.array([3, 1, 2, 0])  # indexed by kind: sample 0, kick 1, take-off 2


@dataclass(frozen=True)
class Schedule:
    """Flights of each member's drive cycle, in absolute phase omega t (rad).

    takeoff, landing, v0: (M, K), NaN-padded beyond n_flights; the cycle repeats every
    2 pi span. v0 is the kick strength in sqrt(g h0) (= f/omega for the ball).
    """

    omega: np.ndarray      # (M,)
    n_flights: np.ndarray  # (M,) int
    span: np.ndarray       # (M,) int, drive periods per stored cycle
    takeoff: np.ndarray    # (M, K)
    landing: np.ndarray    # (M, K)
    v0: np.ndarray         # (M, K)
    chaotic: np.ndarray    # (M,) bool

    def in_flight(self, phase: np.ndarray) -> np.ndarray:
        """True where the member's layer is in flight at absolute phase `phase` (M,)."""
        m = self.omega.size
        out = np.zeros(m, dtype=bool)
        has = self.n_flights > 0
        if not has.any():
            return out
        lc = TWO_PI * self.span
        t0 = np.where(has, self.takeoff[:, 0], 0.0)
        c = np.floor((phase - t0) / lc)
        for dc in (-1.0, 0.0):
            base = (c + dc)[:, None] * lc[:, None]
            lo = self.takeoff + base
            hi = self.landing + base
            inside = (lo <= phase[:, None]) & (phase[:, None] < hi)
            out |= np.nan_to_num(inside, nan=0).astype(bool).any(axis=1)
        return out & has


@dataclass(frozen=True)
class Events:
    """Event arrays for one launch window, (M, E) each, sorted in time per member."""

    t: np.ndarray       # float64 times
    kind: np.ndarray    # int32 EV_*
    val: np.ndarray     # float64 kick strength, or snapshot slot for samples (-1: none)
    slot: np.ndarray    # int32 observation slot of samples (0..K-1), -1 otherwise
    count: np.ndarray   # int32 events per member


@functools.lru_cache(maxsize=1 << 16)
def _attractor_of(gamma: float, seed: int):
    """One Gamma's attractor, always computed alone: its bits then never depend on which
    other Gammas share a batch (the vectorised path converges batch-wise)."""
    a = ball.attractor(np.array([gamma]), seed=seed)
    n = int(a.n_flights[0])
    return (n, max(int(a.span[0]), 1), a.takeoff[0, :n].copy(), a.landing[0, :n].copy(), a.f[0, :n].copy(),
            bool(a.chaotic[0]))


def ball_schedule(gamma, omega, *, seed: int = 0) -> Schedule:
    """Schedules from the inelastic-ball attractor at each member's Gamma.

    Each distinct Gamma is solved on its own (and cached), so a member's drive is the same
    bits whatever else is in its batch.
    """
    gamma = np.asarray(gamma, dtype=np.float64)
    omega = np.asarray(omega, dtype=np.float64)
    ug, inv = np.unique(gamma, return_inverse=True)
    rows = [_attractor_of(float(g), int(seed)) for g in ug]
    k = max([r[0] for r in rows] + [1])
    take = np.full((ug.size, k), np.nan)
    land = np.full((ug.size, k), np.nan)
    f = np.full((ug.size, k), np.nan)
    for i, (n, _, t_, l_, f_, _) in enumerate(rows):
        take[i, :n], land[i, :n], f[i, :n] = t_, l_, f_
    n_fl = np.array([r[0] for r in rows], dtype=np.int64)
    span = np.array([r[1] for r in rows], dtype=np.int64)
    chaotic = np.array([r[5] for r in rows], dtype=bool)
    return Schedule(
        omega=omega,
        n_flights=n_fl[inv],
        span=span[inv],
        takeoff=take[inv],
        landing=land[inv],
        v0=f[inv] / omega[:, None],
        chaotic=chaotic[inv],
    )


def delta_schedule(v0, omega) -> Schedule:
    """One kick of strength v0 per period at phase 0 (mod 2 pi), no contact."""
    omega = np.asarray(omega, dtype=np.float64)
    v0 = np.asarray(v0, dtype=np.float64)
    m = omega.size
    # a zero-length 'flight' ending at phase 2 pi: the kick lands at t = j T
    return Schedule(
        omega=omega,
        n_flights=np.ones(m, dtype=np.int64),
        span=np.ones(m, dtype=np.int64),
        takeoff=np.full((m, 1), 0.0),
        landing=np.full((m, 1), TWO_PI),
        v0=v0[:, None].copy(),
        chaotic=np.zeros(m, dtype=bool),
    )


def window_events(sched: Schedule, p0: int, p1: int, *, strobe_phase: float = 0.0,
                  snapshot_slots: np.ndarray | None = None, takeoffs: bool = True) -> Events:
    """Events of periods [p0, p1) for every member: kicks, take-offs and samples.

    snapshot_slots: (p1 - p0,) int, the snapshot slot of each period's sample or -1.
    takeoffs=False drops take-off events (no contact effect: contact state is unused).
    """
    m = sched.omega.size
    k_per = p1 - p0
    a = TWO_PI * (p0 + strobe_phase)          # window start phase
    b = TWO_PI * (p1 + strobe_phase)          # window end phase
    omega = sched.omega
    # samples, at the end of each period
    ks = np.arange(k_per)
    st_phase = TWO_PI * (p0 + 1 + ks + strobe_phase)
    st_t = np.broadcast_to(st_phase[None, :], (m, k_per)) / omega[:, None]
    snaps = np.full(k_per, -1.0) if snapshot_slots is None else np.asarray(snapshot_slots, dtype=np.float64)
    parts_t = [st_t]
    parts_kind = [np.full((m, k_per), EV_STROBE)]
    parts_val = [np.broadcast_to(snaps[None, :], (m, k_per))]
    parts_slot = [np.broadcast_to(ks[None, :], (m, k_per))]
    nf = sched.n_flights
    if nf.max() > 0:
        lc = TWO_PI * sched.span.astype(np.float64)
        kmax = sched.takeoff.shape[1]
        cycles = int(np.ceil(np.max((b - a) / lc))) + 3
        e_max = cycles * kmax
        e = np.arange(e_max)[None, :]
        nfs = np.maximum(nf, 1)[:, None]
        t0 = np.where(nf > 0, sched.takeoff[:, 0], 0.0)
        c_lo = np.floor((a - t0) / lc) - 1.0
        cyc = c_lo[:, None] + (e // nfs)
        kk = e % nfs
        valid = (e < cycles * nfs) & (nf[:, None] > 0)
        land = np.take_along_axis(sched.landing, kk, axis=1) + cyc * lc[:, None]
        take = np.take_along_axis(sched.takeoff, kk, axis=1) + cyc * lc[:, None]
        # a take-off never precedes the landing of the flight before it: where the ball
        # leaves at once (no rest), both are one instant up to rounding, and the kick must
        # come first (equal times sort kick before take-off)
        take[:, 1:] = np.maximum(take[:, 1:], np.where(np.isfinite(land[:, :-1]), land[:, :-1], -np.inf))
        v0 = np.take_along_axis(sched.v0, kk, axis=1)
        # kicks and take-offs belong to [a, b): one at b is the next window's first event
        kick_ok = valid & (land >= a) & (land < b)
        parts_t.append(np.where(kick_ok, land / omega[:, None], np.inf))
        parts_kind.append(np.full(land.shape, EV_KICK))
        parts_val.append(np.where(kick_ok, v0, 0.0))
        parts_slot.append(np.full(land.shape, -1))
        if takeoffs:
            take_ok = valid & (take >= a) & (take < b)
            parts_t.append(np.where(take_ok, take / omega[:, None], np.inf))
            parts_kind.append(np.full(take.shape, EV_TAKEOFF))
            parts_val.append(np.zeros(take.shape))
            parts_slot.append(np.full(take.shape, -1))
    t = np.concatenate(parts_t, axis=1)
    kind = np.concatenate(parts_kind, axis=1).astype(np.int32)
    val = np.concatenate(parts_val, axis=1).astype(np.float64)
    slot = np.concatenate(parts_slot, axis=1).astype(np.int32)
    prio = _PRIO_LUT[kind]
    order = np.lexsort((prio, t), axis=1) if t.size else np.zeros_like(kind)
    t = np.take_along_axis(t, order, axis=1)
    kind = np.take_along_axis(kind, order, axis=1)
    val = np.take_along_axis(val, order, axis=1)
    slot = np.take_along_axis(slot, order, axis=1)
    count = np.isfinite(t).sum(axis=1).astype(np.int32)
    width = int(count.max()) if count.size else 0
    t = np.where(np.isfinite(t), t, 0.0)[:, :width]
    return Events(t=np.ascontiguousarray(t), kind=np.ascontiguousarray(kind[:, :width]),
                  val=np.ascontiguousarray(val[:, :width]), slot=np.ascontiguousarray(slot[:, :width]),
                  count=count)


def cut_window(ev: Events, t_end: np.ndarray) -> Events:
    """The events of a window before the times t_end (m,), ending in one sample at t_end.

    A window of one period cut this way advances a member by a fraction of a period (the state
    then lies at another strobe phase: ``vibsand.sim.solver.Ensemble.advance_fraction``). The
    window's own samples are dropped; kicks and take-offs at or after t_end are left out.
    """
    t_end = np.asarray(t_end, dtype=np.float64)
    m = ev.t.shape[0]
    col = np.arange(ev.t.shape[1])[None, :]
    keep = (col < ev.count[:, None]) & (ev.kind != EV_STROBE) & (ev.t < t_end[:, None])
    count = keep.sum(axis=1).astype(np.int32) + 1
    width = int(count.max())
    t = np.zeros((m, width))
    kind = np.full((m, width), EV_STROBE, dtype=np.int32)
    val = np.full((m, width), -1.0)
    slot = np.zeros((m, width), dtype=np.int32)
    for i in range(m):
        k = np.flatnonzero(keep[i])
        c = k.size
        t[i, :c], kind[i, :c], val[i, :c], slot[i, :c] = ev.t[i, k], ev.kind[i, k], ev.val[i, k], ev.slot[i, k]
        t[i, c], kind[i, c], val[i, c], slot[i, c] = t_end[i], EV_STROBE, -1.0, 0
    return Events(t=t, kind=kind, val=val, slot=slot, count=count)
