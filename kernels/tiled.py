"""Block-per-member kernel: the same scheme as ``step.py`` with each layer kept on chip.

One thread block advances one member for a whole launch window: h, v and the stage and
flux buffers live in shared-memory tiles, each thread owns the cells lane, lane + B, ...
(B = block size), and the stencil reads neighbours from shared memory, so device memory is
touched only at the window's start and end and at the stroboscopic samples. The per-cell
and per-face arithmetic comes from ``step.build_terms`` (identical to the loop kernel); only
the data movement differs. The two Heun stages work in place on the stage tiles:

    h1 <- h;  h1 <- h1 + dt L(h1)  (stage 1);  h1 <- h1 + dt L(h1)  (stage 2);  h <- (h + h1)/2

On the CPU a block has one lane, which walks all N cells. The CPU build is the one-lane form
of the same kernel (``one_lane=True``): each phase is a loop with compile-time bounds over the
interior cells, with the boundary cells (whose neighbours wrap or are absent) peeled off, so
the CPU compiler can vectorise it across cells; with ``vector_math`` the exponentials and
powers in those loops go to glibc's vector math library (libmvec). The arithmetic per cell is
the same ``wp.func`` in both forms; only the loop structure differs, and without
``vector_math`` the one-lane form gives the block form's results bit for bit.
"""
import contextlib
import ctypes
import ctypes.util
import functools
import platform
import threading
from typing import Any

import warp as wp

from .step import (
    EV_KICK_C, EV_STROBE_C, EV_TAKEOFF_C, I_GAMMA, I_L, I_OMEGA,
    ST_STALLED_C, STEP_TERMS, build_terms, effect_flags,
)


N_TILES = 9                 # h, v, h1, v1, flux, rhs_v, theta, sigma, D2 (the one-lane form adds the face rates)
CPU_TILE_ARENA = 256 * 1024  # Warp's fixed CPU shared-memory arena per block (WP_MAX_CPU_SHARED)
TILE_SCRATCH = 4096          # the block reductions' scratch and alignment, with room to spare


