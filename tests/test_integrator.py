"""The one integrator (kernels/integrator.py) and the tableau it reads.

* the stage and event loop is written once in Warp and once in NumPy;
* every scheme of vibsand.sim.tableau runs in every kernel form and matches the NumPy reference;
* each scheme converges in dt with the order its tableau claims, measured on the kernels.
"""
import re
from pathlib import Path

import numpy as np
import pytest

from vibsand.sim.params import ParamTable
from vibsand.sim.reference import run_reference
from vibsand.sim.solver import Effects, Ensemble
from vibsand.sim.tableau import TABLEAUS

ROOT = Path(__file__).resolve().parents[1]
SMOOTH = Effects(height_diffusion=True, fluidization=True, advection=True)   # no contact, no stiff repose
SAFETIES = (0.4, 0.2, 0.1)


def test_the_stage_and_event_loop_is_written_once_in_warp_and_once_in_numpy():
    def places(paths, pattern):
        return [p.name for p in paths for _ in re.finditer(pattern, p.read_text(encoding="utf-8"), flags=re.M)]

    kernels = sorted((ROOT / "kernels").glob("*.py"))
    numpy_side = sorted((ROOT / "vibsand").rglob("*.py"))
    event_loop, stage_loop = r"^\s+while t < te", r"^\s+for \w+ in range\((NST|tab\.stages)\)"
    assert places(kernels, event_loop) == ["integrator.py"]
    assert places(kernels, stage_loop) == ["integrator.py"]
    assert places(numpy_side, event_loop) == ["reference.py"]
    assert places(numpy_side, stage_loop) == ["numpy_step.py"]
    # no kernel form keeps a Heun average or a stage count of its own
    for path in kernels:
        src = path.read_text(encoding="utf-8")
        assert "time_order == 2" not in src and "ORDER == 2" not in src, path.name


def _smooth(n=16):
    pt = ParamTable(dict(omega=[1.6], D1=[0.376], D2=[0.08], B0=[0.1], v0=[2.0], length=[10.0]))
    x = (np.arange(n) + 0.5) / n
    h0 = 1.0 + 0.1 * np.cos(2 * np.pi * x) + 0.05 * np.sin(4 * np.pi * x)
    v0 = 0.05 * np.sin(2 * np.pi * (x + 0.5 / n))
    return pt, h0[None], v0[None]


def _kernel_run(kernel, time_order, safety, precision="float64"):
    import warp as wp

    pt, h0, v0 = _smooth()
    kw = {}
    if kernel == "chunked":
        wp.config.enable_cpu_blocks = True
        kw = dict(cells_per_lane=4)
    ens = Ensemble(pt, effects=SMOOTH, n_cells=h0.shape[1], drive="delta", ic="given", initial=(h0, v0),
                   safety=safety, time_order=time_order, precision=precision, kernel=kernel, vector_math=False, **kw)
    win = ens.advance(1)
    h, v = ens.state()
    return np.concatenate([h[0], v[0]]).astype(np.float64), int(win.steps[0])


@pytest.mark.parametrize("kernel", ["loop", "tiled", "chunked"])
def test_ssp_rk3_in_every_kernel_form_matches_the_numpy_reference(kernel):
    pt, h0, v0 = _smooth()
    u, steps = _kernel_run(kernel, 3, 0.4)
    _, h, v, ref_steps = run_reference(pt, effects=SMOOTH, n_cells=h0.shape[1], initial=(h0, v0), periods=1,
                                       drive="delta", safety=0.4, time_order=3)
    assert steps == int(ref_steps[0]) and steps > 10
    assert np.max(np.abs(u - np.concatenate([h[0], v[0]]))) < 1e-13


def test_each_kernel_scheme_converges_in_dt_with_the_order_of_its_tableau():
    # one period of a smooth layer; the "exact" solution of the same grid is SSP-RK3 at safety/8
    exact, _ = _kernel_run("tiled", 3, SAFETIES[-1] / 8)
    for order, tab in TABLEAUS.items():
        runs = [_kernel_run("tiled", order, s) for s in SAFETIES]
        errs = np.array([np.max(np.abs(u - exact)) for u, _ in runs])
        steps = [k for _, k in runs]
        observed = np.log2(errs[:-1] / errs[1:])
        print(f"{tab.name}: steps {steps}, max error {errs}, observed order {observed}")
        assert steps[-1] > 1.8 * steps[-2] > 3.2 * steps[0]          # dt halves with the safety factor
        assert errs[-1] > 1e5 * np.finfo(float).eps                  # a time error, far above round-off
        assert np.all(np.abs(observed - tab.order) < 0.3), (tab.name, observed)


@pytest.mark.heavy
def test_ssp_rk3_in_float32_stays_as_close_to_float64_as_heun():
    """The blend ue + a (u0 - ue) keeps its weights summing to 1 in float32 (the rounded 1/3 and
    2/3 of a u0 + (1 - a) ue do not, and the layer drifts: 40x the error after 50 periods)."""
    from vibsand.sim.params import PAPER_OSCILLON

    pt = ParamTable(dict(PAPER_OSCILLON, length=[40.0], ic_amp=[1.0], ic_width=[2.0], ic_depth=[0.5]))

    def final(order, precision):
        ens = Ensemble(pt, effects=Effects.oscillon(), n_cells=256, precision=precision, safety=0.5,
                       time_order=order, ic="oscillon", vector_math=False)
        ens.advance(30)
        return ens.state()[0][0].astype(np.float64)

    drift = {order: np.max(np.abs(final(order, "float32") - final(order, "float64"))) for order in (2, 3)}
    print("float32 - float64 after 30 periods:", drift)
    assert drift[3] < 3.0 * drift[2]
