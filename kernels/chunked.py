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
import warp as wp

from .step import (
    EV_KICK_C, EV_STROBE_C, EV_TAKEOFF_C, I_GAMMA, I_L, I_OMEGA,
    ST_STALLED_C, STEP_TERMS, build_terms, effect_flags,
)



MAX_LANES = 1024      # threads per block (CUDA's limit, and Warp's for cooperative CPU blocks)


def chunk_lanes(n_cells: int, cells_per_lane: int) -> int:
    """Lanes (threads per block) of the chunked kernel for N cells, K per lane; ValueError if K does not
    split the grid (K >= 2, N % K == 0, N / K <= MAX_LANES)."""
    k = int(cells_per_lane)
    if k < 2 or n_cells % k != 0 or n_cells // k > MAX_LANES:
        raise ValueError(f"must be >= 2, divide grid.cells = {n_cells} and leave at most {MAX_LANES} lanes (N / K)")
    return n_cells // k


@functools.lru_cache(maxsize=None)
def build_chunked_kernel(*, height_diffusion: bool, repose: bool, fluidization: bool, saturation: bool,
                         contact: bool, advection: bool, radial: bool, periodic: bool, unit_exponents: bool = False,
                         dtype=wp.float32, n_cells: int = 512, cells_per_lane: int = 16, time_order: int = 2,
                         fast_math: bool = False, max_registers: int = 0):
    """The chunked ``advance`` kernel for one effect set, precision, grid size N and K = cells_per_lane.

    Launch with ``wp.launch_tiled(kernel, dim=[M], block_dim=N // K, ...)`` and the arguments of
    ``tiled.build_tiled_kernel``'s kernel. On the CPU it needs ``wp.config.enable_cpu_blocks``
    (a block of one lane would advance only the first chunk), so the CPU's production kernel is
    the tiled kernel's one-lane form; this one runs there only to be tested.
    fast_math and max_registers as for the tiled kernel (CUDA build only).
    """
    terms = build_terms(**effect_flags(locals()), dtype=dtype)
    F = dtype
    NCELLS = int(n_cells)
    NCELLS_F = float(n_cells)
    K = int(cells_per_lane)
    B = chunk_lanes(NCELLS, K)
    KM1 = K - 1          # closure constants: Warp unrolls range() over plain names only
    KM2 = K - 2
    LASTL = B - 1
    ORDER = int(time_order)
    if ORDER not in (1, 2):
        raise ValueError("time_order must be 1 or 2")
    VecK = wp.types.vector(length=K, dtype=F)
    Edge1 = wp.types.vector(length=5, dtype=F)    # exchange 1: h, v at a chunk's first cell/face, v, h at its last; gamma
    Edge2 = wp.types.vector(length=3, dtype=F)    # exchange 2: the fluxes at a chunk's first, last, last-but-one face
    (coefficients, step_to_event, cell_volume, inv_cell_volume, stress, face, outflow_fraction, limited_flux,
     nonnegative, kicked, stage_gamma, observe) = (terms[k] for k in STEP_TERMS)
    options = {"fast_math": bool(fast_math), "max_unroll": max(16, K)}

    @wp.func
    def left_lane(lane: int):
        if lane == 0:
            return LASTL
        return lane - 1

    @wp.func
    def right_lane(lane: int):
        if lane == LASTL:
            return 0
        return lane + 1

    @wp.func
    def store_chunk(h: wp.array2d(dtype=F), v: wp.array2d(dtype=F), m: int, c0: int, hs: VecK, vs: VecK):
        """This lane's cells of the state to device memory."""
        for k in range(K):
            h[m, c0 + k] = hs[k]
            v[m, c0 + k] = vs[k]

    @wp.func
    def freeze(status: wp.array(dtype=wp.int32), t_state: wp.array(dtype=wp.float64), steps: wp.array(dtype=wp.int32),
               m: int, lane: int, code: int, t: wp.float64, count: int):
        """Member m stops with status `code` at time t after `count` steps (lane 0 writes it)."""
        if lane == 0:
            status[m] = code
            t_state[m] = t
            steps[m] = count

    def advance_chunked(
        h: wp.array2d(dtype=F), v: wp.array2d(dtype=F),
        hp1: wp.array2d(dtype=F), hp2: wp.array2d(dtype=F),
        par: wp.array2d(dtype=wp.float64),
        t_state: wp.array(dtype=wp.float64), contact_state: wp.array(dtype=wp.int32),
        status: wp.array(dtype=wp.int32), steps: wp.array(dtype=wp.int32),
        ev_t: wp.array2d(dtype=wp.float64), ev_kind: wp.array2d(dtype=wp.int32),
        ev_val: wp.array2d(dtype=wp.float64), ev_slot: wp.array2d(dtype=wp.int32),
        n_ev: wp.array(dtype=wp.int32),
        obs: wp.array3d(dtype=wp.float64), snap_h: wp.array3d(dtype=F), snap_v: wp.array3d(dtype=F),
        safety: wp.float64, thr: wp.float64, floor_frac: wp.float64,
    ):
        m, lane = wp.tid()
        if status[m] != 0:
            if lane == 0:
                steps[m] = 0
            return
        c0 = lane * K                 # this lane's first cell
        c_next = (c0 + K) % NCELLS    # the next chunk's first cell and the previous chunk's last (wrapped)
        c_prev = (c0 + NCELLS - 1) % NCELLS
        lft = left_lane(lane)
        rgt = right_lane(lane)
        # a wall closes the layer: no face left of cell 0, and face N-1 stays at v = 0
        wall_left = False
        wall_right = False
        if wp.static(not periodic):
            wall_left = lane == 0
            wall_right = lane == LASTL
        gamma_p = par[m, I_GAMMA]
        omega = par[m, I_OMEGA]
        dx = F(par[m, I_L] / wp.float64(NCELLS_F))
        inv_dx = F(1.0) / dx
        d1_0, d2_0, b0, b1, inv_kappa, eta, inv_vf, p1, p2 = coefficients(par, m)
        hs = VecK()      # the state at the step's start
        vs = VecK()
        for k in range(K):
            hs[k] = h[m, c0 + k]
            vs[k] = v[m, c0 + k]
        f = VecK()       # face fluxes, velocity right-hand sides, limiter fractions
        rv = VecK()
        th = VecK()
        # one entry per lane; writing a shared tile's element synchronises the block (Warp's
        # tile_element_assign), so each exchange is one write of a vector and that one barrier
        x1 = wp.tile_zeros(shape=B, dtype=Edge1, storage="shared")
        x2 = wp.tile_zeros(shape=B, dtype=Edge2, storage="shared")
        xk = wp.tile_zeros(shape=B, dtype=F, storage="shared")     # h at each chunk's first cell, for the kick
        dt_floor = floor_frac * wp.float64(6.283185307179586) / omega
        t = t_state[m]
        in_contact = contact_state[m]
        count = int(0)
        for e in range(n_ev[m]):
            te = ev_t[m, e]
            while t < te:
                remaining = te - t
                h1 = hs      # the stage starts from the state (set here, so it is not live between steps)
                v1 = vs
                dt64 = wp.float64(0.0)
                dt = F(0.0)
                for stage in range(ORDER):
                    ts = t
                    if stage == 1:
                        ts = t + dt64
                    # the drive (a float64 sin) by the block's first warp only; lane 0's reaches all lanes
                    # through exchange 1
                    gam = F(0.0)
                    if lane < 32:
                        gam = stage_gamma(gamma_p, omega, ts, in_contact)
                    # exchange 1: the stage's values at the chunk edges
                    x1[lane] = Edge1(h1[0], v1[0], v1[KM1], h1[KM1], gam)
                    e_r = x1[rgt]
                    e_l = x1[lft]
                    gam = x1[0][4]
                    h_r = e_r[0]              # cell c0 + K
                    v_r = e_r[1]              # face c0 + K
                    v_l = e_l[2]              # face c0 - 1
                    h_l = e_l[3]              # cell c0 - 1
                    if wall_left:
                        v_l = F(0.0)
                    # stresses (sliding: cell k and k + 1 for face k) and faces
                    s_a, d_a = stress(F(1.0) + h1[0], v_l, v1[0], c0, dx, inv_dx, d2_0, p2, eta, inv_vf)
                    rate = F(0.0)
                    v_prev = v_l
                    for k in range(KM1):
                        s_b, d_b = stress(F(1.0) + h1[k + 1], v1[k], v1[k + 1], c0 + k + 1, dx, inv_dx, d2_0, p2,
                                          eta, inv_vf)
                        fk, tk, rk = face(h1[k], h1[k + 1], v_prev, v1[k], v1[k + 1], s_a, s_b, d_a, d_b, c0 + k,
                                          dx, inv_dx, gam, d1_0, p1, b0, b1, inv_kappa)
                        f[k] = fk
                        rv[k] = tk
                        rate = wp.max(rate, rk)
                        v_prev = v1[k]
                        s_a = s_b
                        d_a = d_b
                    # the last face: its right cell is the next chunk's first (wrapped if periodic)
                    s_b, d_b = stress(F(1.0) + h_r, v1[KM1], v_r, c_next, dx, inv_dx, d2_0, p2, eta,
                                      inv_vf)
                    fk, tk, rk = face(h1[KM1], h_r, v_prev, v1[KM1], v_r, s_a, s_b, d_a, d_b, c0 + KM1,
                                      dx, inv_dx, gam, d1_0, p1, b0, b1, inv_kappa)
                    if wall_right:
                        fk = F(0.0)
                        tk = F(0.0)
                    else:
                        rate = wp.max(rate, rk)
                    f[KM1] = fk
                    rv[KM1] = tk
                    if stage == 0:
                        rmax = wp.tile_extract(wp.tile_max(wp.tile(rate)), 0)
                        dt64 = safety / wp.float64(rmax)
                        if not (dt64 > dt_floor):
                            if remaining > dt_floor:
                                store_chunk(h, v, m, c0, hs, vs)
                                freeze(status, t_state, steps, m, lane, ST_STALLED_C, t, count)
                                return
                        dt64 = step_to_event(dt64, remaining)
                        dt = F(dt64)
                    # exchange 2: the fluxes at the chunk edges
                    x2[lane] = Edge2(f[0], f[KM1], f[KM2])
                    f_r = x2[rgt][0]          # face c0 + K
                    f_l = x2[lft][1]          # face c0 - 1
                    f_ll = x2[lft][2]         # face c0 - 2
                    if wall_left:
                        f_l = F(0.0)
                    # positivity limiter: this chunk's cells, and the neighbours' edge cells
                    th[0] = outflow_fraction(f[0], f_l, h1[0], cell_volume(c0, dx), dt)
                    for k in range(1, K):
                        th[k] = outflow_fraction(f[k], f[k - 1], h1[k], cell_volume(c0 + k, dx), dt)
                    th_r = outflow_fraction(f_r, f[KM1], h_r, cell_volume(c_next, dx), dt)
                    g_l = F(0.0)
                    if not wall_left:
                        th_l = outflow_fraction(f_l, f_ll, h_l, cell_volume(c_prev, dx), dt)
                        g_l = limited_flux(f_l, th_l, th[0])
                    # forward-Euler update of the stage
                    for k in range(KM1):
                        g = limited_flux(f[k], th[k], th[k + 1])
                        h1[k] = nonnegative(h1[k] - dt * (g - g_l) * inv_cell_volume(c0 + k, inv_dx))
                        v1[k] = v1[k] + dt * rv[k]
                        g_l = g
                    g = limited_flux(f[KM1], th[KM1], th_r)
                    h1[KM1] = nonnegative(h1[KM1] - dt * (g - g_l) * inv_cell_volume(c0 + KM1, inv_dx))
                    v1[KM1] = v1[KM1] + dt * rv[KM1]
                # Heun average (forward Euler: take the stage); the stage restarts from the new state
                for k in range(K):
                    if wp.static(ORDER == 2):
                        hs[k] = F(0.5) * (hs[k] + h1[k])
                        vs[k] = F(0.5) * (vs[k] + v1[k])
                    else:
                        hs[k] = h1[k]
                        vs[k] = v1[k]
                if dt64 == remaining:
                    t = te
                else:
                    t = t + dt64
                count = count + 1
            kind = ev_kind[m, e]
            if kind == EV_KICK_C:
                v0 = F(ev_val[m, e])
                xk[lane] = hs[0]
                h_rk = xk[rgt]
                for k in range(KM1):
                    vs[k] = kicked(vs[k], hs[k], hs[k + 1], dx, v0)
                if not wall_right:
                    vs[KM1] = kicked(vs[KM1], hs[KM1], h_rk, dx, v0)
                in_contact = 1
            elif kind == EV_TAKEOFF_C:
                in_contact = 0
            elif kind == EV_STROBE_C:
                snap = int(ev_val[m, e])
                store_chunk(h, v, m, c0, hs, vs)
                for k in range(K):
                    if snap >= 0:
                        snap_h[m, snap, c0 + k] = F(wp.float64(hs[k]) + wp.float64(1.0))
                        snap_v[m, snap, c0 + k] = vs[k]
                wp.tile_sum(wp.tile(lane))      # barrier: the stores are visible to lane 0
                bad = int(0)
                if lane == 0:
                    bad = observe(h, v, hp1, hp2, obs, ev_slot[m, e], m, NCELLS, dx, thr, t)
                worst = wp.tile_extract(wp.tile_max(wp.tile(bad)), 0)
                if worst != 0:
                    freeze(status, t_state, steps, m, lane, worst, t, count)
                    return
                # reload the state just stored: it is then not live across the serial observe above
                for k in range(K):
                    hs[k] = h[m, c0 + k]
                    vs[k] = v[m, c0 + k]
        store_chunk(h, v, m, c0, hs, vs)
        if lane == 0:
            t_state[m] = t
            contact_state[m] = in_contact
            steps[m] = count

    kernel = wp.kernel(module="unique", enable_backward=False, module_options=options, grid_stride=False,
                       cuda_max_registers=int(max_registers) if max_registers else None)(advance_chunked)
    return kernel
