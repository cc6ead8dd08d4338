"""The one time integrator: the stage and event loop that every kernel form runs.

A launch advances each member through its own list of events (impacts, take-offs and
stroboscopic samples, from ``vibsand.theory.drive``). Between two events it takes adaptive steps,
each an explicit SSP Runge-Kutta step in Shu-Osher form read from ``vibsand.sim.tableau``:

    u_0 = u^n;   u_{s+1} = a_s u^n + (1 - a_s) E_s(u_s),   E_s(u) = u + dt L(u, t^n + c_s dt)

with dt = safety / (the largest stability rate over the faces at stage 0), shortened so a
step ends exactly on the next event (``step_to_event``); a member whose step falls below
floor_frac of its drive period stops with status "stalled". At an impact the velocity gets
its exact kick, at a take-off the contact acceleration switches off, and at a sample the
in-kernel observables are written (``observe``); a member whose state is no longer finite
or positive stops there with its status.

The kernel forms differ only in where they keep the layer and how a lane reaches its
neighbours; each hands this loop a ``Form`` of small ``wp.func``s:

    faces      the cell stresses and face fluxes of the stage state; returns the lane's
               largest stability rate
    update     the positivity-limited forward-Euler update of the stage state, in place
    blend      u_s <- a u^n + (1 - a) u_s after a stage (and u^n <- u_s after the last)
    kick       the impact at the event instant
    block_max  the largest value over the member's lanes (the time step, the status)
    save, snapshot, sync, reload   the state to device memory, into the snapshot arrays,
               a block barrier, and back (for forms that keep the state on chip)

Storage ("load"): "rows" keeps the layer in device memory (one thread per member: the loop
kernel), "tiles" in shared-memory tiles (one block per member: the tiled kernel), "chunks"
in registers, K cells per lane (the chunked kernel). Every form calls the same
``step.build_terms`` funcs with the same arguments, so the forms compute the same bits.
"""
from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import warp as wp

from ..sim.tableau import tableau
from .spec import Flags
from .step import (
    EV_KICK_C,
    EV_STROBE_C,
    EV_TAKEOFF_C,
    I_GAMMA,
    I_OMEGA,
    ST_STALLED_C,
    build_terms,
)

STORAGE = ("rows", "tiles", "chunks")
N_SCRATCH = 8     # rows of the "rows" form's per-member scratch: h1, v1, flux, rhs_v, theta, sigma, D2, rates


@dataclass(frozen=True)
class Form:
    """What one kernel form hands the integrator (see the module docstring).

    storage: "rows", "tiles" or "chunks"; lanes: a func () -> threads per member;
    blend: a Python callable (a, commit) -> the func of that blend, or None where it does
    nothing (a = 0 and not the last stage); begin/reload: None where a form needs none.
    chunk_types: for "chunks", (vector of K values, exchange-1 entry, exchange-2 entry, lanes).
    """

    storage: str
    n_cells: int
    lanes: Any
    faces: Any
    update: Any
    blend: Callable
    kick: Any
    block_max: Any
    save: Any
    snapshot: Any
    sync: Any
    begin: Any = None
    reload: Any = None
    load: Any = None
    tile_cells: int = 0           # "tiles": length of the rates tile (N for the one-lane form, else 1)
    chunk_types: tuple = ()


