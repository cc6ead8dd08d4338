"""The batched time stepper: a kernel factory keyed on the scene's effect set.

Equations (MODEL.md eq1a, eq1b; radial form with r-weights, see ``geometry.py``):

    h_t + div(v h)            = div(D1 grad h)
    v_t + [v v_x]             = -gamma(t) S(h_x) - B v + (D2 div v)_x

    rhs_v = drive + friction + viscosity + advection      (each a named term below)

Discretisation (the order is 2 in dx and 2 in dt for smooth solutions):

* staggered finite volumes: h at cell centres, v at faces; the mass flux
  F_j = a_j (v_j (h_j + h_{j+1})/2 - D1(h_face) (h_{j+1} - h_j)/dx) is conservative, so
  sum_i W_i h_i changes only by round-off;
* time: Heun's method (SSP-RK2), two forward-Euler stages averaged;
* positivity: each forward-Euler stage scales the outgoing fluxes of a cell by
  theta_i = min(1, W_i h_i / (dt * outflow_i)), so h >= 0 for any dt and the limiter is
  inactive (second order kept) wherever the layer is not about to be emptied;
* the impact is the exact kick v -> v - v0 S(h_x), applied after a step that ends exactly
  on the impact instant; take-off instants and stroboscopic samples are step ends too;
* dt is chosen per member and per step from its own stability limits,
  dt = safety / max_j(2 c_geo max(D1, D2)/dx^2 + (|v| + sqrt(gamma h))/dx + B).

One thread advances one layer over a whole launch window of many drive periods (many steps
per launch); members never interact, so a member of a batch computes exactly what it would
compute alone. Disabled effects are removed at code generation by ``wp.static``.
"""

import functools

import warp as wp

from .advection import velocity_advection
from .contact import contact_acceleration
from .diffusion import height_law
from .fluidization import fluidized_viscosity
from .geometry import radial_cell_volume, radial_face_area
from .kick import kicked_velocity
from .observe import NOBS
from .repose import repose_friction
from .saturation import saturated_slope

# columns of the per-member parameter table par[M, NPAR] (float64)
PARAM_NAMES = (
    "gamma", "omega", "D1", "D2", "B0", "B1", "kappa", "eta", "v_f", "p1", "p2", "length",
    "v0", "ic_kind", "ic_amp", "ic_width", "ic_depth", "ic_center", "noise",
)
NPAR = len(PARAM_NAMES)
P = {name: k for k, name in enumerate(PARAM_NAMES)}

# event kinds
EV_KICK = 1      # impact: kick with strength ev_val, layer lands (contact starts)
EV_TAKEOFF = 2   # take-off: contact ends
EV_STROBE = 3    # stroboscopic sample into obs slot ev_slot; snapshot slot int(ev_val) (-1: none)
EV_LAND = 4      # contact starts without a kick (used to start a window mid-contact)

# member status
ST_OK = 0
ST_NONFINITE = 1
ST_NEGATIVE = 2
ST_STALLED = 3

# IC kinds
IC_FLAT = 0
IC_OSCILLON = 1
IC_GIVEN = 2     # the host uploaded h, v: only the seeded noise is added

_P = {k: wp.constant(v) for k, v in P.items()}


