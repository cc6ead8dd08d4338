"""What every kernel promises, written once and run for each kernel ("loop", "tiled", "chunked") on each
device (cpu, and cuda:0, skipped cleanly without CUDA) in each precision (float32, float64):

* an invalid member is frozen and reported, and the other members are untouched;
* a member of a batch equals the same member run alone, bit for bit, and a rerun is bit-identical;
* the kernel agrees with the NumPy reference (vibsand.sim.reference.run_reference) to round-off;
* on CUDA, the kernel agrees with the CPU's loop kernel to the stated tolerance;
* a radial layer's metric exponent alpha (vibsand.sim.metric): alpha = 0 is the planar wall layer
  bit for bit, and the alpha build at alpha = 1 is the disk's kernel to round-off.

Every case runs the paper's oscillon physics on N = 32 cells (the chunked kernel on the CPU as Warp's
cooperative fibers), so that its builds are those the other solver tests compile too: a Warp build,
not the few periods run, is what a case costs.
"""
import numpy as np
import pytest
from support import cuda_available

from vibsand.kernels.observe import OBS
from vibsand.sim.params import PAPER_OSCILLON, ParamTable
from vibsand.sim.reference import run_reference
from vibsand.sim.solver import Effects, Ensemble

KERNELS = ["loop", "tiled", "chunked"]
# the chunked kernel's builds are test_chunked.py's (heavy): its cases are left out by -m "not heavy" too
KERNEL_PARAMS = ["loop", "tiled", pytest.param("chunked", marks=pytest.mark.heavy)]
DEVICES = ["cpu", "cuda:0"]
PRECISIONS = ["float32", "float64"]
N = 32
# |h_CUDA - h_CPU| after 5 periods (docs/reliability.md): 1e-9 in float64; in float32 the chunked
# kernel's stated agreement with the tiled one on CUDA, 2e-5 (measured: one ulp, 1.2e-7)
CUDA_TOL = {"float64": 1e-9, "float32": 2e-5}
# |h - h_reference| after 3 periods on the CPU: the same operations in another order, and float32's
# rounding against the float64 reference (measured: 3e-16 and 3.4e-8)
REF_TOL = {"float64": 1e-10, "float32": 1e-6}


@pytest.fixture(params=DEVICES)
def device(request):
    if request.param.startswith("cuda") and not cuda_available():
        pytest.skip("no CUDA device")
    return request.param


@pytest.fixture(params=KERNEL_PARAMS)
def kernel(request, device, monkeypatch):
    if request.param == "chunked" and device == "cpu":
        import warp as wp

        monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)   # the chunked kernel's lanes as CPU fibers
    return request.param


@pytest.fixture(params=PRECISIONS)
def precision(request):
    return request.param


def oscillon(**cols):
    """The paper's oscillon physics with `cols` (equal-length lists) varying over the members."""
    m = len(next(iter(cols.values())))
    return ParamTable(dict(PAPER_OSCILLON, **{"length": [20.0] * m, **cols}))


def random_members(m, *, seed):
    rng = np.random.default_rng(seed)
    return oscillon(gamma=rng.uniform(2.0, 4.0, m), omega=rng.uniform(1.2, 2.0, m), ic_amp=rng.uniform(0.2, 1.5, m),
                    noise=np.full(m, 0.02))


def ensemble(pt, kernel, device, precision, **kw):
    return Ensemble(pt, effects=Effects.oscillon(), n_cells=N, ic=kw.pop("ic", "oscillon"), kernel=kernel,
                    device=device, precision=precision, **kw)


def test_an_invalid_member_is_frozen_and_the_others_are_untouched(kernel, device, precision):
    # the limiter keeps even an unsaturated, linearly unstable layer bounded, so poison one
    # member's state with a NaN on the device: it must be frozen and reported, the other untouched
    pt = oscillon(gamma=[2.5, 2.8], length=[10.0, 10.0])
    rng = np.random.default_rng(3)
    h0 = 1.0 + 0.2 * rng.random((2, N))
    v0 = 0.2 * rng.standard_normal((2, N))
    ens = ensemble(pt, kernel, device, precision, ic="given", initial=(h0, v0))
    assert ens.kernel == kernel
    v_bad = v0.astype(ens.np_dtype)
    v_bad[0, 7] = np.nan
    ens.v.assign(v_bad)
    alone = ensemble(pt.take([1]), kernel, device, precision, ic="given", initial=(h0[1:], v0[1:]))
    w = ens.advance(5)
    wa = alone.advance(5)
    assert w.status[0] != 0 and w.status[1] == 0
    assert np.all(np.isnan(w.obs[0, 1:, 1]))            # frozen: no later samples
    assert np.array_equal(ens.state()[0][1], alone.state()[0][0])
    assert np.array_equal(w.obs[1], wa.obs[0], equal_nan=True)


