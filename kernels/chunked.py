"""Chunked block-per-member kernel: the scheme of ``step.py`` with each layer held in registers.

One thread block advances one member for a whole launch window, as in ``tiled.py``, but each
lane owns K contiguous cells (cells lane*K ... lane*K + K - 1, and the faces on their right)
and keeps their h, v and stage values in registers: the loops over a lane's K cells have
compile-time bounds and are unrolled, so every index is a constant. A block has B = N / K
lanes (B = 32 at N = 512, K = 16: one warp per member). Only the values at the edges of a
lane's chunk cross lanes, through small shared tiles of B entries: two exchanges per stage
(the stage's h, v at the chunk edges; then the face fluxes at the edges) and the block-wide
maximum for the time step, instead of a block barrier after every phase over shared tiles
of N values. A lane recomputes the one stress and the one limiter fraction it needs from
each neighbour's edge instead of waiting for it.

The per-cell and per-face arithmetic is the same ``wp.func``s as the loop and tiled kernels
(``step.build_terms``), called with the same arguments, so with the same compiler the results
are theirs bit for bit (tested on the CPU with cooperative blocks, Warp's
``config.enable_cpu_blocks``); the time step's maximum is exact in any order.

Shared memory per block: 8 tiles of B values (a few hundred bytes), so the number of members
resident on a multiprocessor is set by the registers per lane alone: about 7K values per lane
(h, v, the stage's h, v, the fluxes, the velocity right-hand sides, the limiter fractions).
"""
import functools
from typing import Any

import warp as wp

from .integrator import Form, build_advance, stage_mix
from .spec import Flags, KernelSpec
from .step import STEP_TERMS, build_terms

MAX_LANES = 1024      # threads per block (CUDA's limit, and Warp's for cooperative CPU blocks)


def chunk_lanes(n_cells: int, cells_per_lane: int) -> int:
    """Lanes (threads per block) of the chunked kernel for N cells, K per lane; ValueError if K does not
    split the grid (K >= 2, N % K == 0, N / K <= MAX_LANES)."""
    k = int(cells_per_lane)
    if k < 2 or n_cells % k != 0 or n_cells // k > MAX_LANES:
        raise ValueError(f"must be >= 2, divide grid.cells = {n_cells} and leave at most {MAX_LANES} lanes (N / K)")
    return n_cells // k


@functools.cache
def build_chunked_kernel(spec: KernelSpec):
    """The chunked ``advance`` kernel for one ``KernelSpec``: its effect set, precision, grid size N, time
    scheme and K = ``cells_per_lane`` (>= 2; the tiled form's options are not read).

    Launch with ``wp.launch_tiled(kernel, dim=[M], block_dim=N // K, ...)`` and the arguments of
    ``tiled.build_tiled_kernel``'s kernel. On the CPU it needs ``wp.config.enable_cpu_blocks``
    (a block of one lane would advance only the first chunk), so the CPU's production kernel is
    the tiled kernel's one-lane form; this one runs there only to be tested.
    fast_math and max_registers as for the tiled kernel (CUDA build only).
    """
    form = build_chunk_form(flags=spec.flags, dtype=spec.dtype, n_cells=spec.n_cells, cells_per_lane=spec.cells_per_lane)
    options = {"fast_math": spec.fast_math, "max_unroll": max(16, spec.cells_per_lane)}
    return build_advance(form, flags=spec.flags, dtype=spec.dtype, time_order=spec.time_order, module_options=options,
                         max_registers=spec.max_registers, name="advance_chunked", grid_stride=False)


