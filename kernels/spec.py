"""What a kernel is built for: one frozen ``KernelSpec``, the single argument and cache key of every builder.

``Flags`` are the compile-time switches of ``step.build_terms``: one per built-in effect (a False one is
absent from the generated code), the geometry (radial, periodic), the two special builds of the height
law and the metric (``unit_exponents``, ``alpha_metric``) and the names of registered velocity terms.
``KernelSpec`` adds what a form needs besides: the precision, the grid size N, the time scheme (a
``vibsand.sim.tableau`` order) and the form options (CUDA fast math and register cap; the tiled form's
one-lane CPU layout, vector math and barriers; the chunked form's cells per lane). Both are frozen and
hashable, so a builder caches on its spec and two ensembles with equal specs share one compiled kernel.

    spec = KernelSpec(Flags(saturation=True, advection=True), dtype=wp.float64, n_cells=128)
    build_tiled_kernel(spec.but(one_lane=True))
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import warp as wp

from ..sim.tableau import TIME_ORDERS
from ..sim.terms import velocity_term
from ..vocabulary import EFFECT_NAMES

__all__ = ["Flags", "KernelSpec", "FLAG_NAMES"]


def _check_flags(self) -> None:
    for f in dataclasses.fields(self):
        if f.name not in ("terms", "term_defs"):
            object.__setattr__(self, f.name, bool(getattr(self, f.name)))
    object.__setattr__(self, "terms", tuple(self.terms))
    # the registered terms themselves, as registered now: part of the key, so a name registered again with
    # another term gives other flags and another kernel, never the kernel built for the first one
    object.__setattr__(self, "term_defs", tuple(velocity_term(n) for n in self.terms))
    if self.radial and self.periodic:
        raise ValueError("a radial layer has an axis and a wall; it cannot be periodic")
    if self.alpha_metric and not self.radial:
        raise ValueError("alpha_metric is the radial layer's metric exponent; a planar layer has none")


def _asdict(self) -> dict:
    """{name: value} over FLAG_NAMES (what ``Ensemble.kernel_flags`` shows)."""
    return {n: getattr(self, n) for n in FLAG_NAMES}


def _but(self, **changes):
    """These flags with `changes` applied."""
    return dataclasses.replace(self, **changes)


#: The compile-time flags of ``step.build_terms`` (every one False or empty by default), a frozen dataclass whose
#: fields are the built-in effects (``vibsand.vocabulary.EFFECT_NAMES``, defined there once), then radial and
#: periodic (the geometry and boundary; a radial layer has a wall), unit_exponents (every member has p1 = p2 = 1:
#: the height law without pow()), alpha_metric (a radial layer whose members carry their own metric exponent
#: alpha) and terms (names of registered velocity terms, ``vibsand.sim.terms``, in order); term_defs (not an argument)
#: holds those terms as registered when the flags were made.
Flags = dataclasses.make_dataclass(
    "Flags",
    [(n, bool, False) for n in (*EFFECT_NAMES, "radial", "periodic", "unit_exponents", "alpha_metric")]
    + [("terms", tuple, field(default=())), ("term_defs", tuple, field(default=(), init=False, repr=False))],
    frozen=True,
    namespace={"__post_init__": _check_flags, "asdict": _asdict, "but": _but,
               "__doc__": "The compile-time flags of ``step.build_terms``: the effects, radial, periodic, "
                          "unit_exponents, alpha_metric, terms (see ``vibsand.kernels.spec``)."})
Flags.__module__ = __name__

#: the flags' names, the effects first (``vibsand.vocabulary.EFFECT_NAMES``)
FLAG_NAMES = tuple(f.name for f in dataclasses.fields(Flags) if f.name != "term_defs")


@dataclass(frozen=True)
class KernelSpec:
    """Everything a kernel builder needs; the cache key of every builder.

    flags           Flags: the effect set and geometry
    dtype           wp.float32 or wp.float64: the state's precision
    n_cells         N, the cells of the grid (the tiled and chunked forms size their tiles by it)
    time_order      the scheme of ``vibsand.sim.tableau`` (1 forward Euler, 2 Heun, 3 SSP-RK3)
    fast_math       CUDA: approximate division, square root and exp (the CPU build ignores it)
    max_registers   CUDA: a cap on registers per thread (0: the compiler's choice)
    one_lane        tiled form: the one-lane layout of a CPU block (constant-bound, vectorisable loops)
    vector_math     tiled form with one_lane: the CPU build against libmvec
    phase_barriers  tiled form: one barrier a phase (True) or after every element write
    cells_per_lane  chunked form: K cells a lane (0 for the other forms)
    """

    flags: Flags
    dtype: type = wp.float32
    n_cells: int = 256
    time_order: int = 2
    fast_math: bool = False
    max_registers: int = 0
    one_lane: bool = False
    vector_math: bool = False
    phase_barriers: bool = True
    cells_per_lane: int = 0

    def __post_init__(self):
        if not isinstance(self.flags, Flags):
            raise TypeError("KernelSpec.flags must be a Flags")
        if self.dtype not in (wp.float32, wp.float64):
            raise ValueError("dtype must be wp.float32 or wp.float64")
        if int(self.time_order) not in TIME_ORDERS:
            raise ValueError(f"time_order must be one of {TIME_ORDERS}")
        for name in ("n_cells", "time_order", "max_registers", "cells_per_lane"):
            object.__setattr__(self, name, int(getattr(self, name)))
        for name in ("fast_math", "one_lane", "vector_math", "phase_barriers"):
            object.__setattr__(self, name, bool(getattr(self, name)))

    def but(self, **changes) -> KernelSpec:
        """This spec with `changes` applied (e.g. ``spec.but(one_lane=True)``)."""
        return dataclasses.replace(self, **changes)
