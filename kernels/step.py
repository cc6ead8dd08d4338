"""The batched time stepper: a kernel factory keyed on the scene's effect set.

Equations (docs/model.md, "Equations"; radial form with r-weights, see ``geometry.py``):

    h_t + div(v h)            = div(D1 grad h)
    v_t + [v v_x]             = -gamma(t) S(h_x) - B v + (D2 div v)_x

    rhs_v = drive + friction + viscosity + advection      (each a named term below)

Discretisation (the order is 2 in dx and 2 in dt for smooth solutions):

* staggered finite volumes: h at cell centres, v at faces; the mass flux
  F_j = a_j (v_j (h_j + h_{j+1})/2 - D1(h_face) (h_{j+1} - h_j)/dx) is conservative, so
  sum_i W_i h_i changes only by round-off;
* time: Heun's method (SSP-RK2), two forward-Euler stages averaged (``time_order=2``,
  the default), or forward Euler (``time_order=1``: first order in dt);
* positivity: each forward-Euler stage scales the outgoing fluxes of a cell by
  theta_i = min(1, W_i h_i / (dt * outflow_i)), so h >= 0 for any dt and the limiter is
  inactive (second order kept) wherever the layer is not about to be emptied;
* the impact is the exact kick v -> v - v0 S(h_x), applied after a step that ends exactly
  on the impact instant; take-off instants and stroboscopic samples are step ends too;
* dt is chosen per member and per step from its own stability limits,
  dt = safety / max_j(2 c_geo max(D1, D2)/dx^2 + (|v| + sqrt(gamma h))/dx + B).

Device arrays hold the deviation dh = h - 1, not h: near a flat layer the increments and
slopes then keep their full relative precision (in float32 a layer stored as h ~ 1 loses
them to rounding every step). The functions below take deviations unless a parameter is
named h (the physical height).

One thread advances one layer over a whole launch window of many drive periods (many steps
per launch); members never interact, so a member of a batch computes exactly what it would
compute alone. Disabled effects are removed at code generation by ``wp.static``.
"""

import functools

import warp as wp

from .advection import hybrid_viscosity, velocity_advection
from .contact import contact_acceleration
from .diffusion import height_law, linear_height_law
from .fluidization import fluidized_viscosity
from .geometry import radial_cell_volume, radial_face_area
from .kick import kicked_velocity
from .observe import NOBS
from .repose import repose_friction
from .saturation import saturated_slope
from ..params import PARAM_COLUMNS
from ..vocabulary import EFFECT_NAMES, EV_KICK, EV_STROBE, EV_TAKEOFF, IC_GIVEN, IC_OSCILLON

# columns of the per-member parameter table par[M, NPAR] (float64), derived from params.SPECS
PARAM_NAMES = PARAM_COLUMNS
NPAR = len(PARAM_NAMES)
P = {name: k for k, name in enumerate(PARAM_NAMES)}

# member status
ST_OK = 0
ST_NONFINITE = 1
ST_NEGATIVE = 2
ST_STALLED = 3

# event and IC kinds (vibsand.vocabulary) as the kernels compare against them
EV_KICK_C, EV_TAKEOFF_C, EV_STROBE_C = wp.constant(EV_KICK), wp.constant(EV_TAKEOFF), wp.constant(EV_STROBE)
IC_OSCILLON_C, IC_GIVEN_C = wp.constant(IC_OSCILLON), wp.constant(IC_GIVEN)
_P = {k: wp.constant(v) for k, v in P.items()}
I_GAMMA, I_OMEGA, I_D1, I_D2 = _P["gamma"], _P["omega"], _P["D1"], _P["D2"]
I_B0, I_B1, I_KAPPA, I_ETA, I_VF = _P["B0"], _P["B1"], _P["kappa"], _P["eta"], _P["v_f"]
I_P1, I_P2, I_L = _P["p1"], _P["p2"], _P["length"]
I_KIND, I_AMP, I_WIDTH = _P["ic_kind"], _P["ic_amp"], _P["ic_width"]
I_DEPTH, I_CENTER, I_NOISE = _P["ic_depth"], _P["ic_center"], _P["noise"]
ST_NONFINITE_C = wp.constant(ST_NONFINITE)
ST_NEGATIVE_C = wp.constant(ST_NEGATIVE)
ST_STALLED_C = wp.constant(ST_STALLED)