def stage_mix(dtype, a: float, commit: bool):
    """(the wp.func mix(u0, ue) -> a u0 + (1 - a) ue, a unique tag), or (None, tag) where the blend
    does nothing (a = 0 and not the last stage). Equal weights are applied as a (u0 + ue), so
    Heun's average keeps the bits of 0.5 (u0 + ue); a = 0 gives ue itself; other weights as
    ue + a (u0 - ue), so the weights sum to 1 in any precision (in float32 the rounded 1/3 and
    2/3 of SSP-RK3 do not, and a u0 + (1 - a) ue drifts); ``vibsand.sim.numpy_step.blend`` is the same."""
    F = dtype
    A = float(a)
    tag = f"{'commit' if commit else 'stage'}_{A:.17g}".replace(".", "p").replace("-", "m")
    if A == 0.0 and not commit:
        return None, tag
    SAME = A == 1.0 - A
    KEEP = A == 0.0

    def mix(u0: Any, ue: Any):
        x = ue
        if wp.static(not KEEP):
            if wp.static(SAME):
                x = F(A) * (u0 + ue)
            else:
                x = ue + F(A) * (u0 - ue)
        return x

    # a name of its own per blend, so the funcs of two stages never stand in for each other
    return wp.func(inline=True, name=f"stage_mix_{tag}")(mix), tag


@functools.cache
def launch_structs(dtype) -> tuple:
    """(Layer, Events, Outputs, Controls): the ``wp.struct``s an ``advance`` kernel of precision `dtype` takes,
    inputs apart from outputs (as warp.sim's Model and State):

    Layer     the members' state and bookkeeping, read and written: h, v (M, N) (h - 1 and v), hp1, hp2 (M, N)
              the two previous samples (observables), t (M,) time, contact (M,) in contact with the plate,
              status (M,) (0 running), steps (M,) steps of the launch
    Events    the launch's drive events, read: t, kind, val, slot (M, E) and count (M,) (``theory.drive``)
    Outputs   what the launch records, written: obs (M, P, NOBS) samples, snap_h, snap_v (M, S, N) snapshots
    Controls  the scalars: safety (the time-step factor), thr (the excitation threshold), floor_frac (the
              step-size floor as a fraction of a period)
    """
    F = dtype
    tag = "F32" if dtype == wp.float32 else "F64"

    def struct(name: str, fields: dict):
        return wp.struct(type(f"{name}{tag}", (), {"__annotations__": fields, "__module__": __name__,
                                                     "__qualname__": f"{name}{tag}"}))

    layer = struct("Layer", {"h": wp.array2d(dtype=F), "v": wp.array2d(dtype=F), "hp1": wp.array2d(dtype=F),
                             "hp2": wp.array2d(dtype=F), "t": wp.array(dtype=wp.float64),
                             "contact": wp.array(dtype=wp.int32), "status": wp.array(dtype=wp.int32),
                             "steps": wp.array(dtype=wp.int32)})
    events = struct("Events", {"t": wp.array2d(dtype=wp.float64), "kind": wp.array2d(dtype=wp.int32),
                               "val": wp.array2d(dtype=wp.float64), "slot": wp.array2d(dtype=wp.int32),
                               "count": wp.array(dtype=wp.int32)})
    outputs = struct("Outputs", {"obs": wp.array3d(dtype=wp.float64), "snap_h": wp.array3d(dtype=F),
                                 "snap_v": wp.array3d(dtype=F)})
    controls = struct("Controls", {"safety": wp.float64, "thr": wp.float64, "floor_frac": wp.float64})
    return layer, events, outputs, controls


