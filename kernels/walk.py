"""Kernel forms in which a lane walks the cells of indexable storage (``integrator.Form``).

The same per-cell and per-face bodies serve two storages and two ways of sharing the cells:

* storage "rows": the layer and the stage buffers are rows of device arrays (one thread per
  member: the loop kernel); storage "tiles": shared-memory tiles (one block per member: the
  tiled kernel). Both are indexed ``t[i]``, so one ``wp.func`` body reads either.
* one_lane: one lane walks all N cells in loops with compile-time bounds, the boundary cells
  (whose neighbours wrap or are absent) peeled off, so a CPU compiler vectorises the loops
  across cells; the face rates go to a buffer and are reduced after the loop. Otherwise
  (the CUDA tiled kernel) the lane owns cells lane, lane + B, ... of a block of B lanes, and
  the block synchronises after each phase.
"""
from __future__ import annotations

from typing import Any

import warp as wp

from .integrator import Form, stage_mix
from .spec import Flags
from .step import STEP_TERMS, build_terms


def build_walk_form(*, flags: Flags, dtype, n_cells: int, storage: str, one_lane: bool,
                    phase_barriers: bool = True) -> Form:
    """The rows or tiles form for one effect set, precision and grid size N.

    phase_barriers (block form only): each thread writes its cells of a shared tile without
    a barrier and the block synchronises once per phase; False puts a barrier after every
    element write (``tile_scatter_masked``). A phase only writes cells its thread owns and
    reads neighbours written in an earlier phase, so the two give the same results.
    """
    if storage not in ("rows", "tiles"):
        raise ValueError("storage must be 'rows' or 'tiles'")
    if storage == "rows" and not one_lane:
        raise ValueError("the rows form is walked by one lane")
    terms = build_terms(flags, dtype)
    (_, _, _, cell_volume, inv_cell_volume, stress, face, outflow_fraction, limited_flux,
     nonnegative, kicked, stage_gamma, _) = (terms[k] for k in STEP_TERMS)
    F = dtype
    periodic = flags.periodic
    NCELLS = int(n_cells)
    LAST = NCELLS - 1     # closure constants: Warp emits a counted loop only for range() over plain names
    NF = NCELLS if periodic else NCELLS - 1          # faces that move (a wall face stays at v = 0)
    ONE_LANE = bool(one_lane)
    ROWS = storage == "rows"
    PHASE = bool(phase_barriers)
    if ONE_LANE and NCELLS < 2:
        raise ValueError("the one-lane form needs at least 2 cells")

    @wp.func(inline=True)
    def lanes():
        if wp.static(ONE_LANE):
            return 1
        else:
            return wp.block_dim()

    @wp.func
    def put(t: Any, i: int, x: Any):
        """t[i] = x by the owning thread; with element barriers the block also synchronises."""
        if wp.static(ONE_LANE or PHASE):
            t[i] = x
        else:
            wp.tile_scatter_masked(t, i, x, True)

    @wp.func
    def barrier(t: Any):
        """End of a phase of the block form: every write to shared tiles so far is visible to the whole block."""
        if wp.static(PHASE and not ONE_LANE):
            wp.tile_scatter_masked(t, 0, t[0], False)   # writes nothing; only the block barrier

    @wp.func
    def left_of(t: Any, i: int):
        """t[i - 1]: the left neighbour of cell/face i, wrapped if periodic, 0 at a wall/axis."""
        x = F(0.0)
        if i > 0:
            x = t[i - 1]
        else:
            if wp.static(periodic):
                x = t[NCELLS - 1]
        return x

    @wp.func
    def right_of(i: int):
        """i + 1, wrapped to 0 past the last cell (a wall's last face carries nothing anyway)."""
        if i == LAST:
            return 0
        return i + 1

    # the body of each phase at one cell or face, given the neighbour the two walks find differently
    @wp.func
    def stress_at(h1: Any, v1: Any, sig: Any, d2: Any, i: int, v_left: Any, co: Any):
        """Cell i's stress D2 div v and D2 into sig, d2."""
        s, d = stress(F(1.0) + h1[i], v_left, v1[i], i, co)
        put(sig, i, s)
        put(d2, i, d)

    @wp.func
    def face_at(h1: Any, v1: Any, sig: Any, d2: Any, j: int, jr: int, v_left: Any, gam: Any, co: Any):
        """(mass flux, velocity right-hand side, stability rate) at face j; jr: the cell right of j."""
        fj, total, r = face(h1[j], h1[jr], v_left, v1[j], v1[jr], sig[j], sig[jr], d2[j], d2[jr], j, gam, co)
        return fj, total, r

    @wp.func
    def update_at(h1: Any, v1: Any, f: Any, rv: Any, th: Any, i: int, ir: int, g_left: Any, dt: Any, co: Any):
        """Forward-Euler update of cell i and face i in place, given the limited flux g_left on its left."""
        g = limited_flux(f[i], th[i], th[ir])
        put(h1, i, nonnegative(h1[i] - dt * (g - g_left) * inv_cell_volume(i, co)))
        put(v1, i, v1[i] + dt * rv[i])

    @wp.func(inline=True)
    def faces(hs: Any, vs: Any, h1: Any, v1: Any, f: Any, rv: Any, th: Any, sig: Any, d2: Any, r: Any,
              lane: int, bd: int, gamma_p: wp.float64, omega: wp.float64, ts: wp.float64, in_contact: int, co: Any):
        """Cell stresses (into sig, d2), face fluxes f and velocity right-hand sides rv of the stage
        state h1, v1; returns the lane's largest stability rate."""
        gam = stage_gamma(gamma_p, omega, ts, in_contact)
        rate = F(0.0)
        if wp.static(ONE_LANE):
            stress_at(h1, v1, sig, d2, 0, left_of(v1, 0), co)
            for i in range(1, NCELLS):
                stress_at(h1, v1, sig, d2, i, v1[i - 1], co)
            # the rates go to a buffer and are reduced after the loop, so the loop vectorises
            f0, t0, r0 = face_at(h1, v1, sig, d2, 0, 1, left_of(v1, 0), gam, co)
            f[0] = f0
            rv[0] = t0
            r[0] = r0
            for j in range(1, LAST):
                fj, tj, rj = face_at(h1, v1, sig, d2, j, j + 1, v1[j - 1], gam, co)
                f[j] = fj
                rv[j] = tj
                r[j] = rj
            fl = F(0.0)     # the last face: a wall stays at v = 0, a periodic one wraps
            tl = F(0.0)
            if wp.static(periodic):
                fl, tl, rl = face_at(h1, v1, sig, d2, LAST, 0, v1[LAST - 1], gam, co)
                r[LAST] = rl
            f[LAST] = fl
            rv[LAST] = tl
            for j in range(NF):
                rate = wp.max(rate, r[j])
        else:
            cpt = NCELLS // bd
            for c in range(cpt):
                i = lane + c * bd
                stress_at(h1, v1, sig, d2, i, left_of(v1, i), co)
            barrier(th)
            for c in range(cpt):
                j = lane + c * bd
                jr = right_of(j)
                fj = F(0.0)
                total = F(0.0)
                if j < NF:
                    rj = F(0.0)
                    fj, total, rj = face_at(h1, v1, sig, d2, j, jr, left_of(v1, j), gam, co)
                    rate = wp.max(rate, rj)
                put(f, j, fj)      # every lane, so element barriers stay collective
                put(rv, j, total)
            barrier(th)
        return rate

    @wp.func(inline=True)
    def update(hs: Any, vs: Any, h1: Any, v1: Any, f: Any, rv: Any, th: Any, sig: Any, d2: Any, r: Any,
               lane: int, bd: int, dt: Any, co: Any):
        """The positivity limiter's fractions th, then the forward-Euler update of h1, v1 in place."""
        if wp.static(ONE_LANE):
            th[0] = outflow_fraction(f[0], left_of(f, 0), h1[0], cell_volume(0, co), dt)
            for i in range(1, NCELLS):
                th[i] = outflow_fraction(f[i], f[i - 1], h1[i], cell_volume(i, co), dt)
            g_first = F(0.0)
            if wp.static(periodic):
                g_first = limited_flux(f[LAST], th[LAST], th[0])
            update_at(h1, v1, f, rv, th, 0, 1, g_first, dt, co)
            for i in range(1, LAST):
                update_at(h1, v1, f, rv, th, i, i + 1, limited_flux(f[i - 1], th[i - 1], th[i]), dt, co)
            update_at(h1, v1, f, rv, th, LAST, 0, limited_flux(f[LAST - 1], th[LAST - 1], th[LAST]), dt, co)
        else:
            cpt = NCELLS // bd
            for c in range(cpt):
                i = lane + c * bd
                put(th, i, outflow_fraction(f[i], left_of(f, i), h1[i], cell_volume(i, co), dt))
            barrier(th)
            for c in range(cpt):
                i = lane + c * bd
                ir = right_of(i)
                g_left = F(0.0)
                if i > 0:
                    g_left = limited_flux(f[i - 1], th[i - 1], th[i])
                else:
                    if wp.static(periodic):
                        g_left = limited_flux(f[NCELLS - 1], th[NCELLS - 1], th[0])
                update_at(h1, v1, f, rv, th, i, ir, g_left, dt, co)
            barrier(th)

    def blend(a: float, commit: bool):
        """The func u_s <- a u^n + (1 - a) u_s at every cell (and u^n <- u_s if commit), or None."""
        mix, tag = stage_mix(F, a, commit)
        if mix is None:
            return None
        COMMIT = bool(commit)

        def blend_at(hs: Any, vs: Any, h1: Any, v1: Any, i: int):
            hn = mix(hs[i], h1[i])
            vn = mix(vs[i], v1[i])
            if wp.static(COMMIT):
                put(hs, i, hn)
                put(vs, i, vn)
            put(h1, i, hn)
            put(v1, i, vn)

        at = wp.func(blend_at, name=f"blend_at_{tag}")

        def blend_cells(hs: Any, vs: Any, h1: Any, v1: Any, lane: int, bd: int):
            if wp.static(ONE_LANE):
                for i in range(NCELLS):
                    at(hs, vs, h1, v1, i)
            else:
                for c in range(NCELLS // bd):
                    at(hs, vs, h1, v1, lane + c * bd)
                barrier(h1)

        return wp.func(inline=True, name=f"blend_cells_{tag}")(blend_cells)

    @wp.func
    def kick_at(hs: Any, vs: Any, v1: Any, j: int, v0: Any, co: Any):
        vn = vs[j]
        if j < NF:
            vn = kicked(vs[j], hs[j], hs[right_of(j)], co.dx, v0)
        put(vs, j, vn)
        put(v1, j, vn)

    @wp.func(inline=True)
    def kick(hs: Any, vs: Any, h1: Any, v1: Any, sc: Any, lane: int, bd: int, v0: Any, co: Any):
        """The impact v -> v - v0 S(h_x) at every moving face, in the state and the stage state."""
        if wp.static(ONE_LANE):
            for j in range(NCELLS):
                kick_at(hs, vs, v1, j, v0, co)
        else:
            for c in range(NCELLS // bd):
                kick_at(hs, vs, v1, lane + c * bd, v0, co)
            barrier(h1)

    @wp.func(inline=True)
    def block_max(x: Any):
        if wp.static(ONE_LANE):
            return x
        else:
            return wp.tile_extract(wp.tile_max(wp.tile(x)), 0)

    @wp.func(inline=True)
    def save(h: Any, v: Any, m: int, lane: int, bd: int, hs: Any, vs: Any):
        """The state to device memory (rows: it is there already)."""
        if wp.static(not ROWS):
            wp.tile_store(h[m], hs)
            wp.tile_store(v[m], vs)

    @wp.func
    def snapshot_at(snap_h: Any, snap_v: Any, m: int, snap: int, i: int, hs: Any, vs: Any):
        snap_h[m, snap, i] = F(wp.float64(hs[i]) + wp.float64(1.0))
        snap_v[m, snap, i] = vs[i]

    @wp.func(inline=True)
    def snapshot(snap_h: Any, snap_v: Any, m: int, lane: int, bd: int, snap: int, hs: Any, vs: Any):
        if wp.static(ONE_LANE):
            for i in range(NCELLS):
                snapshot_at(snap_h, snap_v, m, snap, i, hs, vs)
        else:
            for c in range(NCELLS // bd):
                snapshot_at(snap_h, snap_v, m, snap, lane + c * bd, hs, vs)

    @wp.func(inline=True)
    def sync(lane: int):
        if wp.static(not ONE_LANE):
            wp.tile_sum(wp.tile(lane))

    return Form(storage=storage, n_cells=NCELLS, lanes=lanes, faces=faces, update=update, blend=blend, kick=kick,
                block_max=block_max, save=save, snapshot=snapshot, sync=sync,
                tile_cells=NCELLS if ONE_LANE else 1)
