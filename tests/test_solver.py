"""The batched planar/radial solver: agreement with its NumPy reference, conservation,
positivity, determinism, and effects compiled out of the kernel. (What every kernel promises on
every device and in both precisions, batching and invalid members too, is tests/test_contract.py.)"""
import functools
import os

import numpy as np
import pytest

from vibsand.kernels.observe import OBS
from vibsand.sim.params import PAPER_OSCILLON, ParamTable
from vibsand.sim.reference import run_reference
from vibsand.sim.solver import Effects, Ensemble

NONLINEAR = dict(height_diffusion=True, repose=True, fluidization=True, saturation=True, advection=True)
GEOMETRIES = [("planar", "periodic"), ("planar", "wall"), ("radial", "wall")]


def two_members():
    return ParamTable(dict(omega=[1.6, 1.3], D1=[0.376, 0.3], D2=[0.08, 0.1], B0=[0.1, 0.2], v0=[3.0, 2.0],
                           length=[20.0, 15.0], ic_amp=[0.5, 0.3], ic_width=[2.0, 3.0], ic_depth=[0.2, 0.1]))


@pytest.mark.parametrize("geometry,boundary", GEOMETRIES)
@pytest.mark.parametrize("nonlinear", [False, True])
def test_kernel_matches_numpy_reference_in_float64(geometry, boundary, nonlinear):
    eff = Effects(**(NONLINEAR if nonlinear else {}), geometry=geometry, boundary=boundary)
    pt = two_members()
    ens = Ensemble(pt, effects=eff, n_cells=32, drive="delta", precision="float64", ic="oscillon")
    h0, v0 = ens.state()
    win = ens.advance(4)
    h, v = ens.state()
    obs, hr, vr, steps = run_reference(pt, effects=eff, n_cells=32, initial=(h0, v0), periods=4, drive="delta")
    np.testing.assert_array_equal(win.steps, steps)
    # same operations in a different order: differences are round-off, amplified by the
    # growing (unsaturated, linearly unstable) cases to ~1e-9 at most
    np.testing.assert_allclose(h, hr, rtol=0, atol=1e-8)
    np.testing.assert_allclose(v, vr, rtol=0, atol=1e-8)
    np.testing.assert_allclose(win.obs, obs, rtol=1e-7, atol=1e-8)