def tile_memory_bytes(n_cells: int, itemsize: int, *, one_lane: bool) -> int:
    """Shared (tile) memory one block of ``advance_tiled`` needs for N cells of `itemsize` bytes."""
    per_tile = -(-n_cells * itemsize // 16) * 16
    return (N_TILES + int(one_lane)) * per_tile + TILE_SCRATCH


@functools.lru_cache(maxsize=None)
def cpu_vector_math_flags():
    """CPU compiler flags that map exp/pow/... in vectorised loops to glibc's libmvec, or None.

    libmvec is loaded into the process (its symbols must resolve when Warp links the kernel);
    where it does not exist (not glibc, not x86-64) the CPU build stays scalar for those calls.
    """
    if platform.system() != "Linux" or platform.machine() not in ("x86_64", "AMD64"):
        return None
    try:
        ctypes.CDLL(ctypes.util.find_library("mvec") or "libmvec.so.1", mode=ctypes.RTLD_GLOBAL)
    except OSError:
        return None
    base = wp.config.cpu_compiler_flags
    return ("-march=native" if base is None else base) + " -fveclib=libmvec"


@functools.lru_cache(maxsize=None)
def build_tiled_kernel(*, height_diffusion: bool, repose: bool, fluidization: bool, saturation: bool,
                       contact: bool, advection: bool, radial: bool, periodic: bool, unit_exponents: bool = False,
                       dtype=wp.float32, n_cells: int = 256, time_order: int = 2, fast_math: bool = False,
                       phase_barriers: bool = True, max_registers: int = 0, one_lane: bool = False,
                       vector_math: bool = False, replica: int = 0):
    """The block-per-member ``advance`` kernel for one effect set, precision and grid size N.

    unit_exponents: build the height law without pow() (every member has p1 = p2 = 1; see
    ``step.build_terms``).

    fast_math: approximate division, sqrt and exp in the CUDA build (--use_fast_math).
    phase_barriers: each thread writes its cells of a shared tile without a barrier and the
    block synchronises once per phase (stress, faces, limiter, update, average); False puts a
    barrier after every element write (``tile_scatter_masked``), as the first version did.
    Either way a phase only writes cells its thread owns and reads neighbours written in an
    earlier phase, so the two give the same results.
    max_registers: cap on the registers per thread of the CUDA build (``__maxnreg__``; 0: the
    compiler's choice). Fewer registers let more blocks share a multiprocessor, at the price
    of spills; the CPU build ignores it.
    one_lane: the form for a block of one lane (the CPU): constant-bound loops over the
    interior cells with the boundary cells peeled, which the CPU compiler vectorises. Launch
    it with block_dim 1 (on the CPU any block_dim runs one lane). Needs N >= 2.
    vector_math: with one_lane, build the CPU code against libmvec (``cpu_vector_math_flags``)
    so the vectorised loops call vector exp/pow; its results differ from the scalar libm
    calls in the last bits (within a few ulp).

    replica: 0 for the kernel itself, k > 0 for its k-th copy in a module of its own. Warp's
    x86-64 CPU build keeps a tile module's shared-memory pointer in a static variable
    (warp/native/tile.h: LLVM's JIT has no thread-local storage), so two threads must not run
    the same tiled module at once; ``cpu_launch_copy`` hands each concurrent CPU launch its
    own copy. The copies are the same code, so they compute the same bits.

    Launch with ``wp.launch_tiled(kernel, dim=[M], block_dim=B, ...)``, N % B == 0.
    """
    build_args = dict(locals())   # every argument, so cpu_launch_copy can build copies of this kernel
    terms = build_terms(**effect_flags(locals()), dtype=dtype)
    F = dtype
    NCELLS = int(n_cells)
    NCELLS_F = float(n_cells)   # (casting an int closure constant in a kernel retypes it in Warp 1.19)
    ORDER = int(time_order)
    if ORDER not in (1, 2):
        raise ValueError("time_order must be 1 or 2")
    NF = int(n_cells) if periodic else int(n_cells) - 1          # faces that move (a wall face stays at v = 0)
    (coefficients, step_to_event, cell_volume, inv_cell_volume, stress, face, outflow_fraction, limited_flux,
     nonnegative, kicked, stage_gamma, observe) = (terms[k] for k in STEP_TERMS)
    PHASE = bool(phase_barriers)
    ONE_LANE = bool(one_lane)
    if ONE_LANE and NCELLS < 2:
        raise ValueError("the one-lane form needs at least 2 cells")
    LAST = NCELLS - 1     # closure constants: Warp emits a counted loop only for range() over plain names
    options = {"fast_math": bool(fast_math)}
    flags = cpu_vector_math_flags() if (ONE_LANE and vector_math) else None
    if flags:
        options["cpu_compiler_flags"] = flags

    @wp.func
    def put(t: Any, i: int, x: Any):
        """t[i] = x by the owning thread; with element barriers the block also synchronises."""
        if wp.static(PHASE):
            t[i] = x
        else:
            wp.tile_scatter_masked(t, i, x, True)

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

    @wp.func
    def barrier(t: Any):
        """End of a phase: every write to shared tiles so far is visible to the whole block."""
        if wp.static(PHASE):
            wp.tile_scatter_masked(t, 0, t[0], False)   # writes nothing; only the block barrier

    # The body of each phase at one cell or face, given what the two forms find differently
    # (a neighbour that may wrap or be absent); the loops below only move data.
    @wp.func
    def stress_at(h1_s: Any, v1_s: Any, sig_s: Any, d2_s: Any, i: int, v_left: Any, dx: Any, inv_dx: Any,
                  d2_0: Any, p2: Any, eta: Any, inv_vf: Any):
        """Cell i's stress D2 div v and D2 into sig_s, d2_s."""
        sig, d2 = stress(F(1.0) + h1_s[i], v_left, v1_s[i], i, dx, inv_dx, d2_0, p2, eta, inv_vf)
        put(sig_s, i, sig)
        put(d2_s, i, d2)

    @wp.func
    def face_at(h1_s: Any, v1_s: Any, sig_s: Any, d2_s: Any, j: int, jr: int, v_left: Any,
                dx: Any, inv_dx: Any, gam: Any, d1_0: Any, p1: Any, b0: Any, b1: Any, inv_kappa: Any):
        """(mass flux, velocity right-hand side, stability rate) at face j; jr: the cell right of j."""
        f, total, r = face(h1_s[j], h1_s[jr], v_left, v1_s[j], v1_s[jr], sig_s[j], sig_s[jr], d2_s[j], d2_s[jr],
                           j, dx, inv_dx, gam, d1_0, p1, b0, b1, inv_kappa)
        return f, total, r

    @wp.func
    def update_at(h1_s: Any, v1_s: Any, f_s: Any, rv_s: Any, th_s: Any, i: int, ir: int, g_left: Any, dt: Any,
                  inv_dx: Any):
        """Forward-Euler update of cell i and face i in place, given the limited flux g_left on its left."""
        g = limited_flux(f_s[i], th_s[i], th_s[ir])
        put(h1_s, i, nonnegative(h1_s[i] - dt * (g - g_left) * inv_cell_volume(i, inv_dx)))
        put(v1_s, i, v1_s[i] + dt * rv_s[i])

    @wp.func
    def average_at(h_s: Any, v_s: Any, h1_s: Any, v1_s: Any, i: int):
        """The Heun average (forward Euler: the stage) at i; both state tiles restart from it."""
        hn = h1_s[i]
        vn = v1_s[i]
        if wp.static(time_order == 2):
            hn = F(0.5) * (h_s[i] + h1_s[i])
            vn = F(0.5) * (v_s[i] + v1_s[i])
        put(h_s, i, hn)
        put(v_s, i, vn)
        put(h1_s, i, hn)
        put(v1_s, i, vn)

    def advance_tiled(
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
        bd = wp.block_dim()
        cpt = NCELLS // bd
        if status[m] != 0:
            if lane == 0:
                steps[m] = 0
            return
        gamma_p = par[m, I_GAMMA]
        omega = par[m, I_OMEGA]
        dx = F(par[m, I_L] / wp.float64(NCELLS_F))
        inv_dx = F(1.0) / dx
        d1_0, d2_0, b0, b1, inv_kappa, eta, inv_vf, p1, p2 = coefficients(par, m)
        h_s = wp.tile_load(h[m], shape=NCELLS, storage="shared")
        v_s = wp.tile_load(v[m], shape=NCELLS, storage="shared")
        h1_s = wp.tile_load(h[m], shape=NCELLS, storage="shared")
        v1_s = wp.tile_load(v[m], shape=NCELLS, storage="shared")
        f_s = wp.tile_zeros(shape=NCELLS, dtype=F, storage="shared")
        rv_s = wp.tile_zeros(shape=NCELLS, dtype=F, storage="shared")
        th_s = wp.tile_zeros(shape=NCELLS, dtype=F, storage="shared")
        sig_s = wp.tile_zeros(shape=NCELLS, dtype=F, storage="shared")
        d2_s = wp.tile_zeros(shape=NCELLS, dtype=F, storage="shared")
        if wp.static(ONE_LANE):
            r_s = wp.tile_zeros(shape=NCELLS, dtype=F, storage="shared")     # face rates, reduced after the loop
        # a step below this fraction of the member's own period counts as a collapse
        dt_floor = floor_frac * wp.float64(6.283185307179586) / omega
        t = t_state[m]
        in_contact = contact_state[m]
        count = int(0)
        for e in range(n_ev[m]):
            te = ev_t[m, e]
            while t < te:
                remaining = te - t
                dt64 = wp.float64(0.0)
                dt = F(0.0)
                for stage in range(ORDER):
                    ts = t
                    if stage == 1:
                        ts = t + dt64
                    gam = stage_gamma(gamma_p, omega, ts, in_contact)
                    # cell stresses D2 div v
                    if wp.static(ONE_LANE):
                        stress_at(h1_s, v1_s, sig_s, d2_s, 0, left_of(v1_s, 0), dx, inv_dx, d2_0, p2, eta, inv_vf)
                        for i in range(1, NCELLS):
                            stress_at(h1_s, v1_s, sig_s, d2_s, i, v1_s[i - 1], dx, inv_dx, d2_0, p2, eta, inv_vf)
                    else:
                        for c in range(cpt):
                            i = lane + c * bd
                            stress_at(h1_s, v1_s, sig_s, d2_s, i, left_of(v1_s, i), dx, inv_dx, d2_0, p2, eta, inv_vf)
                        barrier(th_s)
                    # face fluxes and velocity right-hand sides
                    rate = F(0.0)
                    if wp.static(ONE_LANE):
                        # the rates go to a tile and are reduced after the loop, so the loop vectorises
                        f0, t0, r0 = face_at(h1_s, v1_s, sig_s, d2_s, 0, 1, left_of(v1_s, 0), dx, inv_dx,
                                             gam, d1_0, p1, b0, b1, inv_kappa)
                        f_s[0] = f0
                        rv_s[0] = t0
                        r_s[0] = r0
                        for j in range(1, LAST):
                            f, total, r = face_at(h1_s, v1_s, sig_s, d2_s, j, j + 1, v1_s[j - 1], dx, inv_dx,
                                                  gam, d1_0, p1, b0, b1, inv_kappa)
                            f_s[j] = f
                            rv_s[j] = total
                            r_s[j] = r
                        fl = F(0.0)     # the last face: a wall stays at v = 0, a periodic one wraps
                        tl = F(0.0)
                        if wp.static(periodic):
                            fl, tl, rl = face_at(h1_s, v1_s, sig_s, d2_s, LAST, 0, v1_s[LAST - 1], dx, inv_dx,
                                                 gam, d1_0, p1, b0, b1, inv_kappa)
                            r_s[LAST] = rl
                        f_s[LAST] = fl
                        rv_s[LAST] = tl
                        for j in range(NF):
                            rate = wp.max(rate, r_s[j])
                    else:
                        for c in range(cpt):
                            j = lane + c * bd
                            jr = right_of(j)
                            f = F(0.0)
                            total = F(0.0)
                            if j < NF:
                                r = F(0.0)
                                f, total, r = face_at(h1_s, v1_s, sig_s, d2_s, j, jr, left_of(v1_s, j), dx, inv_dx,
                                                      gam, d1_0, p1, b0, b1, inv_kappa)
                                rate = wp.max(rate, r)
                            put(f_s, j, f)      # every lane, so element barriers stay collective
                            put(rv_s, j, total)
                        barrier(th_s)
                    if stage == 0:
                        rmax = wp.tile_extract(wp.tile_max(wp.tile(rate)), 0)
                        dt64 = safety / wp.float64(rmax)
                        if not (dt64 > dt_floor):
                            if remaining > dt_floor:
                                wp.tile_store(h[m], h_s)
                                wp.tile_store(v[m], v_s)
                                if lane == 0:
                                    status[m] = ST_STALLED_C
                                    t_state[m] = t
                                    steps[m] = count
                                return
                        dt64 = step_to_event(dt64, remaining)
                        dt = F(dt64)
                    # positivity limiter
                    if wp.static(ONE_LANE):
                        th_s[0] = outflow_fraction(f_s[0], left_of(f_s, 0), h1_s[0], cell_volume(0, dx), dt)
                        for i in range(1, NCELLS):
                            th_s[i] = outflow_fraction(f_s[i], f_s[i - 1], h1_s[i], cell_volume(i, dx), dt)
                    else:
                        for c in range(cpt):
                            i = lane + c * bd
                            th = outflow_fraction(f_s[i], left_of(f_s, i), h1_s[i], cell_volume(i, dx), dt)
                            put(th_s, i, th)
                        barrier(th_s)
                    # forward-Euler update of the stage, in place
                    if wp.static(ONE_LANE):
                        g_first = F(0.0)
                        if wp.static(periodic):
                            g_first = limited_flux(f_s[LAST], th_s[LAST], th_s[0])
                        update_at(h1_s, v1_s, f_s, rv_s, th_s, 0, 1, g_first, dt, inv_dx)
                        for i in range(1, LAST):
                            update_at(h1_s, v1_s, f_s, rv_s, th_s, i, i + 1, limited_flux(f_s[i - 1], th_s[i - 1], th_s[i]),
                                      dt, inv_dx)
                        update_at(h1_s, v1_s, f_s, rv_s, th_s, LAST, 0,
                                  limited_flux(f_s[LAST - 1], th_s[LAST - 1], th_s[LAST]), dt, inv_dx)
                    else:
                        for c in range(cpt):
                            i = lane + c * bd
                            ir = right_of(i)
                            g_left = F(0.0)
                            if i > 0:
                                g_left = limited_flux(f_s[i - 1], th_s[i - 1], th_s[i])
                            else:
                                if wp.static(periodic):
                                    g_left = limited_flux(f_s[NCELLS - 1], th_s[NCELLS - 1], th_s[0])
                            update_at(h1_s, v1_s, f_s, rv_s, th_s, i, ir, g_left, dt, inv_dx)
                        barrier(th_s)
                # Heun average (forward Euler: take the stage); the stage tiles restart from the new state
                if wp.static(ONE_LANE):
                    for i in range(NCELLS):
                        average_at(h_s, v_s, h1_s, v1_s, i)
                else:
                    for c in range(cpt):
                        average_at(h_s, v_s, h1_s, v1_s, lane + c * bd)
                    barrier(th_s)
                if dt64 == remaining:
                    t = te
                else:
                    t = t + dt64
                count = count + 1
            kind = ev_kind[m, e]
            if kind == EV_KICK_C:
                v0 = F(ev_val[m, e])
                for c in range(cpt):
                    j = lane + c * bd
                    jr = right_of(j)
                    vn = v_s[j]
                    if j < NF:
                        vn = kicked(v_s[j], h_s[j], h_s[jr], dx, v0)
                    put(v_s, j, vn)
                    put(v1_s, j, vn)
                barrier(th_s)
                in_contact = 1
            elif kind == EV_TAKEOFF_C:
                in_contact = 0
            elif kind == EV_STROBE_C:
                wp.tile_store(h[m], h_s)
                wp.tile_store(v[m], v_s)
                snap = int(ev_val[m, e])
                if snap >= 0:
                    for c in range(cpt):
                        i = lane + c * bd
                        snap_h[m, snap, i] = F(wp.float64(h_s[i]) + wp.float64(1.0))
                        snap_v[m, snap, i] = v_s[i]
                wp.tile_sum(wp.tile(lane))      # barrier: the stores are visible to lane 0
                bad = int(0)
                if lane == 0:
                    bad = observe(h, v, hp1, hp2, obs, ev_slot[m, e], m, NCELLS, dx, thr, t)
                worst = wp.tile_extract(wp.tile_max(wp.tile(bad)), 0)
                if worst != 0:
                    if lane == 0:
                        status[m] = worst
                        t_state[m] = t
                        steps[m] = count
                    return
        wp.tile_store(h[m], h_s)
        wp.tile_store(v[m], v_s)
        if lane == 0:
            t_state[m] = t
            contact_state[m] = in_contact
            steps[m] = count

    if replica:   # a copy in a module of its own (its own CPU tile-memory pointer; see the docstring)
        advance_tiled.__name__ = f"advance_tiled_r{int(replica)}"
        advance_tiled.__qualname__ = advance_tiled.__qualname__.replace("advance_tiled", advance_tiled.__name__)
    # forward only (no adjoint code to compile); fast_math reaches the CUDA build only
    kernel = wp.kernel(module="unique", enable_backward=False, module_options=options,
                       cuda_max_registers=int(max_registers) if max_registers else None)(advance_tiled)
    kernel.vibsand_build = build_args
    return kernel


_COPIES_GUARD = threading.Lock()
_COPIES: dict = {}      # kernel -> its copies, the kernel itself first (replica r at index r)
_FREE: dict = {}        # kernel -> the indices of its copies no launch is using


@contextlib.contextmanager
def cpu_launch_copy(kernel):
    """A copy of a tiled kernel (from ``build_tiled_kernel``) that no other thread is launching.

    Concurrent CPU launches of one tiled module would share its tile memory (see
    ``build_tiled_kernel``'s replica); each caller here gets a copy to itself for the launch,
    the lowest free one (a lone caller always gets the kernel itself), and a new copy is
    defined when all are busy. So n threads build at most n copies (each compiled at its first
    launch, then cached on disk like any kernel).
    """
    with _COPIES_GUARD:
        copies = _COPIES.setdefault(kernel, [kernel])
        free = _FREE.setdefault(kernel, {0})
        if free:
            r = min(free)
            free.remove(r)
        else:          # defining a Warp kernel is not thread-safe: it stays under the lock
            r = len(copies)
            copies.append(build_tiled_kernel(**dict(kernel.vibsand_build, replica=r)))
        copy = copies[r]
    try:
        yield copy
    finally:
        with _COPIES_GUARD:
            free.add(r)
