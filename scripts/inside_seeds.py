#!/usr/bin/env python3
"""Stable states just inside a fold curve: seeds for a map of the region it bounds.

A thin example over vibsand.orbit.branch and vibsand.io.orbit_io (docs/oscillons.md, "Existence and
basin maps, and the fold line"): each point of a fold file (`vibsand continue --fold`, or
`scripts/fold_curves.py --fold-file`) is continued in Gamma from its fold by --offset, at the
mid-flight strobe phase the fold was solved at (vibsand.orbit.fold.MID_FLIGHT), starting from the fold
state itself (no Newton at the fold, where its matrix is singular). At a fold the branch's tangent is
the null vector, and its sign picks one of the two sides: where the first side's last state is not
stable, the other side is followed. The last stable state, above the fold by at least a third of the
offset, is kept at that mid-flight phase; with --keep-folds a point with none keeps its fold state
(where the curve runs along Gamma, its fold is one in the other parameter, and a branch in Gamma from
it runs along the curve). The kept states go into one states file, so that a scene can start each
member from the one nearest its own parameters (`[initial] kind = "state"`, `select = "nearest"`): a
fold state put at a Gamma above its own fold can miss the branch, a state of the branch itself does not.
The states stay at mid-flight because a scene samples at phase 0, and near Gamma 2.975 the ball lands
at phase 0: a state stored there is from before the landing on one side of that Gamma and after it on
the other. A scene carries each member's seed from mid-flight to its own phase under its own
parameters (vibsand.scan.runner.carry_to_phase), landing included.

    python scripts/inside_seeds.py FOLDS.h5 -o seeds.h5 [--offset 0.012] [--members 0,3,5] [--keep-folds]
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from vibsand.cli import argtypes
from vibsand.errors import InputError
from vibsand.io.orbit_io import read_fold, write_states
from vibsand.io.states import load_state, resolve
from vibsand.io.store import STATES_FORMAT
from vibsand.orbit.branch import continue_branch
from vibsand.orbit.fold import MID_FLIGHT
from vibsand.orbit.shoot import Orbit
from vibsand.sim import machine


def stable_side(orb, u, g0, offset):
    """The last stable state of the branch in Gamma from the fold state u of `orb` (at its strobe phase),
    above g0 + offset / 3: (gamma, state, the branch's stop reason, sides tried), or (None, None, ...)."""
    orient, reasons = None, []
    for side in (1, 2):
        try:
            br = continue_branch(orb, u, "gamma", g0 + offset, ds=offset / 4, ds_max=offset / 2.4, max_points=12,
                                 converged=True, orient=orient)
        except InputError as e:      # the map is not differentiable at the fold state: no branch from it
            reasons.append(str(e))
            break
        reasons.append(br.stop_reason)
        pts = [p for p in br.points if p.lam > g0 + offset / 3 and p.stable]
        if pts:
            return pts[-1].lam, pts[-1].u, "; ".join(reasons), side
        orient = -br.points[0].tangent[:-1]     # the other side of the fold
    return None, None, "; ".join(reasons), side


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folds", help="a fold file in (gamma, X), or a built-in one (radial-oscillon-folds)")
    ap.add_argument("-o", "--output", required=True, help="the states file to write")
    ap.add_argument("--offset", type=argtypes.number_in(0.0, 0.5, lo_open=True), default=0.012,
                    help="how far above each fold in Gamma to continue (default 0.012)")
    ap.add_argument("--members", default="", help="only these points of the fold file, K,K,... (default all)")
    ap.add_argument("--keep-folds", action="store_true",
                    help="keep a point's fold state where no stable state above it was found")
    ap.add_argument("--device", default="cpu", type=argtypes.device())
    ap.add_argument("--overwrite", action="store_true")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    argtypes.require_device(ap, args.device)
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
    t0 = time.perf_counter()
    for k in ks:
        st = load_state(src, member=k)
        orb = Orbit(st.params, st.effects, st.cells, periods=2, drive=st.drive, device=args.device,
                    strobe_phase=st.phase)
        g0 = st.params["gamma"]
        row = {"member": k, "fold": [g0, st.params[fold["param2"]]], "seed": None}
        u = orb.pack(st.h, st.v)
        um, orb_m = orb.shift(u[None], MID_FLIGHT)
        g, us, row["stop"], row["sides"] = stable_side(orb_m, um[0], g0, args.offset)
        if g is not None:
            orbits.append(orb_m.with_param("gamma", g))
            U.append(us)
            row["seed"] = g
        elif args.keep_folds:
            orbits.append(orb_m)
            U.append(um[0])
            row["seed"] = "fold"
        print(f"point {k}: fold at gamma {g0:.5f}, {fold['param2']} {row['fold'][1]:.5g}: "
              + (f"seed at {g:.5f} (side {row['sides']})" if g is not None else
                 f"no stable state above it ({row['stop']})" + ("; its fold state kept" if args.keep_folds else "")),
              flush=True)
        rows.append(row)
    if not U:
        print("no seed found: nothing written")
        return 1
    t = np.array([(1.0 + MID_FLIGHT) * 2.0 * np.pi / o.params["omega"] for o in orbits])   # at mid-flight
    write_states(args.output, fmt=STATES_FORMAT, orbits=orbits, U=np.array(U), t=t, verdicts=["not run"] * len(U),
                 overwrite=args.overwrite, attrs={"source": src})
    found = sum(isinstance(r["seed"], float) for r in rows)
    print(f"wrote {args.output}: {len(U)} seeds from {len(ks)} fold points ({found} stable states above their fold)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"machine": machine.describe(args.device), "folds": src, "offset": args.offset, "points": rows,
                   "seeds": len(U), "stable_above": found, "wall_s": time.perf_counter() - t0}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(argtypes.run_script(main))