def test_forward_euler_matches_reference_with_the_ball_drive_and_contact():
    """The first-order scheme (time_order = 1); the default second-order one is checked against the reference
    for every kernel, device and precision in tests/test_contract.py."""
    time_order = 1
    eff = Effects.oscillon()
    pt = ParamTable(dict(PAPER_OSCILLON, gamma=[2.5, 3.9], omega=[1.6, 1.2], length=[20.0, 20.0], ic_amp=[0.5, 0.5], ic_width=[2.0, 2.0], ic_depth=[0.2, 0.2]))
    ens = Ensemble(pt, effects=eff, n_cells=32, precision="float64", ic="oscillon", time_order=time_order)
    h0, v0 = ens.state()
    win = ens.advance(3)
    h, v = ens.state()
    obs, hr, vr, steps = run_reference(pt, effects=eff, n_cells=32, initial=(h0, v0), periods=3, time_order=time_order)
    np.testing.assert_array_equal(win.steps, steps)
    np.testing.assert_allclose(h, hr, atol=1e-10)
    np.testing.assert_allclose(win.obs, obs, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("geometry,boundary", GEOMETRIES)
def test_mass_is_conserved_to_roundoff_over_1000_periods(geometry, boundary):
    eff = Effects(**NONLINEAR, geometry=geometry, boundary=boundary)
    pt = ParamTable(dict(omega=[1.6], D1=[0.376], D2=[0.08], B0=[0.1], v0=[2.0], length=[10.0], ic_amp=[0.4], ic_width=[1.5], ic_depth=[0.3], noise=[0.05]))
    ens = Ensemble(pt, effects=eff, n_cells=16, drive="delta", precision="float64", ic="oscillon")
    mass, amp = [], []
    for _ in range(10):
        win = ens.advance(100)
        mass.append(win.obs[0, :, OBS["mass"]])
        amp.append(win.obs[0, :, OBS["amp"]])
    mass = np.concatenate(mass)
    assert win.status[0] == 0
    assert np.all(np.isfinite(mass))
    assert np.ptp(mass) / mass[0] < 1e-12
    assert np.concatenate(amp)[0] > 0.01  # something actually moved


def test_flat_layer_stays_exactly_flat_under_full_physics():
    eff = Effects.oscillon()
    pt = ParamTable(dict(PAPER_OSCILLON, length=[20.0]))
    ens = Ensemble(pt, effects=eff, n_cells=64, precision="float32", ic="flat")
    win = ens.advance(20)
    h, v = ens.state()
    assert np.all(h == 1.0) and np.all(v == 0.0)
    assert np.all(win.obs[0, :, OBS["amp"]] == 0.0)


def test_h_never_negative_with_the_paper_oscillon_parameters():
    eff = Effects.oscillon()
    pt = ParamTable(dict(PAPER_OSCILLON, length=[30.0, 30.0], ic_amp=[1.0, 2.0], ic_width=[1.5, 1.0], ic_depth=[0.5, 0.9], noise=[0.01, 0.05]))
    ens = Ensemble(pt, effects=eff, n_cells=96, precision="float32", ic="oscillon")
    win = ens.advance(30)
    assert np.all(win.status == 0)
    assert np.all(win.obs[:, :, OBS["hmin"]] >= 0.0)
    h, _ = ens.state()
    assert np.all(h >= 0.0) and np.all(np.isfinite(h))


def test_rerun_is_bit_identical():
    eff = Effects.oscillon()
    pt = ParamTable(dict(PAPER_OSCILLON, length=[20.0, 20.0], noise=[0.05, 0.05], ic_amp=[0.5, 0.8]))

    def once():
        ens = Ensemble(pt, effects=eff, n_cells=32, ic="oscillon", seeds=[7, 8])
        w = ens.advance(5)
        return ens.state(), w.obs

    (h1, v1), o1 = once()
    (h2, v2), o2 = once()
    assert np.array_equal(h1, h2) and np.array_equal(v1, v2) and np.array_equal(o1, o2, equal_nan=True)


def test_seed_changes_the_noise_and_is_reproducible():
    pt = ParamTable(dict(noise=[0.1, 0.1, 0.1], length=[10.0] * 3))
    ens = Ensemble(pt, effects=Effects(), n_cells=32, seeds=[1, 2, 1], drive="delta")
    h, _ = ens.state()
    assert np.array_equal(h[0], h[2]) and not np.array_equal(h[0], h[1])
    assert 0.0 < np.ptp(h[0]) <= 0.2


def test_windows_of_different_length_give_the_same_result():
    eff = Effects.oscillon()
    pt = ParamTable(dict(PAPER_OSCILLON, length=[20.0], ic_amp=[0.6]))
    a = Ensemble(pt, effects=eff, n_cells=32, ic="oscillon")
    oa = a.advance(6).obs
    b = Ensemble(pt, effects=eff, n_cells=32, ic="oscillon")
    ob = np.concatenate([b.advance(2).obs, b.advance(4).obs], axis=1)
    assert np.array_equal(a.state()[0], b.state()[0])
    assert np.array_equal(oa, ob, equal_nan=True)


def _generated_source(kernel):
    """The CPU source Warp generates for the kernel's module (no compile: vibsand.sim.warp_setup.generated_source)."""
    from vibsand.sim.warp_setup import generated_source

    return generated_source(kernel)


@pytest.mark.heavy
def test_disabled_effect_is_absent_from_the_generated_code():
    from vibsand.kernels.loop import build_kernels
    from vibsand.kernels.spec import KernelSpec

    full = Effects.oscillon().kernel_flags()
    src_full = _generated_source(build_kernels(KernelSpec(full))[0])
    assert "repose_friction" in src_full and "fluidized_viscosity" in src_full
    for effect, marker in [("repose", "repose_friction"), ("fluidization", "fluidized_viscosity"),
                           ("saturation", "saturated_slope"), ("advection", "velocity_advection"),
                           ("contact", "contact_acceleration"), ("height_diffusion", "height_law")]:
        assert marker in src_full
        src = _generated_source(build_kernels(KernelSpec(full.but(**{effect: False})))[0])
        assert marker not in src, effect
        assert len(src) < len(src_full)


@pytest.mark.parametrize("kernel", ["loop", "tiled"])
def test_unit_exponent_build_drops_pow_and_keeps_the_bits(kernel):
    """With p1 = p2 = 1 for every member (the paper's law) the kernels are built without pow();
    with scalar math they give what the general law's kernels give, bit for bit (vector math
    may vectorise the two builds' exp calls differently: within its own tolerance, tested
    elsewhere); one member with p != 1 keeps the general law."""
    from vibsand.kernels.loop import build_kernels

    eff = Effects.oscillon()
    pt = ParamTable(dict(PAPER_OSCILLON, gamma=[2.5, 3.9], length=[20.0, 20.0], ic_amp=[1.0, 2.0], noise=[0.01, 0.01]))
    unit = Ensemble(pt, effects=eff, n_cells=32, ic="oscillon", kernel=kernel, vector_math=False)
    assert unit.kernel_flags["unit_exponents"]
    general = Ensemble(pt, effects=eff, n_cells=32, ic="oscillon", kernel=kernel, vector_math=False)
    spec = general.spec.but(flags=general.spec.flags.but(unit_exponents=False))
    general.step_kernel = general.kernel_form.build(spec)
    src_unit = _generated_source(build_kernels(unit.spec)[0])
    src_general = _generated_source(build_kernels(spec)[0])
    assert "wp::pow(" in src_general and "wp::pow(" not in src_unit
    wu, wg = unit.advance(3), general.advance(3)
    assert np.all(wu.status == 0) and np.array_equal(wu.steps, wg.steps)
    for a, b in zip(unit.state(), general.state()):
        assert np.array_equal(a, b)
    mixed = ParamTable(dict(PAPER_OSCILLON, p1=[1.0, 1.5], length=[20.0, 20.0]))
    assert not Ensemble(mixed, effects=eff, n_cells=32, kernel=kernel).kernel_flags["unit_exponents"]
    no_law = Effects.from_names([e for e in eff.enabled if e != "height_diffusion"])
    assert not Ensemble(pt, effects=no_law, n_cells=32, kernel=kernel).kernel_flags["unit_exponents"]


def _as_block_form(ens):
    """Swap the CPU build's one-lane tiled kernel for the block form CUDA runs (one lane here)."""
    from vibsand.kernels.tiled import build_tiled_kernel

    ens.step_kernel = build_tiled_kernel(ens.spec.but(one_lane=False, vector_math=False))
    return ens


@pytest.mark.parametrize("form", ["one-lane", "block"])
@pytest.mark.parametrize("geometry,boundary,time_order", [g + (2,) for g in GEOMETRIES] + [("planar", "periodic", 1)])
def test_tiled_kernel_equals_loop_kernel_bit_for_bit_on_cpu(geometry, boundary, time_order, form):
    """Both forms of the tiled kernel (the CPU's vectorisable one and CUDA's block-strided one)
    compute the loop kernel's scheme exactly, with scalar math."""
    eff = Effects.oscillon(geometry=geometry, boundary=boundary)
    pt = ParamTable(dict(PAPER_OSCILLON, gamma=[2.5, 3.9], length=[20.0, 20.0], ic_amp=[1.0, 2.0], noise=[0.01, 0.01]))
    res = {}
    for kernel in ("loop", "tiled"):
        ens = Ensemble(pt, effects=eff, n_cells=32, ic="oscillon", kernel=kernel, time_order=time_order,
                       vector_math=False)
        if kernel == "tiled" and form == "block":
            _as_block_form(ens)
        w = ens.advance(3, snapshot_every=2)
        res[kernel] = (ens.state(), w)
    (hl, vl), wl = res["loop"]
    (ht, vt), wt = res["tiled"]
    assert np.array_equal(hl, ht) and np.array_equal(vl, vt)
    assert np.array_equal(wl.obs, wt.obs, equal_nan=True) and np.array_equal(wl.snap_h, wt.snap_h)
    assert np.array_equal(wl.steps, wt.steps)


@pytest.mark.parametrize("lanes", [4, 8])
@pytest.mark.parametrize("geometry,boundary", GEOMETRIES)
def test_tiled_block_form_with_many_lanes_equals_loop_kernel_on_cpu(geometry, boundary, lanes, monkeypatch):
    """CUDA's block form with 4 and 8 lanes, each owning the cells lane, lane + B, ..., run on
    the CPU as Warp's cooperative fibers (config.enable_cpu_blocks): the loop kernel's bits."""
    import warp as wp

    eff = Effects.oscillon(geometry=geometry, boundary=boundary)
    pt = ParamTable(dict(PAPER_OSCILLON, gamma=[2.5, 3.9], length=[20.0, 20.0], ic_amp=[1.0, 2.0], noise=[0.01, 0.01]))
    ref = Ensemble(pt, effects=eff, n_cells=32, ic="oscillon", kernel="loop")
    wr = ref.advance(3, snapshot_every=2)
    monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)
    monkeypatch.setattr(Ensemble, "launch_block_dim", property(lambda ens: lanes))   # the CPU default is one lane
    ens = _as_block_form(Ensemble(pt, effects=eff, n_cells=32, ic="oscillon", kernel="tiled", vector_math=False))
    w = ens.advance(3, snapshot_every=2)
    assert np.array_equal(ref.state()[0], ens.state()[0]) and np.array_equal(ref.state()[1], ens.state()[1])
    assert np.array_equal(wr.obs, w.obs, equal_nan=True) and np.array_equal(wr.snap_h, w.snap_h)
    assert np.array_equal(wr.steps, w.steps)
    seen = wp.zeros(lanes, dtype=wp.int32, device="cpu")   # and the launch did run `lanes` lanes
    wp.launch_tiled(_lane_probe(), dim=[1], inputs=[seen], block_dim=lanes, device="cpu")
    assert seen.numpy().tolist() == [lanes] * lanes