# the per-cell and per-face pieces both time steppers unpack from build_terms, in this order
STEP_TERMS = ("coefficients", "step_to_event", "cell_volume", "inv_cell_volume", "stress", "face",
              "outflow_fraction", "limited_flux", "nonnegative", "kicked", "stage_gamma", "observe")
FLAG_NAMES = (*EFFECT_NAMES, "radial", "periodic", "unit_exponents")


def effect_flags(scope: dict) -> dict:
    """The compile-time flags of build_terms picked out of a factory's arguments (``locals()``)."""
    return {k: scope[k] for k in FLAG_NAMES}


@functools.lru_cache(maxsize=None)
def build_terms(*, height_diffusion: bool, repose: bool, fluidization: bool, saturation: bool,
                contact: bool, advection: bool, radial: bool, periodic: bool, unit_exponents: bool = False,
                dtype=wp.float32):
    """The scheme's per-cell and per-face pieces as ``wp.func``s, specialised for one effect set.

    unit_exponents: every member has p1 = p2 = 1 (the paper's D_i = D_i0 h), so the height
    law is built without pow(); the results are those of the general law bit for bit.

    Shared by the per-member loop kernel (``build_kernels``) and the block-per-member tiled
    kernel (``vibsand.kernels.tiled``), so both compute the same discrete scheme.
    """
    if radial and periodic:
        raise ValueError("a radial layer has an axis and a wall; it cannot be periodic")
    F = dtype
    GEO = 4.0 / 3.0 if radial else 1.0   # the radial grad-div operator is stiffer at the axis

    @wp.func
    def cell_volume(i: int, dx: F):
        if wp.static(radial):
            return radial_cell_volume(i, dx)
        else:
            return dx

    @wp.func
    def inv_cell_volume(i: int, inv_dx: F):
        """1 / W_i, without a division in the planar case."""
        if wp.static(radial):
            return inv_dx * inv_dx / (F(i) + F(0.5))
        else:
            return inv_dx

    @wp.func
    def face_area(j: int, dx: F):
        if wp.static(radial):
            return radial_face_area(j, dx)
        else:
            return F(1.0)

    @wp.func
    def step_to_event(dt: wp.float64, remaining: wp.float64):
        """Land exactly on the next event: take the rest if it fits, else at most half of it
        (so no sliver of a step is left before the event)."""
        if dt >= remaining:
            return remaining
        if dt * wp.float64(2.0) > remaining:
            return wp.float64(0.5) * remaining
        return dt

    @wp.func
    def coefficients(par: wp.array2d(dtype=wp.float64), m: int):
        """Member m's transport coefficients in the state's precision:
        (D1_0, D2_0, B0, B1, 1/kappa, eta, 1/v_f, p1, p2); the reciprocals are taken once per
        member here, not once per face and stage."""
        return (F(par[m, I_D1]), F(par[m, I_D2]), F(par[m, I_B0]), F(par[m, I_B1]),
                F(1.0) / F(par[m, I_KAPPA]), F(par[m, I_ETA]), F(1.0) / F(par[m, I_VF]),
                F(par[m, I_P1]), F(par[m, I_P2]))

    @wp.func
    def stress(h_i: F, v_left: F, v_i: F, i: int, dx: F, inv_dx: F, d2_0: F, p2: F, eta: F, inv_vf: F):
        """(D2 div v, D2) at cell i; div = (a_i v_i - a_{i-1} v_{i-1}) / W_i."""
        d2 = d2_0
        if wp.static(height_diffusion and unit_exponents):
            d2 = linear_height_law(d2_0, h_i)
        if wp.static(height_diffusion and not unit_exponents):
            d2 = height_law(d2_0, h_i, p2)
        if wp.static(fluidization):
            d2 = fluidized_viscosity(d2, eta, inv_vf, F(0.5) * (v_i + v_left))
        div = (face_area(i, dx) * v_i - face_area(i - 1, dx) * v_left) * inv_cell_volume(i, inv_dx)
        return d2 * div, d2

    @wp.func
    def face(hl: F, hr: F, vl: F, vj: F, vr: F, sig_l: F, sig_r: F, d2_l: F, d2_r: F, j: int, dx: F,
             inv_dx: F, gam: F, d1_0: F, p1: F, b0: F, b1: F, inv_kappa: F):
        """Mass flux, velocity right-hand side and stability rate at face j.

        rhs_v = viscosity + friction [+ drive] [+ advection], each a named term.
        """
        hx = (hr - hl) * inv_dx              # hl, hr are deviations h - 1: the difference is exact
        hf = F(1.0) + F(0.5) * (hl + hr)
        d1 = d1_0
        if wp.static(height_diffusion and unit_exponents):
            d1 = linear_height_law(d1_0, hf)
        if wp.static(height_diffusion and not unit_exponents):
            d1 = height_law(d1_0, hf, p1)
        flux = face_area(j, dx) * (vj * hf - d1 * hx)
        viscosity = (sig_r - sig_l) * inv_dx
        b = b0
        if wp.static(repose):
            b = repose_friction(b0, b1, inv_kappa, hx)
        friction = -b * vj
        total = viscosity + friction
        if wp.static(contact):
            slope = hx
            if wp.static(saturation):
                slope = saturated_slope(hx)
            drive = -gam * slope
            total = total + drive
        nu = F(0.0)
        if wp.static(advection):
            nu = hybrid_viscosity(vj, dx, wp.min(d2_l, d2_r))
            total = total + velocity_advection(vl, vj, vr, inv_dx, nu)
        wave = wp.abs(vj)
        if wp.static(contact):
            wave = wave + wp.sqrt(wp.max(gam * hf, F(0.0)))
        rate = F(2.0 * GEO) * (wp.max(d1, d2_r) + nu) * inv_dx * inv_dx + wave * inv_dx + b
        return flux, total, rate

    @wp.func
    def outflow_fraction(f_right: F, f_left: F, dh_i: F, vol: F, dt: F):
        """theta_i = min(1, W_i h_i / (dt * outflow_i)): the positivity limiter (dh_i = h_i - 1)."""
        out = wp.max(f_right, F(0.0)) + wp.max(-f_left, F(0.0))
        avail = vol * wp.max(F(1.0) + dh_i, F(0.0))
        th = F(1.0)
        if out * dt > avail:
            th = avail / (out * dt)
        return th

    @wp.func
    def nonnegative(dh: F):
        """Clamp the deviation dh = h - 1 at h = 0 (round-off), but let a NaN through."""
        if dh < F(-1.0):
            return F(-1.0)
        return dh

    @wp.func
    def limited_flux(f: F, th_left_cell: F, th_right_cell: F):
        """A face flux scaled by the limiter of its donor cell."""
        if f > F(0.0):
            return f * th_left_cell
        return f * th_right_cell

    @wp.func
    def kicked(v: F, hl: F, hr: F, dx: F, v0: F):
        hx = (hr - hl) / dx
        slope = hx
        if wp.static(saturation):
            slope = saturated_slope(hx)
        return kicked_velocity(v, v0, slope)

    @wp.func
    def stage_gamma(gamma_plate: wp.float64, omega: wp.float64, t: wp.float64, in_contact: int):
        g = wp.float64(0.0)
        if wp.static(contact):
            if in_contact != 0:
                g = contact_acceleration(gamma_plate, omega, t)
        return F(g)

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
        vsum = wp.float64(0.0)      # NaN-propagating, unlike max()
        for i in range(n):
            w = wp.float64(cell_volume(i, dx))
            hi = wp.float64(h[m, i]) + wp.float64(1.0)
            mass = mass + w * hi
            vol = vol + w
            hmin = wp.min(hmin, hi)
            hmax = wp.max(hmax, hi)
            va = wp.abs(wp.float64(v[m, i]))
            vmax = wp.max(vmax, va)
            vsum = vsum + va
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
            hi = wp.float64(h[m, i]) + wp.float64(1.0)
            e1 = wp.float64(h[m, i]) - wp.float64(hp1[m, i])
            e2 = wp.float64(h[m, i]) - wp.float64(hp2[m, i])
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
        status = int(0)
        if not wp.isfinite(mass) or not wp.isfinite(vsum):
            status = ST_NONFINITE_C
        elif hmin < wp.float64(0.0):
            status = ST_NEGATIVE_C
        return status

    @wp.kernel(module="unique", enable_backward=False)   # forward only: no adjoint code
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
            if kind == IC_GIVEN_C:
                hi = wp.float64(h[m, i]) + wp.float64(1.0)
                vi = wp.float64(v[m, i])
            if kind == IC_OSCILLON_C:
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
            h[m, i] = F(wp.max(hi, wp.float64(0.0)) - wp.float64(1.0))
            if wp.static(not periodic):
                if i == n - 1:
                    vi = wp.float64(0.0)
            v[m, i] = F(vi)
            hp1[m, i] = h[m, i]
            hp2[m, i] = h[m, i]

    return dict(coefficients=coefficients, step_to_event=step_to_event, cell_volume=cell_volume,
                inv_cell_volume=inv_cell_volume, face_area=face_area, stress=stress, face=face,
                outflow_fraction=outflow_fraction, limited_flux=limited_flux, nonnegative=nonnegative,
                kicked=kicked, stage_gamma=stage_gamma, observe=observe, init=init)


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
    unit_exponents: bool = False,
    dtype=wp.float32,
    time_order: int = 2,
    fast_math: bool = False,
):
    """Return (advance, init): the per-member loop kernels for one effect set and precision.

    fast_math compiles the CUDA code with approximate division, square root and exp
    (nvcc --use_fast_math); the CPU build ignores it.

    time_order 2 is Heun's method (the default); 1 is forward Euler (one stage, half the
    work; with dt ~ dx^2 set by diffusion its O(dt) error is still O(dx^2)).

    One thread advances one member; cached on the flags, so members that share an effect set
    share one compiled kernel. A flag that is False removes its term from the generated code;
    unit_exponents (see ``build_terms``) removes the general height law's pow().
    """
    terms = build_terms(**effect_flags(locals()), dtype=dtype)
    F = dtype
    (coefficients, step_to_event, cell_volume, inv_cell_volume, stress, face, outflow_fraction, limited_flux,
     nonnegative, kicked, stage_gamma, observe) = (terms[k] for k in STEP_TERMS)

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
    def rhs(h: wp.array2d(dtype=F), v: wp.array2d(dtype=F), flux: wp.array2d(dtype=F),
            rv: wp.array2d(dtype=F), par: wp.array2d(dtype=wp.float64), m: int, n: int, dx: F,
            gam: F):
        """Face fluxes of h and the velocity right-hand side; returns the stability rate."""
        inv_dx = F(1.0) / dx
        d1_0, d2_0, b0, b1, inv_kappa, eta, inv_vf, p1, p2 = coefficients(par, m)
        nf = n
        if wp.static(not periodic):
            nf = n - 1
            flux[m, n - 1] = F(0.0)
            rv[m, n - 1] = F(0.0)
        rate = F(0.0)
        sig_first, d2_first = stress(F(1.0) + h[m, 0], left_face_velocity(v, m, 0, n), v[m, 0], 0, dx, inv_dx,
                                     d2_0, p2, eta, inv_vf)
        sig_l = sig_first
        d2_l = d2_first
        for j in range(nf):
            jr = j + 1
            if wp.static(periodic):
                if jr == n:
                    jr = 0
            sig_r = sig_first
            d2_r = d2_first
            if jr != 0:
                sig_r, d2_r = stress(F(1.0) + h[m, jr], v[m, j], v[m, jr], jr, dx, inv_dx, d2_0, p2, eta, inv_vf)
            vr = v[m, jr]
            if wp.static(not periodic):
                vr = v[m, j + 1]
            f, total, r = face(h[m, j], h[m, jr], left_face_velocity(v, m, j, n), v[m, j], vr,
                               sig_l, sig_r, d2_l, d2_r, j, dx, inv_dx, gam, d1_0, p1, b0, b1, inv_kappa)
            flux[m, j] = f
            rv[m, j] = total
            sig_l = sig_r
            d2_l = d2_r
            rate = wp.max(rate, r)
        return rate

    @wp.func
    def euler_stage(hin: wp.array2d(dtype=F), vin: wp.array2d(dtype=F), hout: wp.array2d(dtype=F),
                    vout: wp.array2d(dtype=F), flux: wp.array2d(dtype=F), rv: wp.array2d(dtype=F),
                    theta: wp.array2d(dtype=F), m: int, n: int, dx: F, dt: F):
        """hout = hin - dt div(limited flux), vout = vin + dt rv (in place allowed)."""
        inv_dx = F(1.0) / dx
        # positivity limiter: scale the outflow of a cell that would otherwise empty
        for i in range(n):
            f_left = F(0.0)
            if i > 0:
                f_left = flux[m, i - 1]
            else:
                if wp.static(periodic):
                    f_left = flux[m, n - 1]
            theta[m, i] = outflow_fraction(flux[m, i], f_left, hin[m, i], cell_volume(i, dx), dt)
        g_prev = F(0.0)
        if wp.static(periodic):
            g_prev = limited_flux(flux[m, n - 1], theta[m, n - 1], theta[m, 0])
        for i in range(n):
            ir = i + 1
            if ir == n:
                ir = 0
            g = limited_flux(flux[m, i], theta[m, i], theta[m, ir])
            hout[m, i] = nonnegative(hin[m, i] - dt * (g - g_prev) * inv_cell_volume(i, inv_dx))
            g_prev = g
            vout[m, i] = vin[m, i] + dt * rv[m, i]

    # forward only (no adjoint code to compile); fast_math reaches the CUDA build only
    @wp.kernel(module="unique", enable_backward=False, module_options={"fast_math": bool(fast_math)})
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
        n: int, safety: wp.float64, thr: wp.float64, floor_frac: wp.float64,
    ):
        m = wp.tid()
        steps[m] = 0
        if status[m] != 0:
            return
        dx = F(par[m, I_L] / wp.float64(n))
        # a step below this fraction of the member's own period counts as a collapse
        dt_floor = floor_frac * wp.float64(6.283185307179586) / par[m, I_OMEGA]
        t = t_state[m]
        in_contact = contact_state[m]
        count = int(0)
        for e in range(n_ev[m]):
            te = ev_t[m, e]
            while t < te:
                gam = stage_gamma(par[m, I_GAMMA], par[m, I_OMEGA], t, in_contact)
                rate = rhs(h, v, flux, rv, par, m, n, dx, gam)
                dt64 = safety / wp.float64(rate)
                remaining = te - t
                if not (dt64 > dt_floor):
                    if remaining > dt_floor:
                        status[m] = ST_STALLED_C
                        t_state[m] = t
                        steps[m] = count
                        return
                dt64 = step_to_event(dt64, remaining)
                dt = F(dt64)
                if wp.static(time_order == 1):
                    euler_stage(h, v, h, v, flux, rv, theta, m, n, dx, dt)
                else:
                    euler_stage(h, v, h1, v1, flux, rv, theta, m, n, dx, dt)
                    gam2 = stage_gamma(par[m, I_GAMMA], par[m, I_OMEGA], t + dt64, in_contact)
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
            if kind == EV_KICK_C:
                v0 = F(ev_val[m, e])
                nf = n
                if wp.static(not periodic):
                    nf = n - 1
                for j in range(nf):
                    jr = j + 1
                    if jr == n:
                        jr = 0
                    v[m, j] = kicked(v[m, j], h[m, j], h[m, jr], dx, v0)
                in_contact = 1
            elif kind == EV_TAKEOFF_C:
                in_contact = 0
            elif kind == EV_STROBE_C:
                slot = ev_slot[m, e]
                bad = observe(h, v, hp1, hp2, obs, slot, m, n, dx, thr, t)
                snap = int(ev_val[m, e])
                if snap >= 0:
                    for i in range(n):
                        snap_h[m, snap, i] = F(wp.float64(h[m, i]) + wp.float64(1.0))
                        snap_v[m, snap, i] = v[m, i]
                if bad != 0:
                    status[m] = bad
                    t_state[m] = t
                    steps[m] = count
                    return
        t_state[m] = t
        contact_state[m] = in_contact
        steps[m] = count

    return advance, terms["init"]


@functools.lru_cache(maxsize=None)
def build_perturb(dtype=wp.float32):
    """Kernel adding mass-neutral seeded noise to h: h += a (u - mean(u)), u uniform in [-1, 1]."""
    F = dtype

    @wp.kernel(module="unique", enable_backward=False)   # forward only: no adjoint code
    def perturb(h: wp.array2d(dtype=F), seeds: wp.array(dtype=wp.int32), salt: int, amp: wp.float64, n: int):
        m = wp.tid()
        state = wp.rand_init(seeds[m], salt * 7919 + 1)
        mean = wp.float64(0.0)
        for i in range(n):
            mean = mean + wp.float64(wp.randf(state, -1.0, 1.0))
        mean = mean / wp.float64(n)
        state = wp.rand_init(seeds[m], salt * 7919 + 1)
        for i in range(n):
            u = wp.float64(wp.randf(state, -1.0, 1.0)) - mean
            hi = wp.float64(h[m, i]) + amp * u
            if hi < wp.float64(-1.0):
                hi = wp.float64(-1.0)
            h[m, i] = F(hi)

    return perturb
