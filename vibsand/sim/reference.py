"""Plain NumPy reference of the same discrete scheme as ``vibsand.kernels.step``.

Written for clarity, not speed: one member at a time, vectorised over cells. The tests run
both on the same input and compare (float64: to near round-off). It mirrors the kernel term
by term: staggered finite volumes, positivity-limited fluxes, the SSP Runge-Kutta step of
``vibsand.sim.tableau`` (time_order 1 forward Euler, 2 Heun, 3 SSP-RK3; the stage loop of
``vibsand.sim.numpy_step``) with per-member adaptive dt chosen from the first stage's stability
rate, exact kicks at the event instants and the in-kernel observables.
"""
from __future__ import annotations

import numpy as np

from vibsand.sim import metric
from vibsand.sim.numpy_step import ssp_step
from vibsand.sim.params import ParamTable
from vibsand.sim.solver import DEFAULT_SAFETY, DT_FLOOR_FRACTION, Effects
from vibsand.sim.tableau import tableau
from vibsand.sim.terms import velocity_term
from vibsand.theory.drive import Schedule, ball_schedule, delta_schedule, window_events
from vibsand.vocabulary import EV_KICK, EV_STROBE, EV_TAKEOFF

__all__ = ["ReferenceLayer", "run_reference"]


class ReferenceLayer:
    """One layer with the kernel's discrete scheme, in NumPy float64."""

    def __init__(self, params: dict, effects: Effects, n: int, safety: float = DEFAULT_SAFETY, excite_threshold: float = 0.05,
                 time_order: int = 2):
        self.tableau = tableau(time_order)
        self.time_order = self.tableau.order
        self.p = {k: float(v) for k, v in params.items()}
        self.fx = effects
        self.n = n
        self.safety = safety
        self.thr = excite_threshold
        self.dx = self.p["length"] / n
        self.periodic = effects.boundary == "periodic"
        self.radial = effects.geometry == "radial"
        j = np.arange(n)
        self.jr = (j + 1) % n
        self.active = np.ones(n, bool) if self.periodic else j < n - 1
        alpha = self.p.get("alpha", 1.0)
        self.alpha = alpha
        self.area = metric.face_areas(n, self.dx, radial=self.radial, alpha=alpha)     # a_j
        self.area_left = np.roll(self.area, 1)     # a_{j-1}; face -1 (axis or wall) carries v = 0
        self.vol = metric.cell_volumes(n, self.dx, radial=self.radial, alpha=alpha)    # W_i
        self.geo = metric.stability_factor(radial=self.radial, alpha=alpha)

    # -- pieces ---------------------------------------------------------------------------
    def _left(self, v):
        vl = np.roll(v, 1)
        if not self.periodic:
            vl[0] = 0.0
        return vl

    def _d2_cells(self, h, v):
        p, fx = self.p, self.fx
        d2 = np.full(self.n, p["D2"])
        if fx.height_diffusion:
            d2 = p["D2"] * h if p["p2"] == 1.0 else p["D2"] * np.maximum(h, 0.0) ** p["p2"]
        if fx.fluidization:
            vc = 0.5 * (v + self._left(v))
            d2 = d2 * (1.0 + p["eta"] * np.exp(-(vc / p["v_f"]) ** 2))
        return d2

    def rhs(self, h, v, gam):
        """The right-hand side at (h, v) under the acceleration gam: mass fluxes and velocity rates."""
        p, fx, dx = self.p, self.fx, self.dx
        jr = self.jr
        hx = (h[jr] - h) / dx
        hf = 0.5 * (h + h[jr])
        d1 = np.full(self.n, p["D1"])
        if fx.height_diffusion:
            d1 = p["D1"] * hf if p["p1"] == 1.0 else p["D1"] * np.maximum(hf, 0.0) ** p["p1"]
        flux = self.area * (v * hf - d1 * hx)
        vl = self._left(v)
        div = (self.area * v - self.area_left * vl) / self.vol
        d2 = self._d2_cells(h, v)
        sigma = d2 * div
        viscosity = (sigma[jr] - sigma) / dx
        b = np.full(self.n, p["B0"])
        if fx.repose:
            b = p["B0"] * (1.0 + p["B1"] * np.exp(-(hx / p["kappa"]) ** 2))
        total = viscosity - b * v
        if fx.contact:
            slope = hx / np.sqrt(1.0 + hx * hx) if fx.saturation else hx
            total = total - gam * slope
        nu = np.zeros(self.n)
        if fx.advection:
            vr = v[jr] if self.periodic else np.append(v[1:], 0.0)
            nu = np.maximum(0.5 * np.abs(v) * dx - np.minimum(d2, d2[jr]), 0.0)   # hybrid differencing
            total = total + (-v * (vr - vl) * 0.5 + nu * (vr - 2.0 * v + vl) / dx) / dx
        for name in fx.terms:           # registered velocity terms (vibsand.sim.terms)
            total = total + velocity_term(name).numpy(v, hx, hf, gam, p)
        wave = np.abs(v)
        if fx.contact:
            wave = wave + np.sqrt(np.maximum(gam * hf, 0.0))
        r = 2.0 * self.geo * (np.maximum(d1, d2[jr]) + nu) / dx**2 + wave / dx + b
        act = self.active
        flux = np.where(act, flux, 0.0)
        total = np.where(act, total, 0.0)
        return flux, total, float(np.max(r[act]))

    def euler(self, h, v, flux, rv, dt):
        """One forward-Euler update of (h, v) over dt: the face fluxes scaled down where a cell would give more
        than it holds (so h stays >= 0), as the kernel does, and v moved by its rates rv."""
        left_flux = np.roll(flux, 1)
        if not self.periodic:
            left_flux[0] = 0.0
        out = np.maximum(flux, 0.0) + np.maximum(-left_flux, 0.0)
        avail = self.vol * np.maximum(h, 0.0)
        theta = np.ones(self.n)
        lim = out * dt > avail
        theta[lim] = avail[lim] / (out[lim] * dt)
        g = np.where(flux > 0.0, flux * theta, flux * theta[self.jr])
        g_left = np.roll(g, 1)
        if not self.periodic:
            g_left[0] = 0.0
        hn = np.maximum(h - dt * (g - g_left) / self.vol, 0.0)
        return hn, v + dt * rv

    def gamma(self, t, in_contact):
        """The drive's acceleration gamma(t): 1 - Gamma sin(omega t) in contact, 0 in flight."""
        if self.fx.contact and in_contact:
            return 1.0 - self.p["gamma"] * np.sin(self.p["omega"] * t)
        return 0.0

    def kick(self, h, v, v0):
        """The exact impact kick v -> v - v0 S(h_x) at every active face."""
        hx = (h[self.jr] - h) / self.dx
        slope = hx / np.sqrt(1.0 + hx * hx) if self.fx.saturation else hx
        return np.where(self.active, v - v0 * slope, v)

    def step_size(self, rate, t, te, dt_floor):
        """The next step from t toward the event time te at the first stage's rate: (dt, te - t). The safety
        fraction of 1 / rate, landed exactly on te (the rest if it fits, else at most half of it);
        FloatingPointError where it fell to dt_floor short of te."""
        dt = self.safety / rate
        remaining = te - t
        if not dt > dt_floor and remaining > dt_floor:
            raise FloatingPointError("time step collapsed")
        if dt >= remaining:
            dt = remaining
        elif 2.0 * dt > remaining:
            dt = 0.5 * remaining
        return dt, remaining

    def step_to(self, h, v, t, te, in_contact, dt_floor):
        """Advance (h, v) from t to the event time te by the time scheme: (h, v, t, steps taken)."""
        steps = 0

        def stage_rhs(u, ts):
            return self.rhs(u[0], u[1], self.gamma(ts, in_contact))[:2]

        def stage_euler(u, rates, dt):
            return self.euler(u[0], u[1], rates[0], rates[1], dt)

        while t < te:
            flux, rv, rate = self.rhs(h, v, self.gamma(t, in_contact))
            dt, remaining = self.step_size(rate, t, te, dt_floor)
            h, v = ssp_step(self.tableau, (h, v), t, dt, stage_rhs, stage_euler, rates0=(flux, rv))
            t = te if dt == remaining else t + dt
            steps += 1
        return h, v, t, steps

    def observe(self, h, v, hp1, hp2, t):
        """The layer's observables at time t, as the kernel computes them (OBS_NAMES)."""
        w = self.vol
        mass = float(np.sum(w * h))
        vol = float(np.sum(w))
        hbar = mass / vol
        dev = h - hbar
        on = np.abs(dev) > self.thr
        regions = int(np.sum(on & ~np.roll(on, 1))) if self.periodic else int(np.sum(on & ~np.append(False, on[:-1])))
        if self.periodic and on.all():
            regions = 1 if on.any() else 0
        x = (np.arange(self.n) + 0.5) * self.dx
        wgt = w * dev * dev
        center = 0.0
        if wgt.sum() > 0:
            if self.periodic:
                length = self.dx * self.n
                ang = np.arctan2(np.sum(wgt * np.sin(2 * np.pi * x / length)), np.sum(wgt * np.cos(2 * np.pi * x / length)))
                center = (ang % (2 * np.pi)) * length / (2 * np.pi)
            else:
                center = float(np.sum(wgt * x) / wgt.sum())
        ext = metric.extent_radius(float(np.sum(w[on])), radial=self.radial, alpha=self.alpha)
        return np.array([t, h.max() - h.min(), mass, h.min(), h.max(),
                         np.sqrt(np.sum(w * (h - hp1) ** 2) / vol), np.sqrt(np.sum(w * (h - hp2) ** 2) / vol),
                         ext, center, regions, np.abs(v).max()])