@functools.lru_cache(maxsize=None)
def build_kernels(
    *,
    height_diffusion: bool,
    repose: bool,
    fluidization: bool,
    saturation: bool,
    contact: bool,
    advection: bool,
    radial: bool,
    periodic: bool,
    dtype=wp.float32,
):
    """Return (advance, init) kernels specialised for one effect set and precision.

    Keyed (cached) on the flags, so members that share an effect set share one compiled
    kernel. A flag that is False removes its term from the generated code.
    """
    if radial and periodic:
        raise ValueError("a radial layer has an axis and a wall; it cannot be periodic")
    F = dtype
    GEO = 4.0 / 3.0 if radial else 1.0   # the radial grad-div operator is stiffer at the axis

    I_GAMMA, I_OMEGA, I_D1, I_D2 = _P["gamma"], _P["omega"], _P["D1"], _P["D2"]
    I_B0, I_B1, I_KAPPA, I_ETA, I_VF = _P["B0"], _P["B1"], _P["kappa"], _P["eta"], _P["v_f"]
    I_P1, I_P2, I_L = _P["p1"], _P["p2"], _P["length"]
    I_KIND, I_AMP, I_WIDTH = _P["ic_kind"], _P["ic_amp"], _P["ic_width"]
    I_DEPTH, I_CENTER, I_NOISE = _P["ic_depth"], _P["ic_center"], _P["noise"]

    @wp.func
    def cell_volume(i: int, dx: F):
        if wp.static(radial):
            return radial_cell_volume(i, dx)
        else:
            return dx

    @wp.func
    def face_area(j: int, dx: F):
        if wp.static(radial):
            return radial_face_area(j, dx)
        else:
            return F(1.0)

    @wp.func
    def left_face_velocity(v: wp.array2d(dtype=F), m: int, i: int, n: int):
        """v at the left face of cell i (face i-1): wraps if periodic, 0 at a wall/axis."""
        if i > 0:
            return v[m, i - 1]
        if wp.static(periodic):
            return v[m, n - 1]
        else:
            return F(0.0)

    @wp.func
    def cell_viscosity(h: wp.array2d(dtype=F), v: wp.array2d(dtype=F), m: int, i: int, n: int,
                       d2_0: F, p2: F, eta: F, vf: F):
        """D2 at cell i: D2_0 [* h^p2] [* (1 + eta exp(-(v_c/v_f)^2))]."""
        d2 = d2_0
        if wp.static(height_diffusion):
            d2 = height_law(d2_0, h[m, i], p2)
        if wp.static(fluidization):
            vc = F(0.5) * (v[m, i] + left_face_velocity(v, m, i, n))
            d2 = fluidized_viscosity(d2, eta, vf, vc)
        return d2

    @wp.func
    def cell_stress(h: wp.array2d(dtype=F), v: wp.array2d(dtype=F), m: int, i: int, n: int, dx: F,
                    d2_0: F, p2: F, eta: F, vf: F):
        """Viscous stress D2 * div(v) at cell i, div = (a_i v_i - a_{i-1} v_{i-1}) / W_i."""
        vl = left_face_velocity(v, m, i, n)
        div = (face_area(i, dx) * v[m, i] - face_area(i - 1, dx) * vl) / cell_volume(i, dx)
        return cell_viscosity(h, v, m, i, n, d2_0, p2, eta, vf) * div

    @wp.func
    def rhs(h: wp.array2d(dtype=F), v: wp.array2d(dtype=F), flux: wp.array2d(dtype=F),
            rv: wp.array2d(dtype=F), par: wp.array2d(dtype=wp.float64), m: int, n: int, dx: F,
            gam: F):
        """Face fluxes of h and the velocity right-hand side; returns the stability rate."""
        inv_dx = F(1.0) / dx
        d1_0 = F(par[m, I_D1])
        d2_0 = F(par[m, I_D2])
        b0 = F(par[m, I_B0])
        b1 = F(par[m, I_B1])
        kappa = F(par[m, I_KAPPA])
        eta = F(par[m, I_ETA])
        vf = F(par[m, I_VF])
        p1 = F(par[m, I_P1])
        p2 = F(par[m, I_P2])
        nf = n
        if wp.static(not periodic):
            nf = n - 1
            flux[m, n - 1] = F(0.0)
            rv[m, n - 1] = F(0.0)
        rate = F(0.0)
        sig_first = cell_stress(h, v, m, 0, n, dx, d2_0, p2, eta, vf)
        sig_l = sig_first
        for j in range(nf):
            jr = j + 1
            if wp.static(periodic):
                if jr == n:
                    jr = 0
            hl = h[m, j]
            hr = h[m, jr]
            hx = (hr - hl) * inv_dx
            hf = F(0.5) * (hl + hr)
            vj = v[m, j]
            # mass flux: advective (v h) and diffusive (-D1 h_x)
            d1 = d1_0
            if wp.static(height_diffusion):
                d1 = height_law(d1_0, hf, p1)
            flux[m, j] = face_area(j, dx) * (vj * hf - d1 * hx)
            # named terms of the velocity equation
            sig_r = sig_first
            if jr != 0:
                sig_r = cell_stress(h, v, m, jr, n, dx, d2_0, p2, eta, vf)
            viscosity = (sig_r - sig_l) * inv_dx
            sig_l = sig_r
            friction_b = b0
            if wp.static(repose):
                friction_b = repose_friction(b0, b1, kappa, hx)
            friction = -friction_b * vj
            total = viscosity + friction
            if wp.static(contact):
                slope = hx
                if wp.static(saturation):
                    slope = saturated_slope(hx)
                total = total - gam * slope
            if wp.static(advection):
                vl = left_face_velocity(v, m, j, n)
                vr = F(0.0)
                if wp.static(periodic):
                    vr = v[m, jr]
                else:
                    vr = v[m, j + 1]
                total = total + velocity_advection(vl, vj, vr, F(0.5) * inv_dx)
            rv[m, j] = total
            # stability rate of this face
            d2c = cell_viscosity(h, v, m, jr, n, d2_0, p2, eta, vf)
            dmax = wp.max(d1, d2c)
            wave = wp.abs(vj)
            if wp.static(contact):
                wave = wave + wp.sqrt(wp.max(gam * hf, F(0.0)))
            r = F(2.0 * GEO) * dmax * inv_dx * inv_dx + wave * inv_dx + friction_b
            rate = wp.max(rate, r)
        return rate

    @wp.func
    def euler_stage(hin: wp.array2d(dtype=F), vin: wp.array2d(dtype=F), hout: wp.array2d(dtype=F),
                    vout: wp.array2d(dtype=F), flux: wp.array2d(dtype=F), rv: wp.array2d(dtype=F),
                    theta: wp.array2d(dtype=F), m: int, n: int, dx: F, dt: F):
        """hout = hin - dt div(limited flux), vout = vin + dt rv (in place allowed)."""
        # positivity limiter: scale the outflow of a cell that would otherwise empty
        for i in range(n):
            out = wp.max(flux[m, i], F(0.0))
            if i > 0:
                out = out + wp.max(-flux[m, i - 1], F(0.0))
            else:
                if wp.static(periodic):
                    out = out + wp.max(-flux[m, n - 1], F(0.0))
            th = F(1.0)
            avail = cell_volume(i, dx) * wp.max(hin[m, i], F(0.0))
            if out * dt > avail:
                th = avail / (out * dt)
            theta[m, i] = th
        g_prev = F(0.0)
        if wp.static(periodic):
            f_last = flux[m, n - 1]
            if f_last > F(0.0):
                g_prev = f_last * theta[m, n - 1]
            else:
                g_prev = f_last * theta[m, 0]
        for i in range(n):
            f = flux[m, i]
            ir = i + 1
            if ir == n:
                ir = 0
            g = F(0.0)
            if f > F(0.0):
                g = f * theta[m, i]
            else:
                g = f * theta[m, ir]
            hnew = hin[m, i] - dt * (g - g_prev) / cell_volume(i, dx)
            hout[m, i] = wp.max(hnew, F(0.0))
            g_prev = g
            vout[m, i] = vin[m, i] + dt * rv[m, i]

    @wp.func
    def stage_gamma(par: wp.array2d(dtype=wp.float64), m: int, t: wp.float64, in_contact: int):
        g = wp.float64(0.0)
        if wp.static(contact):
            if in_contact != 0:
                g = contact_acceleration(par[m, I_GAMMA], par[m, I_OMEGA], t)
        return F(g)

    @wp.func
    def kick(h: wp.array2d(dtype=F), v: wp.array2d(dtype=F), m: int, n: int, dx: F, v0: F):
        nf = n
        if wp.static(not periodic):
            nf = n - 1
        inv_dx = F(1.0) / dx
        for j in range(nf):
            jr = j + 1
            if jr == n:
                jr = 0
            hx = (h[m, jr] - h[m, j]) * inv_dx
            slope = hx
            if wp.static(saturation):
                slope = saturated_slope(hx)
            v[m, j] = kicked_velocity(v[m, j], v0, slope)

    @wp.func
    def observe(h: wp.array2d(dtype=F), v: wp.array2d(dtype=F), hp1: wp.array2d(dtype=F),
                hp2: wp.array2d(dtype=F), obs: wp.array3d(dtype=wp.float64), slot: int, m: int,
                n: int, dx: F, thr: wp.float64, t: wp.float64):
        """Write one stroboscopic sample (observe.OBS_NAMES) and roll the history h(t-T), h(t-2T)."""
        mass = wp.float64(0.0)
        vol = wp.float64(0.0)
        hmin = wp.float64(1.0e30)
        hmax = wp.float64(-1.0e30)
        vmax = wp.float64(0.0)
        for i in range(n):
            w = wp.float64(cell_volume(i, dx))
            hi = wp.float64(h[m, i])
            mass = mass + w * hi
            vol = vol + w
            hmin = wp.min(hmin, hi)
            hmax = wp.max(hmax, hi)
            vmax = wp.max(vmax, wp.abs(wp.float64(v[m, i])))
        hbar = mass / vol
        s1 = wp.float64(0.0)
        s2 = wp.float64(0.0)
        ext = wp.float64(0.0)
        wsum = wp.float64(0.0)
        cx = wp.float64(0.0)
        cy = wp.float64(0.0)
        regions = int(0)
        prev_on = int(0)
        first_on = int(0)
        length = wp.float64(dx) * wp.float64(n)
        for i in range(n):
            w = wp.float64(cell_volume(i, dx))
            hi = wp.float64(h[m, i])
            e1 = hi - wp.float64(hp1[m, i])
            e2 = hi - wp.float64(hp2[m, i])
            s1 = s1 + w * e1 * e1
            s2 = s2 + w * e2 * e2
            dev = hi - hbar
            x = (wp.float64(i) + wp.float64(0.5)) * wp.float64(dx)
            wgt = w * dev * dev
            wsum = wsum + wgt
            if wp.static(periodic):
                ang = wp.float64(6.283185307179586) * x / length
                cx = cx + wgt * wp.cos(ang)
                cy = cy + wgt * wp.sin(ang)
            else:
                cx = cx + wgt * x
            on = int(0)
            if wp.abs(dev) > thr:
                on = 1
                ext = ext + w
            if i == 0:
                first_on = on
            if on == 1 and prev_on == 0:
                regions = regions + 1
            prev_on = on
            hp2[m, i] = hp1[m, i]
            hp1[m, i] = h[m, i]
        if wp.static(periodic):
            if first_on == 1 and prev_on == 1 and regions > 1:
                regions = regions - 1   # the region wrapping around x = 0 was counted twice
        center = wp.float64(0.0)
        if wsum > wp.float64(0.0):
            if wp.static(periodic):
                ang = wp.atan2(cy, cx)
                if ang < wp.float64(0.0):
                    ang = ang + wp.float64(6.283185307179586)
                center = ang * length / wp.float64(6.283185307179586)
            else:
                center = cx / wsum
        if wp.static(radial):
            ext = wp.sqrt(wp.float64(2.0) * ext)
        obs[m, slot, 0] = t
        obs[m, slot, 1] = hmax - hmin
        obs[m, slot, 2] = mass
        obs[m, slot, 3] = hmin
        obs[m, slot, 4] = hmax
        obs[m, slot, 5] = wp.sqrt(s1 / vol)
        obs[m, slot, 6] = wp.sqrt(s2 / vol)
        obs[m, slot, 7] = ext
        obs[m, slot, 8] = center
        obs[m, slot, 9] = wp.float64(regions)
        obs[m, slot, 10] = vmax
        return mass

    @wp.kernel(module="unique")
    def advance(
        h: wp.array2d(dtype=F), v: wp.array2d(dtype=F),
        h1: wp.array2d(dtype=F), v1: wp.array2d(dtype=F),
        flux: wp.array2d(dtype=F), rv: wp.array2d(dtype=F), theta: wp.array2d(dtype=F),
        hp1: wp.array2d(dtype=F), hp2: wp.array2d(dtype=F),
        par: wp.array2d(dtype=wp.float64),
        t_state: wp.array(dtype=wp.float64), contact_state: wp.array(dtype=wp.int32),
        status: wp.array(dtype=wp.int32), steps: wp.array(dtype=wp.int32),
        ev_t: wp.array2d(dtype=wp.float64), ev_kind: wp.array2d(dtype=wp.int32),
        ev_val: wp.array2d(dtype=wp.float64), ev_slot: wp.array2d(dtype=wp.int32),
        n_ev: wp.array(dtype=wp.int32),
        obs: wp.array3d(dtype=wp.float64), snap_h: wp.array3d(dtype=F), snap_v: wp.array3d(dtype=F),
        n: int, safety: wp.float64, thr: wp.float64, dt_floor: wp.float64,
    ):
        m = wp.tid()
        steps[m] = 0
        if status[m] != 0:
            return
        dx = F(par[m, I_L] / wp.float64(n))
        t = t_state[m]
        in_contact = contact_state[m]
        count = int(0)
        for e in range(n_ev[m]):
            te = ev_t[m, e]
            while t < te:
                gam = stage_gamma(par, m, t, in_contact)
                rate = rhs(h, v, flux, rv, par, m, n, dx, gam)
                dt64 = safety / wp.float64(rate)
                remaining = te - t
                if not (dt64 > dt_floor):
                    if remaining > dt_floor:
                        status[m] = 3
                        t_state[m] = t
                        steps[m] = count
                        return
                if dt64 >= remaining:
                    dt64 = remaining
                elif dt64 * wp.float64(2.0) > remaining:
                    dt64 = wp.float64(0.5) * remaining
                dt = F(dt64)
                euler_stage(h, v, h1, v1, flux, rv, theta, m, n, dx, dt)
                gam2 = stage_gamma(par, m, t + dt64, in_contact)
                rhs(h1, v1, flux, rv, par, m, n, dx, gam2)
                euler_stage(h1, v1, h1, v1, flux, rv, theta, m, n, dx, dt)
                for i in range(n):
                    h[m, i] = F(0.5) * (h[m, i] + h1[m, i])
                    v[m, i] = F(0.5) * (v[m, i] + v1[m, i])
                if dt64 == remaining:
                    t = te
                else:
                    t = t + dt64
                count = count + 1
            kind = ev_kind[m, e]
            if kind == 1:
                kick(h, v, m, n, dx, F(ev_val[m, e]))
                in_contact = 1
            elif kind == 2:
                in_contact = 0
            elif kind == 4:
                in_contact = 1
            elif kind == 3:
                slot = ev_slot[m, e]
                mass = observe(h, v, hp1, hp2, obs, slot, m, n, dx, thr, t)
                snap = int(ev_val[m, e])
                if snap >= 0:
                    for i in range(n):
                        snap_h[m, snap, i] = h[m, i]
                        snap_v[m, snap, i] = v[m, i]
                if not wp.isfinite(mass) or not wp.isfinite(obs[m, slot, 10]):
                    status[m] = 1
                    t_state[m] = t
                    steps[m] = count
                    return
                if obs[m, slot, 3] < wp.float64(0.0):
                    status[m] = 2
                    t_state[m] = t
                    steps[m] = count
                    return
        t_state[m] = t
        contact_state[m] = in_contact
        steps[m] = count

    @wp.kernel(module="unique")
    def init(h: wp.array2d(dtype=F), v: wp.array2d(dtype=F), hp1: wp.array2d(dtype=F),
             hp2: wp.array2d(dtype=F), par: wp.array2d(dtype=wp.float64),
             seeds: wp.array(dtype=wp.int32), n: int):
        """Seeded initial condition (Warp's counter-based RNG keyed on the member's seed)."""
        m = wp.tid()
        length = par[m, I_L]
        dx = length / wp.float64(n)
        kind = int(par[m, I_KIND])
        amp = par[m, I_AMP]
        width = par[m, I_WIDTH]
        depth = par[m, I_DEPTH]
        xc = par[m, I_CENTER] * length
        if wp.static(radial):
            xc = wp.float64(0.0)
        noise = par[m, I_NOISE]
        state = wp.rand_init(seeds[m])
        for i in range(n):
            hi = wp.float64(1.0)
            vi = wp.float64(0.0)
            if kind == 2:
                hi = wp.float64(h[m, i])
                vi = wp.float64(v[m, i])
            if kind == 1:
                xcell = (wp.float64(i) + wp.float64(0.5)) * dx - xc
                xface = (wp.float64(i) + wp.float64(1.0)) * dx - xc
                if wp.static(periodic):
                    if xcell > wp.float64(0.5) * length:
                        xcell = xcell - length
                    if xcell < wp.float64(-0.5) * length:
                        xcell = xcell + length
                    if xface > wp.float64(0.5) * length:
                        xface = xface - length
                    if xface < wp.float64(-0.5) * length:
                        xface = xface + length
                sc = xcell / width
                sf = xface / width
                hi = wp.float64(1.0) - depth * wp.exp(-sc * sc)
                # inward velocity, max |v| = amp: -amp sqrt(2e) s exp(-s^2)
                vi = -amp * wp.float64(2.331643981597124) * sf * wp.exp(-sf * sf)
            u = wp.float64(wp.randf(state))
            hi = hi + noise * (wp.float64(2.0) * u - wp.float64(1.0))
            h[m, i] = F(wp.max(hi, wp.float64(0.0)))
            if wp.static(not periodic):
                if i == n - 1:
                    vi = wp.float64(0.0)
            v[m, i] = F(vi)
            hp1[m, i] = h[m, i]
            hp2[m, i] = h[m, i]

    return advance, init
