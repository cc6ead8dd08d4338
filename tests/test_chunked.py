"""The chunked kernel (kernels/chunked.py): each lane's cells in registers, the same scheme.

On the CPU it runs as cooperative fibers (Warp's ``config.enable_cpu_blocks``), so the lane
logic (the chunk edges, the wrap, the walls) is checked bit for bit against the loop kernel
here; on CUDA against the tiled kernel. A batch member equal to itself alone and an invalid member
frozen, on every device and in both precisions, are in tests/test_contract.py."""
import numpy as np
import pytest

from vibsand.errors import InputError
from vibsand.sim.params import PAPER_OSCILLON, ParamTable
from vibsand.sim.solver import Effects, Ensemble

pytestmark = pytest.mark.heavy  # compiles kernels or runs whole scripts/scenes: left out by -m "not heavy"

GEOMETRIES = [("planar", "periodic", 2), ("planar", "wall", 2), ("radial", "wall", 2), ("planar", "periodic", 1)]


def oscillon_pair():
    return ParamTable(dict(PAPER_OSCILLON, gamma=[2.5, 3.9], length=[20.0, 20.0], ic_amp=[1.0, 2.0], noise=[0.01, 0.01]))


def run(pt, eff, *, kernel, periods=3, **kw):
    ens = Ensemble(pt, effects=eff, n_cells=kw.pop("n_cells", 32), ic=kw.pop("ic", "oscillon"), kernel=kernel, **kw)
    w = ens.advance(periods, snapshot_every=2)
    return ens, w


@pytest.mark.parametrize("cells_per_lane", [2, 4, 8])
@pytest.mark.parametrize("geometry,boundary,time_order", GEOMETRIES)
def test_chunked_kernel_equals_loop_kernel_bit_for_bit_on_cpu(cpu_blocks, geometry, boundary, time_order,
                                                              cells_per_lane):
    """Every lane count from 16 lanes of 2 cells to 4 lanes of 8: the chunk edges, the periodic
    wrap and the walls give the loop kernel's layers, samples, snapshots and step counts exactly."""
    eff = Effects.oscillon(geometry=geometry, boundary=boundary)
    ref, wr = run(oscillon_pair(), eff, kernel="loop", time_order=time_order)
    ens, w = run(oscillon_pair(), eff, kernel="chunked", time_order=time_order, cells_per_lane=cells_per_lane)
    assert ens.launch_block_dim == 32 // cells_per_lane
    for a, b in zip(ref.state(), ens.state()):
        assert np.array_equal(a, b)
    assert np.array_equal(wr.obs, w.obs, equal_nan=True)
    assert np.array_equal(wr.snap_h, w.snap_h) and np.array_equal(wr.snap_v, w.snap_v)
    assert np.array_equal(wr.steps, w.steps) and np.all(w.status == 0)


def test_chunked_kernel_without_cooperative_cpu_blocks_is_refused_naming_the_field():
    import warp as wp

    assert not wp.config.enable_cpu_blocks
    with pytest.raises(InputError, match="numerics.kernel"):
        Ensemble(oscillon_pair(), effects=Effects.oscillon(), n_cells=32, kernel="chunked")


@pytest.mark.parametrize("bad", [1, 3, 64, 33])
def test_cells_per_lane_that_does_not_split_the_grid_is_refused_naming_the_field(cpu_blocks, bad):
    with pytest.raises(InputError, match="numerics.cells_per_lane"):
        Ensemble(oscillon_pair(), effects=Effects.oscillon(), n_cells=32, kernel="chunked", cells_per_lane=bad)


@pytest.mark.parametrize("precision,tol", [("float64", 1e-12), ("float32", 2e-5)])
def test_cuda_chunked_kernel_agrees_with_the_tiled_kernel(device, precision, tol):
    """The same per-cell functions in another arrangement: on CUDA the compiler may contract
    them differently, so agreement is to round-off (documented: 1e-12 in float64 after 5
    periods, 2e-5 in float32), at every lane count and register cap tried."""
    eff = Effects.oscillon()
    pt = ParamTable(dict(PAPER_OSCILLON, gamma=[2.2, 2.5, 3.9], length=[20.0] * 3, ic_amp=[0.5, 1.0, 2.0],
                         noise=[0.01] * 3))
    ref, wr = run(pt, eff, kernel="tiled", n_cells=256, periods=5, device=device, precision=precision)
    for k, cap in ((2, 0), (4, 0), (8, 0), (16, 0), (4, 96), (8, 128)):
        ens, w = run(pt, eff, kernel="chunked", n_cells=256, periods=5, device=device, precision=precision,
                     cells_per_lane=k, max_registers=cap)
        assert np.all(w.status == 0), (k, cap)
        np.testing.assert_allclose(ens.state()[0], ref.state()[0], atol=tol, err_msg=f"K={k} cap={cap}")
        np.testing.assert_allclose(w.obs[:, :, 1], wr.obs[:, :, 1], atol=tol, err_msg=f"K={k} cap={cap}")


@pytest.mark.parametrize("n,k", [(512, 16), (256, 8), (1024, 16), (128, 4), (64, 2), (32, 2), (48, 2), (96, 2),
                                 (2048, 16), (31, 0), (4096, 16), (6, 2)])
def test_default_cells_per_lane_is_the_widest_chunk_that_leaves_a_whole_warp(n, k):
    from vibsand.sim.forms import default_cells_per_lane

    got = default_cells_per_lane(n)
    assert got == k
    if got:
        assert n % got == 0 and n // got <= 1024
