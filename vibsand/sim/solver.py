"""The batched solver: M independent layers sharing one effect set, on one Warp device.

Usage::

    from vibsand.sim.solver import Effects, Ensemble
    from vibsand.sim.params import ParamTable
    ens = Ensemble(ParamTable({"gamma": [2.5, 2.6]}), effects=Effects.oscillon(), n_cells=256)
    win = ens.advance(10)          # 10 drive periods in one launch
    win.obs[:, :, OBS["amp"]]      # (M, 10) stroboscopic amplitudes

State arrays carry the ensemble axis first: h and v are (M, N) (h at cell centres, v at the
faces; see ``vibsand.kernels.geometry``), observations are (M, K, NOBS). The scheme and its
order are described in ``vibsand.kernels.step``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vibsand._lazy import lazy
from vibsand.errors import InputError, check_choice, check_range
from vibsand.kernels.observe import NOBS
from vibsand.sim.compile_note import compiling
from vibsand.sim.metric import check_alpha
from vibsand.sim.params import SPECS, ParamTable
from vibsand.sim.recorders import ProgressRecorder, WindowRecorder, check_recorders
from vibsand.sim.tableau import TIME_ORDERS
from vibsand.sim.terms import registered as registered_terms
from vibsand.sim.warp_setup import warp as _wp  # Warp started once, quietly (vibsand.sim.warp_setup)
from vibsand.theory.drive import Schedule, ball_schedule, cut_window, delta_schedule, window_events
from vibsand.vocabulary import EFFECT_NAMES, IC_KINDS, STATUS_NAMES, is_cuda

__all__ = ["Effects", "Ensemble", "Window", "EFFECT_NAMES", "STATUS_NAMES"]

# The kernel side, loaded with the first kernel an Ensemble builds, deliberately not with this module:
# vibsand.kernels imports Warp when it is imported, and this module's Warp-free half (Effects, Window,
# has_unit_exponents, has_unit_metric, DEFAULT_SAFETY, DT_FLOOR_FRACTION) is imported without Warp by the NumPy
# reference (vibsand.sim.reference), the orbits, the stored states and the runner. The kernels in turn import
# sim's Warp-free definitions (params, tableau, terms), never this module.
forms = lazy("vibsand.sim.forms")
integrator = lazy("vibsand.kernels.integrator")
kernel_spec = lazy("vibsand.kernels.spec")
kernel_step = lazy("vibsand.kernels.step")

#: the default time-step safety factor (chosen in docs/accuracy.md)
DEFAULT_SAFETY = 0.8
#: a time step shorter than this fraction of the member's drive period is a collapse (status 3)
DT_FLOOR_FRACTION = 1e-12


@dataclass(frozen=True)
class Effects:
    """The effect set of a scene: which physics the generated kernel contains.

    height_diffusion  D_i = D_i0 h^p_i                  (else D_i = D_i0)
    repose            B = B0 (1 + B1 exp(-(h_x/kappa)^2)) (else B = B0)
    fluidization      D2 *= 1 + eta exp(-(v/v_f)^2)
    saturation        drive through h_x / sqrt(1 + h_x^2) (else h_x)
    contact           gamma = 1 - Gamma sin(omega t) between landing and take-off
    advection         the v v_x term
    geometry          "planar" or "radial"; boundary "periodic" or "wall" (radial: wall)
    terms             names of registered velocity terms (``vibsand.sim.terms``), each added to v_t
    """

    height_diffusion: bool = False
    repose: bool = False
    fluidization: bool = False
    saturation: bool = False
    contact: bool = False
    advection: bool = False
    geometry: str = "planar"
    boundary: str = "periodic"
    terms: tuple = ()

    def __post_init__(self):
        check_choice("geometry", self.geometry, ("planar", "radial"))
        check_choice("boundary", self.boundary, ("periodic", "wall"))
        if self.geometry == "radial" and self.boundary != "wall":
            raise InputError("boundary", self.boundary, "a radial layer has an axis and an outer wall: use 'wall'")
        object.__setattr__(self, "terms", tuple(self.terms))
        for name in self.terms:
            if name not in registered_terms():
                raise InputError("effects.terms", name, "not a registered velocity term; registered: "
                                 + (", ".join(registered_terms()) or "none"))

    @classmethod
    def from_names(cls, names, *, geometry="planar", boundary="periodic") -> Effects:
        """Effects with the named built-in effects on (InputError for an unknown name)."""
        names = list(names)
        for n in names:
            if n not in EFFECT_NAMES:
                raise InputError("effects", n, "unknown effect; known: " + ", ".join(EFFECT_NAMES))
        return cls(**{n: True for n in names}, geometry=geometry, boundary=boundary)

    @classmethod
    def oscillon(cls, *, geometry="planar", boundary="periodic") -> Effects:
        """All effects on: the paper's nonlinear runs (Fig. 5/6)."""
        return cls.from_names(EFFECT_NAMES, geometry=geometry, boundary=boundary)

    @property
    def enabled(self) -> tuple:
        """The built-in effects switched on (the store's effect bits); registered terms: ``terms``."""
        return tuple(n for n in EFFECT_NAMES if getattr(self, n))

    def kernel_flags(self):
        """The kernels' ``Flags`` (``vibsand.kernels.spec``) of this effect set: one per effect, radial,
        periodic and the registered terms."""
        return kernel_spec.Flags(**{n: getattr(self, n) for n in EFFECT_NAMES}, radial=self.geometry == "radial",
                     periodic=self.boundary == "periodic", terms=self.terms)