@functools.cache
def _lane_probe():
    """A kernel whose every lane writes the block size it sees."""
    import warp as wp

    @wp.kernel(enable_backward=False)
    def probe(seen: wp.array(dtype=wp.int32)):
        _m, lane = wp.tid()
        seen[lane] = wp.block_dim()

    return probe


@pytest.mark.parametrize("precision,tol", [("float32", 1e-5), ("float64", 1e-12)])
def test_cpu_vector_math_stays_within_roundoff_of_scalar_math(precision, tol):
    """The one-lane tiled kernel with libmvec's vector exp/pow against the same kernel with
    scalar libm: a few ulp per call, so h after 3 periods agrees to round-off."""
    from vibsand.kernels.tiled import cpu_vector_math_flags

    pt = ParamTable(dict(PAPER_OSCILLON, gamma=[2.5, 3.9], length=[20.0, 20.0], ic_amp=[1.0, 2.0], noise=[0.01, 0.01]))
    out = {}
    for vm in (False, True):
        ens = Ensemble(pt, effects=Effects.oscillon(), n_cells=64, ic="oscillon", kernel="tiled", precision=precision,
                       vector_math=vm)
        flags = ens.step_kernel.module.options.get("cpu_compiler_flags") or ""
        assert ("-fveclib=libmvec" in flags) == (vm and cpu_vector_math_flags() is not None)
        w = ens.advance(3)
        assert np.all(w.status == 0)
        out[vm] = ens.state()[0]
    np.testing.assert_allclose(out[True], out[False], rtol=0, atol=tol)