def test_a_member_of_a_batch_equals_the_member_alone_bit_for_bit(kernel, device, precision):
    """33 members (more than a warp): the first, a middle and the last one, each run alone; and the
    whole batch again."""
    m = 33
    pt = random_members(m, seed=9)
    seeds = np.arange(m) + 11
    batch = ensemble(pt, kernel, device, precision, seeds=seeds)
    wb = batch.advance(4)
    for k in (0, 17, 32):
        alone = ensemble(pt.take([k]), kernel, device, precision, seeds=seeds[[k]])
        wa = alone.advance(4)
        assert np.array_equal(alone.state()[0][0], batch.state()[0][k])
        assert np.array_equal(alone.state()[1][0], batch.state()[1][k])
        assert np.array_equal(wa.obs[0], wb.obs[k], equal_nan=True)
    again = ensemble(pt, kernel, device, precision, seeds=seeds)
    assert np.array_equal(again.advance(4).obs, wb.obs, equal_nan=True)
    assert np.array_equal(again.state()[0], batch.state()[0])


def test_the_kernel_agrees_with_the_numpy_reference(kernel, device, precision):
    """The ball drive and contact: the same steps, and h and the samples to round-off (plus the CPU-CUDA
    tolerance on CUDA)."""
    pt = oscillon(gamma=[2.5, 3.9], omega=[1.6, 1.2], ic_amp=[0.5, 0.5], ic_width=[2.0, 2.0], ic_depth=[0.2, 0.2])
    ens = ensemble(pt, kernel, device, precision)
    h0, v0 = ens.state()
    win = ens.advance(3)
    h, v = ens.state()
    obs, hr, vr, steps = run_reference(pt, effects=Effects.oscillon(), n_cells=N, initial=(h0, v0), periods=3)
    tol = REF_TOL[precision] + (CUDA_TOL[precision] if device != "cpu" else 0.0)
    np.testing.assert_array_equal(win.steps, steps)
    np.testing.assert_allclose(h, hr, rtol=0, atol=tol)
    np.testing.assert_allclose(v, vr, rtol=0, atol=10 * tol)
    # a periodic layer's centre is a place modulo its length: a flat layer's may sit at 0 or at L
    c, length = OBS["center"], pt["length"][:, None]
    got = win.obs.copy()
    got[:, :, c] = obs[:, :, c] + (got[:, :, c] - obs[:, :, c] + length / 2) % length - length / 2
    np.testing.assert_allclose(got, obs, rtol=100 * tol, atol=tol)


@pytest.mark.parametrize("cuda_kernel", KERNEL_PARAMS)
def test_cuda_agrees_with_the_cpu_loop_kernel_to_the_stated_tolerance(cuda_kernel, precision):
    """Differing only by the order of a few float ops and libm vs CUDA math: h and the amplitude
    after 5 periods within CUDA_TOL of the CPU's loop kernel."""
    if not cuda_available():
        pytest.skip("no CUDA device")
    pt = oscillon(gamma=[2.5, 3.9, 2.2], ic_amp=[1.0, 2.0, 0.5], noise=[0.01] * 3)
    cpu = ensemble(pt, "loop", "cpu", precision)
    o_cpu = cpu.advance(5).obs
    gpu = ensemble(pt, cuda_kernel, "cuda:0", precision)
    o_gpu = gpu.advance(5).obs
    np.testing.assert_allclose(gpu.state()[0], cpu.state()[0], rtol=0, atol=CUDA_TOL[precision])
    np.testing.assert_allclose(o_gpu[:, :, OBS["amp"]], o_cpu[:, :, OBS["amp"]], rtol=0, atol=CUDA_TOL[precision])