def build_chunk_form(*, flags: Flags, dtype, n_cells: int, cells_per_lane: int) -> Form:
    """The chunks form (``integrator.Form``): lane l keeps cells l K ... l K + K - 1 in registers."""
    terms = build_terms(flags, dtype)
    (_, _, _, cell_volume, inv_cell_volume, stress, face, outflow_fraction, limited_flux,
     nonnegative, kicked, stage_gamma, _) = (terms[k] for k in STEP_TERMS)
    F = dtype
    Co = terms["Coefficients"]
    periodic = flags.periodic
    NCELLS = int(n_cells)
    K = int(cells_per_lane)
    B = chunk_lanes(NCELLS, K)
    KM1 = K - 1          # closure constants: Warp unrolls range() over plain names only
    KM2 = K - 2
    LASTL = B - 1
    VecK = wp.types.vector(length=K, dtype=F)
    Edge1 = wp.types.vector(length=5, dtype=F)    # exchange 1: h, v at a chunk's first cell/face, v, h at its last; gamma
    Edge2 = wp.types.vector(length=3, dtype=F)    # exchange 2: the fluxes at a chunk's first, last, last-but-one face

    @wp.func(inline=True)
    def lanes():
        return B

    @wp.func(inline=True)
    def left_lane(lane: int):
        if lane == 0:
            return LASTL
        return lane - 1

    @wp.func(inline=True)
    def right_lane(lane: int):
        if lane == LASTL:
            return 0
        return lane + 1

    @wp.func(inline=True)
    def wall_left(lane: int):
        """A wall closes the layer: no face left of cell 0."""
        if wp.static(periodic):
            return False
        else:
            return lane == 0

    @wp.func(inline=True)
    def wall_right(lane: int):
        """A wall closes the layer: face N-1 stays at v = 0."""
        if wp.static(periodic):
            return False
        else:
            return lane == LASTL

    @wp.func(inline=True)
    def load(h: wp.array2d(dtype=F), v: wp.array2d(dtype=F), m: int, lane: int, hs: wp.ref[VecK], vs: wp.ref[VecK]):
        """This lane's cells of the state from device memory."""
        c0 = lane * K
        for k in range(K):
            hs[k] = h[m, c0 + k]
            vs[k] = v[m, c0 + k]

    @wp.func(inline=True)
    def begin(hs: VecK, vs: VecK, h1: wp.ref[VecK], v1: wp.ref[VecK]):
        """The stage starts from the state (set here, so it is not live between steps)."""
        for k in range(K):
            h1[k] = hs[k]
            v1[k] = vs[k]

    @wp.func(inline=True)
    def faces(hs: VecK, vs: VecK, h1: VecK, v1: VecK, f: wp.ref[VecK], rv: wp.ref[VecK], th: VecK,
              x1: wp.tile[Edge1, B], x2: wp.tile[Edge2, B], xk: wp.tile[F, B], lane: int, bd: int, gamma_p: wp.float64, omega: wp.float64,
              ts: wp.float64, in_contact: int, co: Co):
        """Exchange 1 (the stage's values at the chunk edges), then this chunk's stresses (sliding:
        cell k and k + 1 for face k) and faces; returns the lane's largest stability rate."""
        c0 = lane * K
        # the drive (a float64 sin) by the block's first warp only; lane 0's reaches all lanes in exchange 1
        gam = F(0.0)
        if lane < 32:
            gam = stage_gamma(gamma_p, omega, ts, in_contact)
        x1[lane] = Edge1(h1[0], v1[0], v1[KM1], h1[KM1], gam)
        e_r = x1[right_lane(lane)]
        e_l = x1[left_lane(lane)]
        gam = x1[0][4]
        h_r = e_r[0]              # cell c0 + K
        v_r = e_r[1]              # face c0 + K
        v_l = e_l[2]              # face c0 - 1
        if wall_left(lane):
            v_l = F(0.0)
        s_a, d_a = stress(F(1.0) + h1[0], v_l, v1[0], c0, co)
        rate = F(0.0)
        v_prev = v_l
        for k in range(KM1):
            s_b, d_b = stress(F(1.0) + h1[k + 1], v1[k], v1[k + 1], c0 + k + 1, co)
            fk, tk, rk = face(h1[k], h1[k + 1], v_prev, v1[k], v1[k + 1], s_a, s_b, d_a, d_b, c0 + k, gam, co)
            f[k] = fk
            rv[k] = tk
            rate = wp.max(rate, rk)
            v_prev = v1[k]
            s_a = s_b
            d_a = d_b
        # the last face: its right cell is the next chunk's first (wrapped if periodic)
        s_b, d_b = stress(F(1.0) + h_r, v1[KM1], v_r, (c0 + K) % NCELLS, co)
        fk, tk, rk = face(h1[KM1], h_r, v_prev, v1[KM1], v_r, s_a, s_b, d_a, d_b, c0 + KM1, gam, co)
        if wall_right(lane):
            fk = F(0.0)
            tk = F(0.0)
        else:
            rate = wp.max(rate, rk)
        f[KM1] = fk
        rv[KM1] = tk
        return rate

    @wp.func(inline=True)
    def update(hs: VecK, vs: VecK, h1: wp.ref[VecK], v1: wp.ref[VecK], f: VecK, rv: VecK, th: wp.ref[VecK],
               x1: wp.tile[Edge1, B], x2: wp.tile[Edge2, B], xk: wp.tile[F, B], lane: int, bd: int, dt: F, co: Co):
        """Exchange 2 (the fluxes at the chunk edges), the limiter of this chunk's cells and of the
        neighbours' edge cells (recomputed, not waited for), then the forward-Euler update."""
        c0 = lane * K
        lft = left_lane(lane)
        rgt = right_lane(lane)
        h_r = x1[rgt][0]          # the neighbours' edge cells from exchange 1 (read before exchange 2)
        h_l = x1[lft][3]
        x2[lane] = Edge2(f[0], f[KM1], f[KM2])
        f_r = x2[rgt][0]          # face c0 + K
        f_l = x2[lft][1]          # face c0 - 1
        f_ll = x2[lft][2]         # face c0 - 2
        wl = wall_left(lane)
        if wl:
            f_l = F(0.0)
        th[0] = outflow_fraction(f[0], f_l, h1[0], cell_volume(c0, co), dt)
        for k in range(1, K):
            th[k] = outflow_fraction(f[k], f[k - 1], h1[k], cell_volume(c0 + k, co), dt)
        th_r = outflow_fraction(f_r, f[KM1], h_r, cell_volume((c0 + K) % NCELLS, co), dt)
        g_l = F(0.0)
        if not wl:
            th_l = outflow_fraction(f_l, f_ll, h_l, cell_volume((c0 + NCELLS - 1) % NCELLS, co), dt)
            g_l = limited_flux(f_l, th_l, th[0])
        for k in range(KM1):
            g = limited_flux(f[k], th[k], th[k + 1])
            h1[k] = nonnegative(h1[k] - dt * (g - g_l) * inv_cell_volume(c0 + k, co))
            v1[k] = v1[k] + dt * rv[k]
            g_l = g
        g = limited_flux(f[KM1], th[KM1], th_r)
        h1[KM1] = nonnegative(h1[KM1] - dt * (g - g_l) * inv_cell_volume(c0 + KM1, co))
        v1[KM1] = v1[KM1] + dt * rv[KM1]

    def blend(a: float, commit: bool):
        """The func u_s <- a u^n + (1 - a) u_s over this lane's cells (and u^n <- u_s if commit), or None."""
        mix, tag = stage_mix(F, a, commit)
        if mix is None:
            return None
        COMMIT = bool(commit)

        def blend_lane(hs: wp.ref[VecK], vs: wp.ref[VecK], h1: wp.ref[VecK], v1: wp.ref[VecK], lane: int, bd: int):
            for k in range(K):
                hn = mix(hs[k], h1[k])
                vn = mix(vs[k], v1[k])
                if wp.static(COMMIT):
                    hs[k] = hn
                    vs[k] = vn
                h1[k] = hn
                v1[k] = vn

        return wp.func(inline=True, name=f"blend_lane_{tag}")(blend_lane)

    @wp.func(inline=True)
    def kick(hs: VecK, vs: wp.ref[VecK], h1: VecK, v1: VecK, xk: wp.tile[F, B], lane: int, bd: int, v0: F, co: Co):
        """The impact at this chunk's faces; the last needs h at the next chunk's first cell."""
        xk[lane] = hs[0]
        h_rk = xk[right_lane(lane)]
        for k in range(KM1):
            vs[k] = kicked(vs[k], hs[k], hs[k + 1], co.dx, v0)
        if not wall_right(lane):
            vs[KM1] = kicked(vs[KM1], hs[KM1], h_rk, co.dx, v0)

    @wp.func(inline=True)
    def block_max(x: Any):
        return wp.tile_extract(wp.tile_max(wp.tile(x)), 0)

    @wp.func(inline=True)
    def save(h: wp.array2d(dtype=F), v: wp.array2d(dtype=F), m: int, lane: int, bd: int, hs: VecK, vs: VecK):
        """This lane's cells of the state to device memory."""
        c0 = lane * K
        for k in range(K):
            h[m, c0 + k] = hs[k]
            v[m, c0 + k] = vs[k]

    @wp.func(inline=True)
    def snapshot(snap_h: wp.array3d(dtype=F), snap_v: wp.array3d(dtype=F), m: int, lane: int, bd: int, snap: int,
                 hs: VecK, vs: VecK):
        c0 = lane * K
        for k in range(K):
            snap_h[m, snap, c0 + k] = F(wp.float64(hs[k]) + wp.float64(1.0))
            snap_v[m, snap, c0 + k] = vs[k]

    @wp.func(inline=True)
    def sync(lane: int):
        wp.tile_sum(wp.tile(lane))

    @wp.func(inline=True)
    def reload(h: wp.array2d(dtype=F), v: wp.array2d(dtype=F), m: int, lane: int, hs: wp.ref[VecK], vs: wp.ref[VecK]):
        """The state just stored, back: it is then not live across the serial observe."""
        load(h, v, m, lane, hs, vs)

    return Form(storage="chunks", n_cells=NCELLS, lanes=lanes, faces=faces, update=update, blend=blend, kick=kick,
                block_max=block_max, save=save, snapshot=snapshot, sync=sync, begin=begin, reload=reload, load=load,
                chunk_types=(VecK, Edge1, Edge2, B))