def test_tiled_cpu_launches_from_threads_equal_a_run_alone():
    """Warp's CPU tile memory is one arena per compiled module: two threads advancing the same
    tiled kernel at once crashed; each launch now runs a copy of its own (cpu_launch_copy),
    and the results are those of one run alone, bit for bit."""
    import threading

    pt = ParamTable(dict(PAPER_OSCILLON, gamma=[2.5, 3.9], length=[20.0, 20.0], ic_amp=[1.0, 2.0], noise=[0.01, 0.01]))
    make = lambda: Ensemble(pt, effects=Effects.oscillon(), n_cells=64, ic="oscillon", kernel="tiled")  # noqa: E731
    alone = make()
    alone.advance(4)
    pair = [make(), make()]
    threads = [threading.Thread(target=e.advance, args=(4,)) for e in pair]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for e in pair:
        assert np.array_equal(e.state()[0], alone.state()[0]) and np.array_equal(e.state()[1], alone.state()[1])


def test_concurrent_cpu_launches_get_tiled_kernel_copies_of_their_own():
    """cpu_launch_copy: a busy copy is never handed out twice; each copy is a module of its own
    (so its own CPU tile-memory pointer) loaded from the one compiled binary (no second compile: no new
    folder in Warp's kernel cache); a lone caller always gets the kernel itself."""

    import warp as wp

    from vibsand.kernels.tiled import cpu_launch_copy

    pt = ParamTable(dict(PAPER_OSCILLON, gamma=[2.5], length=[20.0]))
    k0 = Ensemble(pt, effects=Effects.oscillon(), n_cells=16, kernel="tiled").step_kernel
    cache = lambda: set(os.listdir(wp.config.kernel_cache_dir))  # noqa: E731
    with cpu_launch_copy(k0) as a:
        before = cache()
        with cpu_launch_copy(k0) as b:
            with cpu_launch_copy(k0) as c:
                assert a is k0
                assert len({a.module.name, b.module.name, c.module.name}) == 3
                assert cache() == before and any(k0.module.get_module_identifier(1) in n for n in before)
        with cpu_launch_copy(k0) as b2:
            assert b2 is b             # the lowest free copy comes back
    with cpu_launch_copy(k0) as again:
        assert again is k0


