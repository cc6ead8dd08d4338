#!/usr/bin/env python3
"""Stable states just inside a fold curve: seeds for a map of the region it bounds.

A thin example over vibsand.orbit.branch and vibsand.io.orbit_io (docs/oscillons.md, "Existence and
basin maps, and the fold line"): each point of a fold file (`vibsand continue --fold`, or
`scripts/fold_curves.py --fold-file`) is continued in Gamma from its fold by --offset, and the last
stable state of that short branch, above the fold by at least a third of the offset, is kept (a
continuation that runs up the unstable side keeps none). The kept states go into one states file, so
that a scene can start each member from the one nearest its own parameters (`[initial] kind = "state"`,
`select = "nearest"`): a fold state put at a Gamma above its own fold can miss the branch, a state of
the branch itself does not.

    python scripts/inside_seeds.py FOLDS.h5 -o seeds.h5 [--offset 0.012] [--members 0,3,5]
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from vibsand.cli import argtypes
from vibsand.errors import InputError
from vibsand.io.orbit_io import read_fold, write_states
from vibsand.io.states import load_state, resolve
from vibsand.io.store import STATES_FORMAT
from vibsand.orbit.branch import continue_branch
from vibsand.orbit.shoot import Orbit


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folds", help="a fold file in (gamma, X), or a built-in one (radial-oscillon-folds)")
    ap.add_argument("-o", "--output", required=True, help="the states file to write")
    ap.add_argument("--offset", type=argtypes.number_in(0.0, 0.5, lo_open=True), default=0.012,
                    help="how far above each fold in Gamma to continue (default 0.012)")
    ap.add_argument("--members", default="", help="only these points of the fold file, K,K,... (default all)")
    ap.add_argument("--overwrite", action="store_true")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    src = str(resolve(args.folds, "folds"))
    fold = read_fold(src)
    if fold["param"] != "gamma":
        ap.error(f"{args.folds}: a curve in ({fold['param']}, {fold['param2']}); the seeds are continued in gamma")
    n = len(fold["values"])
    try:
        ks = [int(x) for x in args.members.split(",") if x] or list(range(n))
    except ValueError:
        ap.error(f"--members {args.members!r}: not a list of integers")
    if not all(0 <= k < n for k in ks):
        ap.error(f"--members: the fold file has points 0..{n - 1}")
    orbits, U, rows = [], [], []
    for k in ks:
        st = load_state(src, member=k)
        orb = Orbit(st.params, st.effects, st.cells, periods=2, drive=st.drive)
        g0 = st.params["gamma"]
        row = {"member": k, "fold": [g0, st.params[fold["param2"]]], "seed": None}
        try:
            br = continue_branch(orb, orb.pack(st.h, st.v), "gamma", g0 + args.offset, ds=args.offset / 4,
                                 ds_max=args.offset / 2.4, max_points=12)
            pts = [p for p in br.points if p.lam > g0 + args.offset / 3 and p.stable]
            row["stop"] = br.stop_reason
        except InputError as e:   # the start does not converge at its own Gamma: no seed from it
            pts, row["stop"] = [], str(e)
        if pts:
            p = pts[-1]
            orbits.append(orb.with_param("gamma", p.lam))
            U.append(p.u)
            row["seed"] = p.lam
        print(f"point {k}: fold at gamma {g0:.5f}, {fold['param2']} {row['fold'][1]:.5g}: "
              + (f"seed at {row['seed']:.5f}" if pts else f"no stable state above it ({row['stop']})"), flush=True)
        rows.append(row)
    if not U:
        print("no seed found: nothing written")
        return 1
    t = np.array([2.0 * np.pi / o.params["omega"] for o in orbits])   # phase 0, as every state file holds them
    write_states(args.output, fmt=STATES_FORMAT, orbits=orbits, U=np.array(U), t=t, verdicts=["not run"] * len(U),
                 overwrite=args.overwrite, attrs={"source": src})
    print(f"wrote {args.output}: {len(U)} seeds from {len(ks)} fold points")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"folds": src, "offset": args.offset, "points": rows, "seeds": len(U)}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
