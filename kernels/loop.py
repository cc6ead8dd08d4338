"""Per-member loop kernel: one thread advances one layer, kept in rows of device memory.

The fallback where a layer's tiles do not fit a block's shared memory. It is the one-lane
walk of ``walk.py`` over rows of device arrays (the state h, v and a per-member scratch of
``integrator.N_SCRATCH`` rows), run by the integrator of ``integrator.py``; its arithmetic is
the tiled kernel's, bit for bit.
"""
import functools

from .integrator import build_advance
from .spec import KernelSpec
from .step import build_terms
from .walk import build_walk_form


@functools.cache
def build_kernels(spec: KernelSpec):
    """Return (advance, init): the per-member loop kernels for one ``KernelSpec`` (its flags, precision,
    grid size N, time scheme and fast_math; the tiled and chunked options are not read).

    time_order: the scheme of ``vibsand.sim.tableau`` (1 forward Euler, 2 Heun, 3 SSP-RK3).
    fast_math compiles the CUDA code with approximate division, square root and exp
    (nvcc --use_fast_math); the CPU build ignores it. unit_exponents (see
    ``step.build_terms``) removes the general height law's pow(). A flag that is False
    removes its term from the generated code. Cached on the spec, so members that share
    an effect set share one compiled kernel.

    Launch advance with ``wp.launch(advance, dim=(M, 1), ...)`` and a scratch array of shape
    (M, N_SCRATCH, N); init (the seeded initial condition) with ``dim=M``.
    """
    form = build_walk_form(flags=spec.flags, dtype=spec.dtype, n_cells=spec.n_cells, storage="rows", one_lane=True)
    advance = build_advance(form, flags=spec.flags, dtype=spec.dtype, time_order=spec.time_order,
                            module_options={"fast_math": spec.fast_math}, name="advance_loop")
    return advance, build_terms(spec.flags, spec.dtype)["init"]