def test_tiled_kernel_refuses_a_grid_its_tiles_cannot_hold_and_auto_falls_back():
    from vibsand.errors import InputError

    pt = ParamTable(dict(PAPER_OSCILLON, gamma=[2.5], length=[20.0]))
    with pytest.raises(InputError, match="numerics.kernel.*tile memory"):
        Ensemble(pt, effects=Effects.oscillon(), n_cells=8192, precision="float64", kernel="tiled")
    assert Ensemble(pt, effects=Effects.oscillon(), n_cells=8192, precision="float64").kernel == "loop"
    assert Ensemble(pt, effects=Effects.oscillon(), n_cells=256).kernel == "tiled"     # where it fits


@pytest.mark.parametrize("n,bd", [(8, 8), (256, 256), (384, 192), (512, 256), (1000, 250), (96, 96)])
def test_default_block_size_divides_the_grid(n, bd):
    from vibsand.sim.forms import default_block_dim

    assert default_block_dim(n) == bd and n % bd == 0


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_cuda_tiled_results_do_not_depend_on_block_size_or_register_cap(device, precision):
    """The launch shape only decides which lane computes which cell (the time step's max is
    exact in any order), and a register cap only spills: bit for bit the same layers. This is
    what lets the default block size and cap be chosen by speed alone (docs/performance.md)."""
    eff = Effects.oscillon()
    pt = ParamTable(dict(PAPER_OSCILLON, gamma=[2.2, 2.5, 3.9], length=[20.0] * 3, ic_amp=[0.5, 1.0, 2.0],
                         noise=[0.01] * 3))
    ref = None
    for bd, cap in ((0, 0), (64, 96), (128, 80), (32, 0), (256, 128)):
        ens = Ensemble(pt, effects=eff, n_cells=256, ic="oscillon", precision=precision, device=device,
                       kernel="tiled", block_dim=bd, max_registers=cap)
        w = ens.advance(3)
        got = (ens.state()[0], ens.state()[1], w.obs)
        if ref is None:
            ref = got
        else:
            for a, b in zip(ref, got):
                assert np.array_equal(a, b, equal_nan=True), (bd, cap)


def test_non_finite_or_negative_initial_state_is_rejected_before_compute():
    from vibsand.errors import InputError

    pt = ParamTable(dict(length=[10.0]))
    h = np.ones((1, 16))
    v = np.zeros((1, 16))
    for bad_h, bad_v in ((np.where(np.arange(16) == 3, np.nan, h), v), (h - 2.0, v), (h, v + np.inf)):
        with pytest.raises(InputError, match="initial"):
            Ensemble(pt, effects=Effects(), n_cells=16, drive="delta", ic="given", initial=(bad_h, bad_v))


def test_perturb_is_seeded_mass_neutral_and_reproducible():
    pt = ParamTable(dict(length=[10.0] * 3))
    a = Ensemble(pt, effects=Effects(), n_cells=32, drive="delta", precision="float64", seeds=[4, 5, 4])
    a.perturb(0.05, salt=2)
    h, _ = a.state()
    assert np.allclose(h.mean(axis=1), 1.0, atol=1e-14)
    assert np.array_equal(h[0], h[2]) and not np.array_equal(h[0], h[1])
    b = Ensemble(pt, effects=Effects(), n_cells=32, drive="delta", precision="float64", seeds=[4, 5, 4])
    b.perturb(0.05, salt=3)
    assert not np.array_equal(b.state()[0][0], h[0])


