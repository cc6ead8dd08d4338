"""The batched time stepper: a kernel factory keyed on the scene's effect set.

Equations (docs/model.md, "Equations"; radial form with r-weights, see ``geometry.py``):

    h_t + div(v h)            = div(D1 grad h)
    v_t + [v v_x]             = -gamma(t) S(h_x) - B v + (D2 div v)_x

    rhs_v = drive + friction + viscosity + advection      (each a named term below)

Discretisation (the order is 2 in dx and 2 in dt for smooth solutions):

* staggered finite volumes: h at cell centres, v at faces; the mass flux
  F_j = a_j (v_j (h_j + h_{j+1})/2 - D1(h_face) (h_{j+1} - h_j)/dx) is conservative, so
  sum_i W_i h_i changes only by round-off;
* time: an SSP Runge-Kutta scheme of ``vibsand.sim.tableau`` in Shu-Osher form, run by the
  one integrator of ``integrator.py``: Heun (SSP-RK2, ``time_order=2``, the default), forward
  Euler (``time_order=1``: first order in dt) or SSP-RK3 (``time_order=3``);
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

This module holds the scheme's pieces (``build_terms``: the per-cell and per-face funcs every
kernel form calls), the seeded initial condition and the mass-neutral perturbation; the kernel
forms are ``loop.py``, ``tiled.py`` and ``chunked.py`` around ``integrator.py``. Members never
interact, so a member of a batch computes exactly what it would compute alone. Disabled
effects are removed at code generation by ``wp.static``.
"""

import functools
from typing import Any

import warp as wp

from ..sim.params import PARAM_COLUMNS
from ..sim.terms import term_kernel
from ..vocabulary import EV_KICK, EV_STROBE, EV_TAKEOFF, IC_GIVEN, IC_OSCILLON
from .advection import hybrid_viscosity, velocity_advection
from .contact import contact_acceleration
from .diffusion import height_law, linear_height_law
from .fluidization import fluidized_viscosity
from .geometry import metric_cell_volume, metric_face_area, radial_cell_volume, radial_face_area
from .kick import kicked_velocity
from .repose import repose_friction
from .saturation import saturated_slope
from .spec import FLAG_NAMES, Flags

# columns of the per-member parameter table par[M, NPAR] (float64), derived from params.SPECS
PARAM_NAMES = PARAM_COLUMNS
NPAR = len(PARAM_NAMES)
P = {name: k for k, name in enumerate(PARAM_NAMES)}

# member status (0: running or finished well; vibsand.vocabulary.STATUS_NAMES)
ST_NONFINITE = 1
ST_NEGATIVE = 2
ST_STALLED = 3

# event and IC kinds (vibsand.vocabulary) as the kernels compare against them
EV_KICK_C, EV_TAKEOFF_C, EV_STROBE_C = wp.constant(EV_KICK), wp.constant(EV_TAKEOFF), wp.constant(EV_STROBE)
IC_OSCILLON_C, IC_GIVEN_C = wp.constant(IC_OSCILLON), wp.constant(IC_GIVEN)
_P = {k: wp.constant(v) for k, v in P.items()}
I_GAMMA, I_OMEGA, I_D1, I_D2 = _P["gamma"], _P["omega"], _P["D1"], _P["D2"]
I_B0, I_B1, I_KAPPA, I_ETA, I_VF = _P["B0"], _P["B1"], _P["kappa"], _P["eta"], _P["v_f"]
I_P1, I_P2, I_ALPHA, I_L = _P["p1"], _P["p2"], _P["alpha"], _P["length"]
I_KIND, I_AMP, I_WIDTH = _P["ic_kind"], _P["ic_amp"], _P["ic_width"]
I_DEPTH, I_CENTER, I_NOISE = _P["ic_depth"], _P["ic_center"], _P["noise"]
ST_NONFINITE_C = wp.constant(ST_NONFINITE)
ST_NEGATIVE_C = wp.constant(ST_NEGATIVE)
ST_STALLED_C = wp.constant(ST_STALLED)


# the per-cell and per-face pieces both time steppers unpack from build_terms, in this order
STEP_TERMS = ("Coefficients", "coefficients", "step_to_event", "cell_volume", "inv_cell_volume", "stress", "face",
              "outflow_fraction", "limited_flux", "nonnegative", "kicked", "stage_gamma", "observe")