def run_reference(params: ParamTable, *, effects: Effects, n_cells: int, initial, periods: int,
                  drive: str = "ball", safety: float = DEFAULT_SAFETY, strobe_phase: float = 0.0,
                  excite_threshold: float = 0.05, periods_per_window: int | None = None, time_order: int = 2):
    """Run every member with the NumPy reference from `initial` = (h, v), each (M, N).

    Returns (obs (M, periods, NOBS), h (M, N), v (M, N), steps (M,)).
    """
    m = params.size
    sched: Schedule = delta_schedule(params["v0"], params["omega"]) if drive == "delta" else ball_schedule(params["gamma"], params["omega"])
    h_all, v_all = (np.array(a, dtype=np.float64) for a in initial)
    obs = np.full((m, periods, 11), np.nan)
    steps = np.zeros(m, dtype=np.int64)
    windows = [(p, min(p + (periods_per_window or periods), periods)) for p in range(0, periods, periods_per_window or periods)]
    contact0 = ~sched.in_flight(np.full(m, 2 * np.pi * strobe_phase))
    for k in range(m):
        lay = ReferenceLayer({name: params[name][k] for name in params.columns}, effects, n_cells, safety,
                             excite_threshold, time_order)
        h, v = h_all[k].copy(), v_all[k].copy()
        if not lay.periodic:
            v[-1] = 0.0
        hp1, hp2 = h.copy(), h.copy()
        t = strobe_phase * 2 * np.pi / lay.p["omega"]
        in_contact = bool(contact0[k])
        dt_floor = DT_FLOOR_FRACTION * 2 * np.pi / lay.p["omega"]     # the member's own, as in the kernels
        for p0, p1 in windows:
            ev = window_events(sched, p0, p1, strobe_phase=strobe_phase, takeoffs=effects.contact)
            for e in range(ev.count[k]):
                h, v, t, s = lay.step_to(h, v, t, ev.t[k, e], in_contact, dt_floor)
                steps[k] += s
                kind = ev.kind[k, e]
                if kind == EV_KICK:
                    v = lay.kick(h, v, ev.val[k, e])
                    in_contact = True
                elif kind == EV_TAKEOFF:
                    in_contact = False
                elif kind == EV_STROBE:
                    obs[k, p0 + ev.slot[k, e]] = lay.observe(h, v, hp1, hp2, t)
                    hp2, hp1 = hp1, h.copy()
        h_all[k], v_all[k] = h, v
    return obs, h_all, v_all, steps