def test_set_state_replaces_the_state_and_validates_it():
    from vibsand.errors import InputError

    pt = ParamTable(dict(length=[10.0]))
    ens = Ensemble(pt, effects=Effects(boundary="wall"), n_cells=16, drive="delta", precision="float64")
    h = np.linspace(0.5, 1.5, 16)[None]
    v = np.ones((1, 16))
    ens.set_state(h, v)
    h2, v2 = ens.state()
    assert np.array_equal(h2, h) and v2[0, -1] == 0.0 and np.all(v2[0, :-1] == 1.0)
    with pytest.raises(InputError):
        ens.set_state(-h, v)


@pytest.mark.parametrize("bad", [-1, 8, 256, 12.5e3])
def test_register_cap_out_of_range_is_refused_naming_the_field(bad):
    from vibsand.errors import InputError

    with pytest.raises(InputError, match="numerics.max_registers"):
        Ensemble(ParamTable(dict(length=[10.0])), effects=Effects(), n_cells=16, drive="delta", kernel="tiled",
                 max_registers=bad)


def test_cuda_only_build_options_leave_the_cpu_build_and_its_bits_as_they_are():
    """The register cap and fast math are CUDA compile options: on the CPU they are dropped from the spec, so the
    CPU builds (and compiles) no second module for them, and the tiled kernel computes the same bits."""
    pt = ParamTable(dict(PAPER_OSCILLON, gamma=[2.5, 3.9], length=[20.0, 20.0], ic_amp=[1.0, 2.0]))
    out = []
    for opts in ({}, dict(max_registers=96), dict(fast_math=True), dict(max_registers=128, fast_math=True)):
        ens = Ensemble(pt, effects=Effects.oscillon(), n_cells=32, ic="oscillon", kernel="tiled", **opts)
        ens.advance(2)
        out.append((ens.spec, ens.step_kernel, ens.state()[0]))
    for spec, kernel, h in out[1:]:
        assert spec == out[0][0] and kernel is out[0][1] and np.array_equal(h, out[0][2])


def test_run_equals_its_launches_concatenated_bit_for_bit():
    """Ensemble.run(P, periods_per_launch=k) is the same launches as advance(k) by hand, bit for bit."""
    from vibsand.sim.params import PAPER_OSCILLON, ParamTable
    from vibsand.sim.solver import Effects, Ensemble

    pt = ParamTable(dict(PAPER_OSCILLON, gamma=np.array([2.4, 2.6]), length=np.full(2, 20.0), ic_amp=np.full(2, 1.0),
                         noise=np.full(2, 0.01)))
    mk = lambda: Ensemble(pt, effects=Effects.oscillon(), n_cells=32, ic="oscillon")  # noqa: E731
    a = mk().run(7, periods_per_launch=3, snapshot_every=2)
    e = mk()
    ws = [e.advance(3, snapshot_every=2), e.advance(3, snapshot_every=2), e.advance(1, snapshot_every=2)]
    assert np.array_equal(a.periods, np.arange(7)) and a.obs.shape[:2] == (2, 7)
    assert a.obs.tobytes() == np.concatenate([w.obs for w in ws], axis=1).tobytes()
    assert a.snap_h.tobytes() == np.concatenate([w.snap_h for w in ws], axis=1).tobytes()
    assert np.array_equal(a.snap_periods, [1, 3, 5]) and np.array_equal(a.steps, sum(w.steps for w in ws))


def test_run_reports_the_periods_done_after_each_launch_and_its_bits_do_not_depend_on_it():
    from vibsand.sim.params import PAPER_OSCILLON, ParamTable
    from vibsand.sim.solver import Effects, Ensemble

    pt = ParamTable(dict(PAPER_OSCILLON, length=np.full(1, 20.0), ic_amp=np.full(1, 1.0), noise=np.full(1, 0.01)))
    mk = lambda: Ensemble(pt, effects=Effects.oscillon(), n_cells=32, ic="oscillon")  # noqa: E731
    seen = []
    a = mk().run(7, periods_per_launch=3, progress=seen.append)
    assert seen == [3, 6, 7]
    assert a.obs.tobytes() == mk().run(7, periods_per_launch=3).obs.tobytes()