@dataclass
class Window:
    """Result of one launch window of K periods (arrays with the ensemble axis first)."""

    periods: np.ndarray     # (K,) period index k; sample k taken at t = (k + 1 + phi_s) T
    obs: np.ndarray         # (M, K, NOBS) float64, columns vibsand.kernels.observe.OBS_NAMES
    snap_periods: np.ndarray  # (S,) period indices of the snapshots
    snap_h: np.ndarray      # (M, S, N)
    snap_v: np.ndarray      # (M, S, N)
    status: np.ndarray      # (M,) int, 0 ok (see STATUS_NAMES)
    steps: np.ndarray       # (M,) time steps taken in this window


def has_unit_exponents(params) -> np.ndarray:
    """(M,) bool: the member's height law is the paper's linear one, p1 = p2 = 1.

    Such members run kernels built without pow() (``kernel_flags``); on the CPU's vectorised
    tiled kernel that build differs from the general one in the last bits, so members are
    grouped by this as by their effect set (``runner``): a member's kernel, and so its bits,
    never depends on which members share its batch.
    """
    return (np.asarray(params["p1"]) == 1.0) & (np.asarray(params["p2"]) == 1.0)


def has_unit_metric(params) -> np.ndarray:
    """(M,) bool: the member's metric exponent is the disk's, alpha = 1.

    Radial members with alpha != 1 run the ``alpha_metric`` kernels (face areas r^alpha by pow());
    like ``has_unit_exponents`` it splits a scene's members into batches (``runner``), so that a
    member with alpha = 1 keeps the disk kernel's bits whatever shares its batch.
    """
    return np.asarray(params["alpha"]) == 1.0


def kernel_flags(effects: Effects, params):
    """The kernels' compile-time flags for `params` (a ParamTable) with `effects`: the effect set,
    the geometry, ``unit_exponents`` (every member has p1 = p2 = 1; only with height diffusion) and
    ``alpha_metric`` (a radial layer with some member's alpha != 1).

    Raises InputError for alpha != 1 in a planar layer: the exponent is the radial layer's."""
    unit = effects.height_diffusion and bool(has_unit_exponents(params).all())
    check_alpha(params["alpha"], effects.geometry)
    metric = ~has_unit_metric(params)
    return effects.kernel_flags().but(unit_exponents=unit, alpha_metric=bool(metric.any()))


def _struct(cls, **fields):
    """An instance of the ``wp.struct`` `cls` with `fields` set."""
    s = cls()
    for k, val in fields.items():
        setattr(s, k, val)
    return s