def radial_members(**cols):
    """Three radial-oscillon members (the oscillon IC at r = 0, seeded noise) with `cols`."""
    from vibsand.sim.params import RADIAL_OSCILLON

    base = ParamTable({k: np.full(3, v) for k, v in dict(RADIAL_OSCILLON, ic_center=0.0).items()})
    return base.with_columns(gamma=np.array([2.6, 3.1, 3.5]),
                             **{k: np.broadcast_to(np.asarray(v, float), (3,)) for k, v in cols.items()})


def run_geometry(pt, geometry, kernel, device, precision, periods=6):
    ens = Ensemble(pt, effects=Effects.oscillon(geometry=geometry, boundary="wall"), n_cells=N, kernel=kernel,
                   device=device, precision=precision, seeds=np.arange(pt.size))
    win = ens.run(periods)
    return ens, win


# On CUDA the GPU compiler fuses multiply-adds differently in the alpha build and the planar one: after 6 periods
# on an NVIDIA H100 80GB HBM3 (float64) |dh| 2.2e-16 (chunked; 0 loop, tiled), |dv| 1.2e-18 (|v| <= 2.7e-4), the
# samples 2.3e-14, the steps equal; float32 gave equal bits there. The bounds: (h, v, samples), float32 scaled
# by the ratio of the two precisions' epsilons.
ALPHA_ZERO_CUDA_TOL = {"float64": (1e-15, 1e-16, 1e-13), "float32": (5e-7, 5e-8, 5e-5)}


def test_alpha_zero_is_the_planar_wall_layer_bit_for_bit_on_the_cpu_and_to_round_off_on_cuda(kernel, device, precision):
    """alpha = 0 in a radial layer: the same steps, states and samples as a planar layer on [0, R] with
    walls whose IC is centred at x = 0 (on the CPU bit for bit; on CUDA the same steps and the rest within
    ALPHA_ZERO_CUDA_TOL, a few units in the last place)."""
    a, wa = run_geometry(radial_members(alpha=0.0), "radial", kernel, device, precision)
    b, wb = run_geometry(radial_members(), "planar", kernel, device, precision)
    assert a.kernel_flags["alpha_metric"] and not b.kernel_flags["radial"]
    assert np.array_equal(wa.steps, wb.steps)
    (ha, va), (hb, vb) = a.state(), b.state()
    if device == "cpu":
        assert np.array_equal(ha, hb) and np.array_equal(va, vb)
        assert np.array_equal(wa.obs, wb.obs, equal_nan=True)
        return
    th, tv, to = ALPHA_ZERO_CUDA_TOL[precision]
    np.testing.assert_allclose(ha, hb, rtol=0, atol=th)
    np.testing.assert_allclose(va, vb, rtol=0, atol=tv)
    assert np.array_equal(np.isnan(wa.obs), np.isnan(wb.obs))
    np.testing.assert_allclose(np.nan_to_num(wa.obs), np.nan_to_num(wb.obs), rtol=0, atol=to)


# |h_alpha-build - h_disk| after 6 periods at alpha = 1 (measured on the CPU: 4.6e-14, 6.0e-8; on an NVIDIA
# H100 80GB HBM3 4.6e-14 in float64, and in float32 0 (loop, tiled) and 6.0e-8 (chunked))
ALPHA_ONE_TOL = {"float64": 1e-12, "float32": 1e-6}


def test_the_alpha_build_at_alpha_one_is_the_disk_kernel_to_round_off(kernel, device, precision):
    """Members with alpha = 1 run the disk's own kernel (no pow()); beside a member with alpha = 0.5 they
    run the alpha build, whose pow() changes last bits only: the same steps, h within ALPHA_ONE_TOL (on the
    CPU not equal, which shows the other build ran; on CUDA float32 it may give the disk's bits)."""
    a, wa = run_geometry(radial_members(), "radial", kernel, device, precision)
    b, wb = run_geometry(radial_members(alpha=[1.0, 1.0, 0.5]), "radial", kernel, device, precision)
    assert not a.kernel_flags["alpha_metric"] and b.kernel_flags["alpha_metric"]
    assert np.array_equal(wa.steps[:2], wb.steps[:2])
    diff = np.abs(a.state()[0][:2] - b.state()[0][:2]).max()
    assert diff < ALPHA_ONE_TOL[precision]
    assert diff > 0 or (device != "cpu" and precision == "float32")