def build_advance(form: Form, *, flags: Flags, dtype, time_order: int, module_options: dict,
                  max_registers: int = 0, name: str = "advance", grid_stride: bool = True):
    """The ``advance`` kernel of one form: the stage and event loop, written once.

    flags: the ``spec.Flags`` of ``step.build_terms``; time_order selects the tableau. Launch
    "rows" with ``wp.launch(dim=(M, 1))``, the others with ``wp.launch_tiled(dim=[M],
    block_dim=...)``, with the arguments (layer, par, events, outputs, scratch, controls): the structs of
    ``launch_structs(dtype)``, par (M, NPAR) and scratch (M, N_SCRATCH, N) for "rows" (unused otherwise).
    """
    if form.storage not in STORAGE:
        raise ValueError(f"storage must be one of {STORAGE}")
    tab = tableau(time_order)
    terms = build_terms(flags, dtype)
    F = dtype
    coefficients, step_to_event, observe = terms["coefficients"], terms["step_to_event"], terms["observe"]
    ROWS, TILES = form.storage == "rows", form.storage == "tiles"
    NCELLS = int(form.n_cells)
    NCELLS_F = float(form.n_cells)   # (casting an int closure constant in a kernel retypes it in Warp 1.19)
    RATES = max(int(form.tile_cells), 1)
    NST = tab.stages
    LAST_STAGE = NST - 1
    C = tab.c
    BLENDS = tuple(form.blend(a, s == LAST_STAGE) for s, a in enumerate(tab.a))
    lanes, faces, update, kick = form.lanes, form.faces, form.update, form.kick
    block_max, save, snapshot, sync = form.block_max, form.save, form.snapshot, form.sync
    begin, reload, load = form.begin, form.reload, form.load
    if form.storage == "chunks":
        VecK, Edge1, Edge2, XB = form.chunk_types
    else:
        VecK = Edge1 = Edge2 = F
        XB = 1

    Layer, Events, Outputs, Controls = launch_structs(dtype)

    def advance(layer: Layer, par: wp.array2d(dtype=wp.float64), events: Events, outputs: Outputs,
                scratch: wp.array3d(dtype=F), controls: Controls):
        h, v, hp1, hp2 = layer.h, layer.v, layer.hp1, layer.hp2
        t_state, contact_state, status, steps = layer.t, layer.contact, layer.status, layer.steps
        ev_t, ev_kind, ev_val, ev_slot, n_ev = events.t, events.kind, events.val, events.slot, events.count
        obs, snap_h, snap_v = outputs.obs, outputs.snap_h, outputs.snap_v
        safety, thr, floor_frac = controls.safety, controls.thr, controls.floor_frac
        m, lane = wp.tid()
        if status[m] != 0:
            if lane == 0:
                steps[m] = 0
            return
        bd = lanes()
        gamma_p = par[m, I_GAMMA]
        omega = par[m, I_OMEGA]
        co = coefficients(par, m, wp.float64(NCELLS_F))
        # load: the state hs, vs, the stage state h1, v1, the fluxes f, velocity right-hand sides rv
        # and limiter fractions th, and three form-specific buffers sa, sb, sc
        if wp.static(ROWS):
            hs = h[m]
            vs = v[m]
            h1 = scratch[m, 0]
            v1 = scratch[m, 1]
            f = scratch[m, 2]
            rv = scratch[m, 3]
            th = scratch[m, 4]
            sa = scratch[m, 5]
            sb = scratch[m, 6]
            sc = scratch[m, 7]
            for i in range(NCELLS):
                h1[i] = hs[i]
                v1[i] = vs[i]
        elif wp.static(TILES):
            hs = wp.tile_load(h[m], shape=NCELLS, storage="shared")
            vs = wp.tile_load(v[m], shape=NCELLS, storage="shared")
            h1 = wp.tile_load(h[m], shape=NCELLS, storage="shared")
            v1 = wp.tile_load(v[m], shape=NCELLS, storage="shared")
            f = wp.tile_zeros(shape=NCELLS, dtype=F, storage="shared")
            rv = wp.tile_zeros(shape=NCELLS, dtype=F, storage="shared")
            th = wp.tile_zeros(shape=NCELLS, dtype=F, storage="shared")
            sa = wp.tile_zeros(shape=NCELLS, dtype=F, storage="shared")
            sb = wp.tile_zeros(shape=NCELLS, dtype=F, storage="shared")
            sc = wp.tile_zeros(shape=RATES, dtype=F, storage="shared")
        else:
            hs = VecK()
            vs = VecK()
            load(h, v, m, lane, hs, vs)
            h1 = VecK()
            v1 = VecK()
            f = VecK()
            rv = VecK()
            th = VecK()
            # one entry per lane: the edge exchanges (writing a shared tile's element synchronises the block)
            sa = wp.tile_zeros(shape=XB, dtype=Edge1, storage="shared")
            sb = wp.tile_zeros(shape=XB, dtype=Edge2, storage="shared")
            sc = wp.tile_zeros(shape=XB, dtype=F, storage="shared")
        # a step below this fraction of the member's own period counts as a collapse
        dt_floor = floor_frac * wp.float64(6.283185307179586) / omega
        t = t_state[m]
        in_contact = contact_state[m]
        count = int(0)
        for e in range(n_ev[m]):
            te = ev_t[m, e]
            while t < te:
                remaining = te - t
                if wp.static(begin is not None):
                    begin(hs, vs, h1, v1)
                dt64 = wp.float64(0.0)
                dt = F(0.0)
                for stage in range(NST):
                    ts = t
                    if wp.static(C[stage] == 1.0):
                        ts = t + dt64
                    elif wp.static(C[stage] != 0.0):
                        ts = t + wp.float64(wp.static(C[stage])) * dt64
                    rate = faces(hs, vs, h1, v1, f, rv, th, sa, sb, sc, lane, bd, gamma_p, omega, ts, in_contact, co)
                    if wp.static(stage == 0):
                        dt64 = safety / wp.float64(block_max(rate))
                        if not (dt64 > dt_floor):
                            if remaining > dt_floor:
                                save(h, v, m, lane, bd, hs, vs)
                                if lane == 0:
                                    status[m] = ST_STALLED_C
                                    t_state[m] = t
                                    steps[m] = count
                                return
                        dt64 = step_to_event(dt64, remaining)
                        dt = F(dt64)
                    update(hs, vs, h1, v1, f, rv, th, sa, sb, sc, lane, bd, dt, co)
                    if wp.static(BLENDS[stage] is not None):
                        wp.static(BLENDS[stage])(hs, vs, h1, v1, lane, bd)
                if dt64 == remaining:
                    t = te
                else:
                    t = t + dt64
                count = count + 1
            kind = ev_kind[m, e]
            if kind == EV_KICK_C:
                kick(hs, vs, h1, v1, sc, lane, bd, F(ev_val[m, e]), co)
                in_contact = 1
            elif kind == EV_TAKEOFF_C:
                in_contact = 0
            elif kind == EV_STROBE_C:
                save(h, v, m, lane, bd, hs, vs)
                snap = int(ev_val[m, e])
                if snap >= 0:
                    snapshot(snap_h, snap_v, m, lane, bd, snap, hs, vs)
                sync(lane)      # the stores are visible to lane 0
                bad = int(0)
                if lane == 0:
                    bad = observe(h, v, hp1, hp2, obs, ev_slot[m, e], m, NCELLS, co, thr, t)
                worst = block_max(bad)
                if worst != 0:
                    if lane == 0:
                        status[m] = worst
                        t_state[m] = t
                        steps[m] = count
                    return
                if wp.static(reload is not None):
                    reload(h, v, m, lane, hs, vs)
        save(h, v, m, lane, bd, hs, vs)
        if lane == 0:
            t_state[m] = t
            contact_state[m] = in_contact
            steps[m] = count

    # the struct types are locals of this factory: give Warp the annotations as objects, not the strings this
    # module's ``from __future__ import annotations`` makes of them
    advance.__annotations__ = {"layer": Layer, "par": wp.array2d(dtype=wp.float64), "events": Events,
                               "outputs": Outputs, "scratch": wp.array3d(dtype=F), "controls": Controls}
    advance.__name__ = name
    advance.__qualname__ = name
    # forward only (no adjoint code to compile); fast_math and the register cap reach the CUDA build only
    extra = {} if grid_stride else {"grid_stride": False}
    return wp.kernel(module="unique", enable_backward=False, module_options=module_options,
                     cuda_max_registers=int(max_registers) if max_registers else None, **extra)(advance)