class Ensemble:
    """M layers with one effect set, advanced together on one device.

    params      ParamTable, one row per member (see vibsand.sim.params.SPECS for units/ranges)
    effects     Effects (compile-time switches of the kernel)
    n_cells     N, cells per layer
    seeds       (M,) int seeds of the initial-condition noise (default: member index)
    drive       "ball" (kicks and contact from the inelastic-ball attractor at Gamma) or
                "delta" (kick v0 once per period at t = j T, docs/model.md, "The drive")
    precision   "float32" or "float64" for h and v (time is always float64)
    safety      time-step safety factor in (0, 1]: dt = safety * (stability limit)
    ic          "flat" (h = 1 + noise), "oscillon" (inward velocity, thinned centre) or
                "given" (use `initial` = (h, v), each (M, N), plus noise)
    kernel      "loop" (one thread per member, state in device memory), "tiled" (one block
                per member, state in shared memory), "chunked" (one block per member, each
                lane holding cells_per_lane contiguous cells in registers; CUDA, or the CPU
                with Warp's ``config.enable_cpu_blocks`` for tests) or "auto" (on CUDA chunked
                wherever N is even, the fastest there, about 2x tiled; otherwise tiled where
                its tiles fit the block's shared memory or Warp's 256 KiB CPU arena; else loop);
                all compute the same scheme from the same wp.funcs. On the CPU the tiled kernel is
                the faster one (vectorised across cells; docs/performance.md), and launches
                from several threads each run a copy of it (``kernels.tiled.cpu_launch_copy``)
    block_dim   threads per block of the CUDA tiled kernel (0: the largest divisor of N up to
                256, whole warps first); N % block_dim == 0.
                On the CPU a block is one lane, whatever block_dim: the tiled kernel is then
                built in its one-lane form, loops over cells that the compiler vectorises
    vector_math CPU tiled kernel only: exp and pow in the vectorised loops from glibc's vector
                math library (libmvec) where it exists, within a few ulp of the scalar calls
                (default); False gives the loop kernel's results bit for bit
    time_order  the scheme of ``vibsand.sim.tableau``: 2 Heun (SSP-RK2, default); 1 forward Euler (half
                the work per step); 3 SSP-RK3 (three stages, third order in dt)
    fast_math   CUDA only: approximate division, sqrt and exp (nvcc --use_fast_math), off by
                default; measured on an H100 in float32 it moves h from the CPU's by the same
                ulp as the default build (1.2e-7 after 50 periods) and is 5% faster at
                16k x 512 (docs/reliability.md, docs/performance.md); float64 not measured
    max_registers  CUDA tiled and chunked kernels: cap on registers per thread (0: the compiler's
                choice, else 16-255); trades spills for more resident blocks per multiprocessor
    cells_per_lane chunked kernel only: K contiguous cells per lane (0: ``vibsand.sim.forms.default_cells_per_lane``);
                K >= 2 divides N, and the block has N / K <= 1024 lanes
    """

    def __init__(self, params: ParamTable, *, effects: Effects, n_cells: int, seeds=None,
                 drive: str = "ball", precision: str = "float32", device: str = "cpu",
                 safety: float = DEFAULT_SAFETY, strobe_phase: float = 0.0, excite_threshold: float = 0.05,
                 ic: str = "flat", initial=None, ball_seed: int = 0, kernel: str = "auto",
                 block_dim: int = 0, time_order: int = 2, fast_math: bool = False, max_registers: int = 0,
                 vector_math: bool = True, cells_per_lane: int = 0):
        if not isinstance(params, ParamTable):
            raise TypeError("params must be a ParamTable")
        n_cells = int(check_range("grid.cells", n_cells, 8, 1 << 20))
        self.safety = check_range("numerics.safety", safety, 0.0, 1.0, lo_open=True)
        self.strobe_phase = check_range("record.strobe_phase", strobe_phase, 0.0, 1.0, hi_open=True)
        self.excite_threshold = check_range("verdict.excite_threshold", excite_threshold, 0.0, None, lo_open=True)
        check_choice("numerics.precision", precision, ("float32", "float64"))
        check_choice("drive", drive, ("ball", "delta"))
        check_choice("initial.kind", ic, tuple(IC_KINDS))
        check_choice("numerics.time_order", time_order, TIME_ORDERS)
        if drive == "delta" and effects.contact:
            raise InputError("effects", "contact", "the delta drive has no contact phase; drop 'contact' or use drive = 'ball'")
        self.wp = wp = _wp()
        self.params, self.effects, self.n, self.m = params, effects, n_cells, params.size
        self.device, self.precision, self.drive, self.ball_seed = device, precision, drive, ball_seed
        self.dtype = wp.float32 if precision == "float32" else wp.float64
        self.np_dtype = np.float32 if precision == "float32" else np.float64
        self.on_cuda = is_cuda(device)
        self._build(kernel, time_order=time_order, fast_math=fast_math, max_registers=max_registers,
                    block_dim=block_dim, vector_math=vector_math, cells_per_lane=cells_per_lane)
        self.seeds = np.arange(self.m, dtype=np.int64) if seeds is None else np.asarray(seeds, dtype=np.int64).ravel()
        if self.seeds.size != self.m:
            raise InputError("seeds", self.seeds.size, f"need one seed per member ({self.m})")
        if (self.seeds < 0).any() or (self.seeds >= 2**31).any():
            raise InputError("seeds", int(self.seeds[(self.seeds < 0) | (self.seeds >= 2**31)][0]), "allowed range is [0, 2^31)")
        self._par_host = self._parameter_table(ic)
        self.schedule = self._make_schedule()
        self.period = 0
        self._allocate()
        self._start(ic, initial)

    def _build(self, kernel: str, *, time_order: int, fast_math: bool, max_registers: int, block_dim: int,
               vector_math: bool, cells_per_lane: int) -> None:
        """The spec, the form (``vibsand.sim.forms``) and the kernels: the form's advance kernel and the init kernel."""
        n = self.n
        max_registers = int(check_range("numerics.max_registers", max_registers, 16, 255)) if max_registers else 0
        self.kernel_form = forms.choose_form(kernel, self.device, n, np.dtype(self.np_dtype).itemsize, self.precision)
        self.kernel = self.kernel_form.name
        base = kernel_spec.KernelSpec(kernel_flags(self.effects, self.params), dtype=self.dtype, n_cells=n,
                                      time_order=time_order, fast_math=fast_math, max_registers=max_registers)
        self.spec = self.kernel_form.spec(base, on_cuda=self.on_cuda, vector_math=vector_math,
                                          cells_per_lane=cells_per_lane)
        self.block_dim = int(block_dim) if block_dim else forms.default_block_dim(n)
        if self.kernel_form.blocks and not self.kernel_form.cpu_blocks and self.on_cuda and n % self.block_dim:
            raise InputError("numerics.block_dim", self.block_dim, f"must divide grid.cells = {n}")
        self.step_kernel = self.kernel_form.build(self.spec)       # the kernel a launch runs
        self.init_kernel = kernel_step.build_terms(self.spec.flags, self.dtype)["init"]
        self._structs = integrator.launch_structs(self.dtype)                 # (Layer, Events, Outputs, Controls)
        # the executable a launch takes: on the CPU a tiled launch gets a copy no other thread is launching
        self._copies = self.kernel_form.copies(self.on_cuda)

    @property
    def kernel_flags(self) -> dict:
        """The compile-time flags the kernels were built with (``spec.flags``), by name."""
        return self.spec.flags.asdict()

    def _parameter_table(self, ic: str) -> np.ndarray:
        """par (M, NPAR) float64: every member's parameters in the kernels' columns (``kernels.step.P``)."""
        par = np.zeros((self.m, kernel_step.NPAR), dtype=np.float64)
        for name, col in kernel_step.P.items():
            par[:, col] = IC_KINDS[ic] if name == "ic_kind" else self.params[name]
        return par

    def _allocate(self) -> None:
        """The device arrays: state, the previous stages, scratch rows (the loop form only), parameters, time,
        contact, status and step counts."""
        wp, d, m, n, F = self.wp, self.device, self.m, self.n, self.dtype
        self.h, self.v, self.hp1, self.hp2 = (wp.zeros((m, n), dtype=F, device=d) for _ in range(4))
        self.scratch = wp.zeros((m, integrator.N_SCRATCH, n) if self.kernel_form.scratch else (1, 1, 1), dtype=F, device=d)
        self.par = wp.array(self._par_host, dtype=wp.float64, device=d)
        period_T = 2.0 * np.pi / self.params["omega"]
        self.t_state = wp.array(self.strobe_phase * period_T, dtype=wp.float64, device=d)
        self.contact_state = wp.array(self._contact_at(self.strobe_phase), dtype=wp.int32, device=d)
        self.status = wp.zeros(m, dtype=wp.int32, device=d)
        self.steps = wp.zeros(m, dtype=wp.int32, device=d)
        self.total_steps = np.zeros(m, dtype=np.int64)

    def _start(self, ic: str, initial) -> None:
        """The initial state: a given (h, v) copied in, then the init kernel (the seeded IC and noise)."""
        wp, d, m, n = self.wp, self.device, self.m, self.n
        if ic == "given":
            if initial is None:
                raise InputError("initial", None, "ic = 'given' needs initial = (h, v), each (M, N)")
            h0, v0 = (np.asarray(a, dtype=np.float64) for a in initial)
            if h0.shape != (m, n) or v0.shape != (m, n):
                raise InputError("initial", h0.shape, f"h and v must be ({m}, {n})")
            if not (np.all(np.isfinite(h0)) and np.all(np.isfinite(v0))):
                raise InputError("initial", "non-finite values", "h and v must be finite")
            if np.any(h0 < 0):
                raise InputError("initial.h", float(h0.min()), "h must be >= 0")
            self.h.assign((h0 - 1.0).astype(self.np_dtype))
            self.v.assign(v0.astype(self.np_dtype))
        seeds32 = wp.array(self.seeds.astype(np.int32), dtype=wp.int32, device=d)
        with compiling(self.init_kernel, d, f"initial state and loop step ({self._build_label()})"):
            wp.launch(self.init_kernel, dim=m, inputs=[self.h, self.v, self.hp1, self.hp2, self.par, seeds32, n], device=d)

    def _build_label(self) -> str:
        """What a kernel build is for, in a few words (for the compile note)."""
        e = self.effects
        eff = ", ".join(e.enabled + e.terms) or "no effects"
        return f"{e.geometry} {e.boundary}, {eff}, {self.n} cells, {self.precision}"

    # -- drive -------------------------------------------------------------------------
    def _make_schedule(self) -> Schedule:
        p = self.params
        if self.drive == "delta":
            return delta_schedule(p["v0"], p["omega"])
        return ball_schedule(p["gamma"], p["omega"], seed=self.ball_seed)

    def _contact_at(self, frac: float) -> np.ndarray:
        phase = np.full(self.m, 2.0 * np.pi * (self.period + frac))
        return (~self.schedule.in_flight(phase)).astype(np.int32)

    def set_gamma(self, gamma) -> None:
        """Change each member's Gamma (ramps); the new drive starts with the next window."""
        g = SPECS["gamma"].check(np.broadcast_to(np.asarray(gamma, dtype=np.float64), (self.m,)), "")
        self.params = self.params.with_columns(gamma=g)
        self._par_host[:, kernel_step.P["gamma"]] = g
        self.par.assign(self._par_host)
        self.schedule = self._make_schedule()
        self.contact_state.assign(self._contact_at(self.strobe_phase))

    # -- time stepping -------------------------------------------------------------------
    @property
    def launch_block_dim(self) -> int:
        """Threads per block a launch gives the form (``KernelForm.lanes``): the tiled kernel's block_dim on
        CUDA and 1 on the CPU (which runs a block as one lane), the chunked kernel's N / K lanes (on the CPU as
        cooperative fibers), 1 for the loop kernel (a thread a member)."""
        return self.kernel_form.lanes(self.spec, on_cuda=self.on_cuda, block_dim=self.block_dim)

    def _layer(self):
        """The members' state and bookkeeping arrays as the kernels' ``Layer`` struct."""
        return _struct(self._structs[0], h=self.h, v=self.v, hp1=self.hp1, hp2=self.hp2, t=self.t_state,
                       contact=self.contact_state, status=self.status, steps=self.steps)

    def _launch(self, ev, periods: int, n_snap: int):
        """One kernel launch over the events `ev`: (obs, snap_h, snap_v) as Warp arrays."""
        wp = self.wp
        d, m, n = self.device, self.m, self.n
        ev_t = wp.array(ev.t, dtype=wp.float64, device=d)
        ev_kind = wp.array(ev.kind, dtype=wp.int32, device=d)
        ev_val = wp.array(ev.val, dtype=wp.float64, device=d)
        ev_slot = wp.array(ev.slot, dtype=wp.int32, device=d)
        n_ev = wp.array(ev.count, dtype=wp.int32, device=d)

        obs = wp.full((m, periods, NOBS), np.nan, dtype=wp.float64, device=d)
        snap_h = wp.zeros((m, max(n_snap, 1), n), dtype=self.dtype, device=d)
        snap_v = wp.zeros((m, max(n_snap, 1), n), dtype=self.dtype, device=d)
        inputs = [self._layer(), self.par, _struct(self._structs[1], t=ev_t, kind=ev_kind, val=ev_val, slot=ev_slot,
                                                   count=n_ev),
                  _struct(self._structs[2], obs=obs, snap_h=snap_h, snap_v=snap_v), self.scratch,
                  _struct(self._structs[3], safety=float(self.safety), thr=float(self.excite_threshold),
                          floor_frac=DT_FLOOR_FRACTION)]
        bd = self.launch_block_dim
        # the compile note first: on the CPU the first thread's copy is the kernel itself, loaded (and
        # compiled, once) inside cpu_launch_copy; a busy kernel's copies load the same binary
        with compiling(self.step_kernel, d, f"{self.kernel} step ({self._build_label()})",
                       bd if self.kernel_form.blocks else None), self._copies(self.step_kernel, bd) as kernel:
            self.kernel_form.launch(kernel, m, inputs, block_dim=bd, device=d)
        return obs, snap_h, snap_v

    def advance_fraction(self, fraction: float) -> None:
        """Advance every member by `fraction` (0 < fraction < 1) of a drive period, in one launch.

        The state then lies at the strobe phase strobe_phase + fraction: a stroboscopic state
        carried to another phase (``vibsand.orbit.shoot.Orbit.shift``). The Ensemble is then
        between periods; ``advance`` refuses it afterwards.
        """
        check_range("fraction", fraction, 0.0, 1.0, lo_open=True, hi_open=True)
        self._check_whole_period()
        p0 = self.period
        ev = window_events(self.schedule, p0, p0 + 1, strobe_phase=self.strobe_phase, takeoffs=self.effects.contact)
        t_end = 2.0 * np.pi * (p0 + self.strobe_phase + float(fraction)) / np.asarray(self.schedule.omega)
        self._launch(cut_window(ev, t_end), 1, 0)
        steps = self.steps.numpy().astype(np.int64)
        self.total_steps += steps
        self._fraction = float(fraction)

    def _check_whole_period(self) -> None:
        if getattr(self, "_fraction", 0.0):
            raise InputError("advance", self._fraction, "the Ensemble was advanced by a fraction of a period "
                             "(advance_fraction): its state is no longer at its strobe phase")

    def advance(self, periods: int, *, snapshot_every: int = 0) -> Window:
        """Advance every member by `periods` drive periods in one kernel launch."""
        self._check_whole_period()
        periods = int(periods)
        if periods < 1:
            raise InputError("periods", periods, "must be >= 1")
        p0, p1 = self.period, self.period + periods
        ks = np.arange(p0, p1)
        if snapshot_every and snapshot_every > 0:
            take = ((ks + 1) % int(snapshot_every)) == 0
        else:
            take = np.zeros(periods, dtype=bool)
        slots = np.where(take, np.cumsum(take) - 1, -1)
        n_snap = int(take.sum())
        ev = window_events(self.schedule, p0, p1, strobe_phase=self.strobe_phase,
                           snapshot_slots=slots, takeoffs=self.effects.contact)
        obs, snap_h, snap_v = self._launch(ev, periods, n_snap)
        self.period = p1
        steps = self.steps.numpy().astype(np.int64)
        self.total_steps += steps
        return Window(
            periods=ks, obs=obs.numpy(), snap_periods=ks[take],
            snap_h=snap_h.numpy()[:, :n_snap], snap_v=snap_v.numpy()[:, :n_snap],
            status=self.status.numpy().copy(), steps=steps,
        )

    def run(self, periods: int, *, periods_per_launch: int = 25, snapshot_every: int = 0, progress=None,
            recorders=()) -> Window:
        """Advance `periods` drive periods in launches of at most `periods_per_launch`, and return
        them as one Window (observations and snapshots concatenated along the period axis, the
        last status, the steps summed). The launch windows are part of the result's bits, as a
        scene's ``numerics.periods_per_launch`` is. `progress`, if given, is called after each
        launch with the periods done so far in this run. `recorders` (vibsand.sim.recorders) are
        called after each launch, after `progress`, with the ensemble, the window and the periods
        done; they only read, so the result does not depend on them."""
        periods = int(periods)
        if periods < 1:
            raise InputError("periods", periods, "must be >= 1")
        k = int(check_range("periods_per_launch", periods_per_launch, 1, None))
        wins = WindowRecorder()
        recs = [wins] + ([ProgressRecorder(progress)] if progress is not None else []) + check_recorders(recorders)
        for r in recs:
            getattr(r, "start", lambda e, p: None)(self, periods)
        done = 0
        while done < periods:
            w = self.advance(min(k, periods - done), snapshot_every=snapshot_every)
            done += w.periods.size
            for r in recs:
                r.record(self, w, done)
        for r in recs:
            getattr(r, "finish", lambda e: None)(self)
        return wins.window()

    def set_state(self, h, v) -> None:
        """Replace every member's (h, v), each (M, N); validated like ic = 'given'."""
        h = np.asarray(h, dtype=np.float64)
        v = np.array(v, dtype=np.float64)
        if h.shape != (self.m, self.n) or v.shape != (self.m, self.n):
            raise InputError("state", h.shape, f"h and v must be ({self.m}, {self.n})")
        if not (np.all(np.isfinite(h)) and np.all(np.isfinite(v))) or np.any(h < 0):
            raise InputError("state", "non-finite or negative values", "h must be finite and >= 0, v finite")
        if self.effects.boundary == "wall":
            v[:, -1] = 0.0
        self.h.assign((h - 1.0).astype(self.np_dtype))
        self.v.assign(v.astype(self.np_dtype))

    def perturb(self, noise: float, *, salt: int = 1) -> None:
        """Add seeded uniform noise of amplitude `noise` to h (mass-neutral), per member.

        Drawn with Warp's counter-based RNG from (seed, salt), so a ramp can re-inject the
        same noise at every level (salt = level index) deterministically.
        """
        wp = self.wp
        noise = check_range("noise", noise, 0.0, 1.0, hi_open=True)
        kern = kernel_step.build_perturb(self.dtype)
        seeds = wp.array(self.seeds.astype(np.int32), dtype=wp.int32, device=self.device)
        wp.launch(kern, dim=self.m, inputs=[self.h, seeds, int(salt), float(noise), self.n], device=self.device)

    def state(self):
        """(h, v) as numpy arrays, each (M, N) (the device holds dh = h - 1)."""
        return (self.h.numpy().astype(np.float64) + 1.0).astype(self.np_dtype), self.v.numpy().copy()

    @property
    def time(self) -> np.ndarray:
        """The members' times t (M,), float64."""
        return self.t_state.numpy().copy()
