"""Registered velocity terms: effects that add one named term to the velocity equation.

    v_t = ... (the built-in terms of docs/model.md) + sum over enabled terms T_k(v, h_x, h, gamma)

A term is evaluated at every moving face, in the kernels (a ``wp.func``) and in the NumPy
reference (a function of arrays), with the face's velocity v, the slope h_x, the face height
h = (h_j + h_{j+1}) / 2 and the contact acceleration gamma(t) of the stage. Registering one is
the whole recipe for such an effect (docs/architecture.md, "How to add an effect"):

    register(VelocityTerm("quadratic_drag", kernel="vibsand.kernels.drag:quadratic_drag",
                          numpy=lambda v, hx, hf, gam, p: -0.3 * v * abs(v),
                          equation="-c v |v|, c = 0.3"))
    Effects(..., terms=("quadratic_drag",))

and the generated kernels of an effect set that does not enable a term contain no trace of it.
This module needs no Warp: a kernel term given as "module:function" is imported only when a
kernel is built.
"""
from __future__ import annotations

import importlib
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from vibsand.vocabulary import EFFECT_NAMES

__all__ = ["VelocityTerm", "register", "unregister", "velocity_term", "registered", "term_kernel"]


@dataclass(frozen=True)
class VelocityTerm:
    """One registered term of the velocity equation.

    name      the effect's name (a Python identifier, not a built-in effect's name)
    kernel    a ``wp.func`` (v, hx, hf, gam, co) -> the term, in the state's precision F
              (co: the member's ``Coefficients``, see ``kernels.step``), or "module:function" naming one
    numpy     (v, hx, hf, gam, p) -> the same term for arrays over faces (p: the member's
              parameters by name, floats; gam: a float)
    equation  the term in words or symbols, for the docs and the run's description
    """

    name: str
    kernel: Any
    numpy: Callable
    equation: str = ""

    def __post_init__(self):
        if not re.fullmatch(r"[a-z][a-z0-9_]*", self.name or ""):
            raise ValueError(f"term name {self.name!r}: lower-case letters, digits and _, starting with a letter")
        if self.name in EFFECT_NAMES:
            raise ValueError(f"term name {self.name!r} is a built-in effect")
        if not callable(self.numpy):
            raise ValueError(f"term {self.name!r}: numpy must be a function")


_TERMS: dict[str, VelocityTerm] = {}


def register(term: VelocityTerm) -> VelocityTerm:
    """Add `term`. A second registration under the same name replaces the first for what is built from then
    on; kernels built before keep the term they were built with (``kernels.spec.Flags.term_defs`` is part of
    their cache key), so a replaced term never leaves a stale kernel in use."""
    if not isinstance(term, VelocityTerm):
        raise TypeError("register takes a VelocityTerm")
    _TERMS[term.name] = term
    return term


def unregister(name: str) -> None:
    """Remove the velocity term `name` from the registry (nothing if it is not there)."""
    _TERMS.pop(name, None)


def registered() -> tuple:
    """The names of the registered terms, in registration order."""
    return tuple(_TERMS)


def velocity_term(name: str) -> VelocityTerm:
    """The registered velocity term `name` (KeyError naming the registered ones otherwise)."""
    try:
        return _TERMS[name]
    except KeyError:
        allowed = ", ".join(_TERMS) or "none registered"
        raise KeyError(f"velocity term {name!r} is not registered (registered: {allowed})") from None


def term_kernel(term: VelocityTerm):
    """The ``wp.func`` of `term` (importing "module:function" if given so)."""
    k = term.kernel
    if isinstance(k, str):
        module, _, func = k.partition(":")
        k = getattr(importlib.import_module(module), func)
    return k
