"""A new effect added by the recipe of docs/architecture.md ("How to add an effect").

The test effect is a quadratic drag, v_t += -B0 v |v|: its kernel term (a wp.func, here in
this file instead of kernels/), its NumPy term and one registry entry. Nothing else is edited,
and it reaches the loop and tiled kernels and the reference, which agree.
"""
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import warp as wp

from vibsand.errors import InputError
from vibsand.sim.params import ParamTable
from vibsand.sim.reference import run_reference
from vibsand.sim.solver import Effects, Ensemble
from vibsand.sim.terms import VelocityTerm, register, registered, unregister

ROOT = Path(__file__).resolve().parents[1]


@wp.func
def quadratic_drag(v: Any, hx: Any, hf: Any, gam: Any, co: Any):
    """-B0 v |v| (the friction coefficient reused as the drag's)."""
    return -co.b0 * v * wp.abs(v)


@pytest.fixture
def drag():
    term = register(VelocityTerm("quadratic_drag", kernel=quadratic_drag, equation="-B0 v |v|",
                                 numpy=lambda v, hx, hf, gam, p: -p["B0"] * v * np.abs(v)))
    yield term
    unregister(term.name)


def _case(n=16):
    pt = ParamTable(dict(omega=[1.6, 1.6], D1=[0.376, 0.3], D2=[0.08, 0.1], B0=[0.1, 0.4], v0=[2.0, 2.5],
                         length=[10.0, 10.0]))
    x = (np.arange(n) + 0.5) / n
    h0 = np.stack([1.0 + 0.1 * np.cos(2 * np.pi * x), 1.0 + 0.2 * np.sin(2 * np.pi * x)])
    v0 = np.stack([0.3 * np.sin(2 * np.pi * x), 0.5 * np.cos(2 * np.pi * x)])
    return pt, h0, v0


def _run(effects, kernel):
    pt, h0, v0 = _case()
    ens = Ensemble(pt, effects=effects, n_cells=h0.shape[1], drive="delta", ic="given", initial=(h0, v0),
                   precision="float64", kernel=kernel, vector_math=False)
    ens.advance(2)
    return np.concatenate(ens.state(), axis=1)


@pytest.mark.parametrize("kernel", ["loop", "tiled"])
def test_a_term_added_by_the_recipe_reaches_the_kernels_and_the_reference(drag, kernel):
    with_drag = Effects(height_diffusion=True, advection=True, terms=("quadratic_drag",))
    without = Effects(height_diffusion=True, advection=True)
    u = _run(with_drag, kernel)
    pt, h0, v0 = _case()
    _, h, v, _ = run_reference(pt, effects=with_drag, n_cells=h0.shape[1], initial=(h0, v0), periods=2,
                               drive="delta")
    assert np.max(np.abs(u - np.concatenate([h, v], axis=1))) < 1e-12
    assert np.max(np.abs(u - _run(without, kernel))) > 1e-3        # the term changes the layer


def test_a_term_is_in_the_generated_code_only_where_its_effect_set_enables_it(drag):
    from vibsand.kernels.loop import build_kernels
    from vibsand.kernels.spec import KernelSpec

    flags = Effects(advection=True).kernel_flags()
    on = build_kernels(KernelSpec(flags.but(terms=("quadratic_drag",)), dtype=wp.float64, n_cells=16))[0]
    off = build_kernels(KernelSpec(flags, dtype=wp.float64, n_cells=16))[0]
    assert "quadratic_drag" in _generated(on) and "quadratic_drag" not in _generated(off)


@wp.func
def double_drag(v: Any, hx: Any, hf: Any, gam: Any, co: Any):
    """-2 B0 v |v|: the same name registered again with another term."""
    return -co.b0 * v * wp.abs(v) * type(v)(2.0)


@pytest.mark.parametrize("kernel", ["loop", "tiled"])
def test_a_term_registered_again_under_its_name_never_runs_the_kernel_built_for_the_first(drag, kernel):
    """An Ensemble built after the name is registered with another term runs that term (the kernels' cache key
    holds the terms themselves, Flags.term_defs, not only their names); registered back, the first term gives
    its own results again, bit for bit."""
    eff = Effects(height_diffusion=True, advection=True, terms=("quadratic_drag",))
    first = _run(eff, kernel)
    try:
        register(VelocityTerm("quadratic_drag", kernel=double_drag, numpy=drag.numpy, equation="-2 B0 v |v|"))
        second = _run(eff, kernel)
    finally:
        register(drag)
    assert np.max(np.abs(second - first)) > 1e-6
    assert np.array_equal(_run(eff, kernel), first)


def _generated(kernel) -> str:
    from vibsand.sim.warp_setup import generated_source

    return generated_source(kernel)


def test_an_unregistered_term_is_refused_by_name():
    assert "no_such_term" not in registered()
    with pytest.raises(InputError, match="effects.terms.*no_such_term.*not a registered velocity term"):
        Effects(terms=("no_such_term",))


def test_a_term_name_may_not_shadow_a_built_in_effect():
    with pytest.raises(ValueError, match="built-in effect"):
        VelocityTerm("repose", kernel=quadratic_drag, numpy=lambda *a: 0.0)


def test_the_recipe_in_docs_architecture_names_the_three_steps():
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    recipe = text[text.index("## How to add an effect"):]
    for step in ("VelocityTerm", "register(", "numpy=", "terms=("):
        assert step in recipe, step
