#!/usr/bin/env python3
"""The solver's bits over form x precision x geometry x scheme, written to one .npz, or two such files compared.

A refactoring of the seam between the solver and its kernels must not change one result bit. Run this script on
the tree before the change and on the tree after it (the older tree by PYTHONPATH, e.g. a `git archive` of the
older commit with its kernels/ linked as vibsand/kernels), then compare the two files:

    python scripts/capture_bits.py capture new.npz
    PYTHONPATH=/tmp/old python scripts/capture_bits.py capture old.npz
    python scripts/capture_bits.py compare old.npz new.npz      # exit 0: every array byte-identical

Each case runs a small ensemble of the paper's oscillon parameters (three members, seeded noise) for a few
periods on the CPU and keeps its final state (h, v), its per-period observations and its step counts. The
chunked form runs with Warp's cooperative CPU blocks. Uses only the solver's public interface, so that trees
before and after a change run the same script.
"""
from __future__ import annotations

import argparse
import itertools
import sys

import numpy as np

from vibsand.cli import argtypes
from vibsand.vocabulary import KERNEL_FORMS as FORMS
from vibsand.vocabulary import PRECISIONS

#: the layer's geometry and boundary pairs (a radial layer has an axis and an outer wall)
GEOMETRIES = (("planar", "periodic"), ("planar", "wall"), ("radial", "wall"))
SCHEMES = (1, 2, 3)


def capture(periods: int = 3, cells: int = 32, *, forms=FORMS, precisions=PRECISIONS, geometries=GEOMETRIES,
            schemes=SCHEMES) -> dict:
    """name -> array for every case (final h, v; observations; steps); the cases are the product of the four
    tuples (geometries as (geometry, boundary) pairs)."""
    import warp as wp

    from vibsand.sim.params import PAPER_OSCILLON, ParamTable
    from vibsand.sim.solver import Effects, Ensemble

    wp.config.enable_cpu_blocks = True            # the chunked form's CPU stand-in
    pt = ParamTable(dict(PAPER_OSCILLON, gamma=[2.2, 2.5, 3.9], length=[20.0] * 3, ic_amp=[0.5, 1.0, 2.0],
                         noise=[0.01] * 3))
    out = {}
    for form, prec, (geo, bc), order in itertools.product(forms, precisions, geometries, schemes):
        name = f"{form}-{prec}-{geo}-{bc}-rk{order}"
        ens = Ensemble(pt, effects=Effects.oscillon(geometry=geo, boundary=bc), n_cells=cells, ic="oscillon",
                       seeds=[1, 2, 3], precision=prec, kernel=form, time_order=order)
        w = ens.advance(periods)
        h, v = ens.state()[:2]
        out[f"{name}/h"], out[f"{name}/v"] = np.asarray(h), np.asarray(v)
        out[f"{name}/obs"], out[f"{name}/steps"] = np.asarray(w.obs), np.asarray(w.steps)
    return out


def _items(text: str) -> list:
    return [x for x in text.split(",") if x]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("capture", help="run every case and write its arrays to OUT.npz")
    c.add_argument("out")
    c.add_argument("--periods", type=int, default=3)
    c.add_argument("--cells", type=int, default=32)
    c.add_argument("--forms", default=",".join(FORMS), help="kernel forms (default: all)")
    c.add_argument("--precisions", default=",".join(PRECISIONS))
    c.add_argument("--geometries", default=",".join(f"{g}-{b}" for g, b in GEOMETRIES),
                   help="GEOMETRY-BOUNDARY pairs (default: all)")
    c.add_argument("--schemes", default=",".join(map(str, SCHEMES)), help="time orders (default: all)")
    d = sub.add_parser("compare", help="compare two captures byte for byte (exit 1 where any array differs)")
    d.add_argument("a")
    d.add_argument("b")
    args = ap.parse_args(argv)
    if args.cmd == "capture":
        forms, precs, geos = _items(args.forms), _items(args.precisions), [tuple(g.split("-", 1)) for g in _items(args.geometries)]
        schemes = _items(args.schemes)
        bad = [f for f in forms if f not in FORMS] + [p for p in precs if p not in PRECISIONS]
        bad += ["-".join(g) for g in geos if g not in GEOMETRIES]
        bad += [x for x in schemes if not x.isdigit() or int(x) not in SCHEMES]
        if bad:
            ap.error(f"not a case: {', '.join(bad)} (forms {FORMS}, precisions {PRECISIONS}, "
                     f"geometries {['-'.join(g) for g in GEOMETRIES]}, schemes {SCHEMES})")
        arrays = capture(args.periods, args.cells, forms=forms, precisions=precs, geometries=geos,
                         schemes=[int(x) for x in schemes])
        np.savez(args.out, **arrays)
        print(f"{len(arrays)} arrays from {len(arrays) // 4} cases -> {args.out}")
        return 0
    # imported here: a capture also runs on trees older than differing_arrays
    from vibsand.io.store import differing_arrays

    with np.load(args.a) as fa, np.load(args.b) as fb:
        a, b = dict(fa), dict(fb)
    bad = differing_arrays(a, b)
    print(f"{len(a)} and {len(b)} arrays; {len(bad)} differ" + "".join(f"\n  {k}" for k in bad))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(argtypes.run_script(main))