@functools.cache
def build_terms(flags: Flags, dtype=wp.float32):
    """The scheme's per-cell and per-face pieces as ``wp.func``s, specialised for one effect set
    (``spec.Flags``; a False flag's term is absent from the generated code).

    unit_exponents: every member has p1 = p2 = 1 (the paper's D_i = D_i0 h), so the height
    law is built without pow(); the results are those of the general law bit for bit.
    alpha_metric: a radial layer whose members carry their own metric exponent alpha (face areas
    r^alpha, ``geometry.py``); False builds the disk's r-weights without pow(), today's bits.
    terms: names of registered velocity terms (``vibsand.sim.terms``) added to rhs_v at every face.

    Shared by every kernel form (``walk.py`` for the loop and tiled kernels, ``chunked.py``),
    called with the same arguments, so all compute the same discrete scheme.
    """
    if not isinstance(flags, Flags):
        raise TypeError("build_terms takes a spec.Flags")
    (height_diffusion, repose, fluidization, saturation, contact, advection, radial, periodic, unit_exponents,
     alpha_metric, terms) = (getattr(flags, n) for n in FLAG_NAMES)
    F = dtype
    GEO = 4.0 / 3.0 if radial else 1.0   # alpha_metric: (3 + alpha) / 3 per member (co.geo2 = 2 GEO)
    METRIC = bool(alpha_metric)
    EXTRA = tuple(term_kernel(t) for t in flags.term_defs)    # registered velocity terms, in order (as keyed)
    NEXTRA = len(EXTRA)   # the radial grad-div operator is stiffer at the axis

    @wp.func
    def cell_volume(i: int, co: Any):
        """W_i of member co (``Coefficients``)."""
        if wp.static(METRIC):
            return metric_cell_volume(i, co.dxa1, co.alpha)
        elif wp.static(radial):
            return radial_cell_volume(i, co.dx)
        else:
            return co.dx

    @wp.func
    def inv_cell_volume(i: int, co: Any):
        """1 / W_i, without a division in the planar case."""
        if wp.static(METRIC):
            return F(1.0) / metric_cell_volume(i, co.dxa1, co.alpha)
        elif wp.static(radial):
            return co.inv_dx * co.inv_dx / (F(i) + F(0.5))
        else:
            return co.inv_dx

    @wp.func
    def face_area(j: int, co: Any):
        if wp.static(METRIC):
            return metric_face_area(j, co.dxa, co.alpha)
        elif wp.static(radial):
            return radial_face_area(j, co.dx)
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

    @wp.struct
    class Coefficients:
        """Member m's grid spacing and transport coefficients in the state's precision; the
        reciprocals are taken once per member here, not once per face and stage."""
        dx: F
        inv_dx: F
        d1_0: F
        d2_0: F
        b0: F
        b1: F
        inv_kappa: F
        eta: F
        inv_vf: F
        p1: F
        p2: F
        if METRIC:   # the member's metric exponent and its powers of dx (geometry.metric_*)
            alpha: wp.float64
            dxa: F
            dxa1: F
            geo2: F

    @wp.func(inline=True)
    def coefficients(par: wp.array2d(dtype=wp.float64), m: int, n_cells: wp.float64):
        """Member m's ``Coefficients`` on a grid of n_cells cells."""
        co = Coefficients()
        co.dx = F(par[m, I_L] / n_cells)
        co.inv_dx = F(1.0) / co.dx
        co.d1_0 = F(par[m, I_D1])
        co.d2_0 = F(par[m, I_D2])
        co.b0 = F(par[m, I_B0])
        co.b1 = F(par[m, I_B1])
        co.inv_kappa = F(1.0) / F(par[m, I_KAPPA])
        co.eta = F(par[m, I_ETA])
        co.inv_vf = F(1.0) / F(par[m, I_VF])
        co.p1 = F(par[m, I_P1])
        co.p2 = F(par[m, I_P2])
        if wp.static(METRIC):
            a = par[m, I_ALPHA]
            dx64 = par[m, I_L] / n_cells
            co.alpha = a
            co.dxa = F(wp.pow(dx64, a))
            co.dxa1 = F(wp.pow(dx64, a + wp.float64(1.0)))
            co.geo2 = F(wp.float64(2.0) * ((wp.float64(3.0) + a) / wp.float64(3.0)))
        return co

    @wp.func
    def stress(h_i: F, v_left: F, v_i: F, i: int, co: Coefficients):
        """(D2 div v, D2) at cell i; div = (a_i v_i - a_{i-1} v_{i-1}) / W_i."""
        d2 = co.d2_0
        if wp.static(height_diffusion and unit_exponents):
            d2 = linear_height_law(co.d2_0, h_i)
        if wp.static(height_diffusion and not unit_exponents):
            d2 = height_law(co.d2_0, h_i, co.p2)
        if wp.static(fluidization):
            d2 = fluidized_viscosity(d2, co.eta, co.inv_vf, F(0.5) * (v_i + v_left))
        div = (face_area(i, co) * v_i - face_area(i - 1, co) * v_left) * inv_cell_volume(i, co)
        return d2 * div, d2

    @wp.func
    def face(hl: F, hr: F, vl: F, vj: F, vr: F, sig_l: F, sig_r: F, d2_l: F, d2_r: F, j: int, gam: F,
             co: Coefficients):
        """Mass flux, velocity right-hand side and stability rate at face j.

        rhs_v = viscosity + friction [+ drive] [+ advection] [+ registered terms], each a named term.
        """
        hx = (hr - hl) * co.inv_dx              # hl, hr are deviations h - 1: the difference is exact
        hf = F(1.0) + F(0.5) * (hl + hr)
        d1 = co.d1_0
        if wp.static(height_diffusion and unit_exponents):
            d1 = linear_height_law(co.d1_0, hf)
        if wp.static(height_diffusion and not unit_exponents):
            d1 = height_law(co.d1_0, hf, co.p1)
        flux = face_area(j, co) * (vj * hf - d1 * hx)
        viscosity = (sig_r - sig_l) * co.inv_dx
        b = co.b0
        if wp.static(repose):
            b = repose_friction(co.b0, co.b1, co.inv_kappa, hx)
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
            nu = hybrid_viscosity(vj, co.dx, wp.min(d2_l, d2_r))
            total = total + velocity_advection(vl, vj, vr, co.inv_dx, nu)
        if wp.static(NEXTRA > 0):
            for k in range(NEXTRA):
                total = total + wp.static(EXTRA[k])(vj, hx, hf, gam, co)
        wave = wp.abs(vj)
        if wp.static(contact):
            wave = wave + wp.sqrt(wp.max(gam * hf, F(0.0)))
        geo2 = F(2.0 * GEO)
        if wp.static(METRIC):
            geo2 = co.geo2
        rate = geo2 * (wp.max(d1, d2_r) + nu) * co.inv_dx * co.inv_dx + wave * co.inv_dx + b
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
                n: int, co: Any, thr: wp.float64, t: wp.float64):
        """Write one stroboscopic sample (observe.OBS_NAMES) and roll the history h(t-T), h(t-2T)."""
        mass = wp.float64(0.0)
        vol = wp.float64(0.0)
        hmin = wp.float64(1.0e30)
        hmax = wp.float64(-1.0e30)
        vmax = wp.float64(0.0)
        vsum = wp.float64(0.0)      # NaN-propagating, unlike max()
        for i in range(n):
            w = wp.float64(cell_volume(i, co))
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
        dx = co.dx
        length = wp.float64(dx) * wp.float64(n)
        for i in range(n):
            w = wp.float64(cell_volume(i, co))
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
        if wp.static(METRIC):    # the radius whose disk (of metric alpha) has the excited volume
            a1 = co.alpha + wp.float64(1.0)
            ext = wp.pow(a1 * ext, wp.float64(1.0) / a1)
        elif wp.static(radial):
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

    return dict(Coefficients=Coefficients, coefficients=coefficients, step_to_event=step_to_event, cell_volume=cell_volume,
                inv_cell_volume=inv_cell_volume, face_area=face_area, stress=stress, face=face,
                outflow_fraction=outflow_fraction, limited_flux=limited_flux, nonnegative=nonnegative,
                kicked=kicked, stage_gamma=stage_gamma, observe=observe, init=init)


@functools.cache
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
