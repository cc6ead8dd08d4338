"""`vibsand shoot` and `vibsand continue`: periodic states, their stability and their branches.

    vibsand shoot FILE.h5 --member K [--periods 2] [-o OUT.h5 [--overwrite]] [--json]
    vibsand continue FILE.h5 --member K --param NAME --to VALUE [--step DS] -o BRANCH.h5 [--overwrite] [--json]
    vibsand continue BRANCH.h5 [--member K] --fold --param NAME --param2 NAME2 --to2 VALUE [-o FOLD.h5 [--overwrite]]
                     [--json]

FILE.h5 is any file of states: a `vibsand run` output (the member's final state), a shoot
output, a branch file (one member per branch point), or a built-in state name such as
``radial-oscillon``. The method is in ``vibsand.orbit.shoot`` and ``vibsand.orbit.branch``; the output
layout in ``vibsand.io.orbit_io``. With ``--fold`` (or ``--fold period-doubling``), `continue`
follows the curve of folds through a fold of a branch in two parameters (``vibsand.orbit.fold``):
from a branch file without --member it starts at the branch's first fold, else from the
member's state, which must lie near one.
"""
from __future__ import annotations

import argparse
import json
import sys

from vibsand.cli.libs import api
from vibsand.errors import InputError
from vibsand.vocabulary import CONTINUABLE, CURVE_PARAMS  # not vibsand.orbit: `vibsand --help` stays light


def register(sub) -> None:
    """Add the `shoot` and `continue` commands' parsers to the subparsers `sub`."""
    common = dict(formatter_class=argparse.RawDescriptionHelpFormatter)
    p = sub.add_parser("shoot", help="Newton's method for a periodic state, and its Floquet multipliers",
                       description="Converge the periodic state of the p-period stroboscopic map from a stored "
                                   "state (Newton's method in float64, the Jacobian as one ensemble launch), and "
                                   "report its Floquet multipliers and stability.", **common)
    _source_args(p)
    p.add_argument("--tol", type=float, default=1e-10, help="relative residual ||P^p(u) - u|| / ||u|| (default 1e-10)")
    p.add_argument("--max-iter", type=int, default=12, help="Newton iterations at most (default 12)")
    p.add_argument("-o", "--output", default=None, help="write the periodic state and its multipliers (HDF5)")
    p.set_defaults(func=cmd_shoot)
    c = sub.add_parser("continue", help="pseudo-arclength continuation of a periodic state in one parameter",
                       description="Follow a periodic state in one parameter (around folds), with its stability, "
                                   "and locate folds and period doublings.", **common)
    _source_args(c)
    c.add_argument("--param", required=True, help="the parameter: " + ", ".join(CONTINUABLE))
    c.add_argument("--to", type=float, default=None, help="continue until the parameter reaches this value")
    c.add_argument("--step", type=float, default=0.02, help="first arclength step (default 0.02)")
    c.add_argument("--max-step", type=float, default=0.1, help="largest arclength step (default 0.1)")
    c.add_argument("--max-points", type=int, default=200, help="branch points at most (default 200)")
    c.add_argument("-o", "--output", default=None, help="branch or fold file (HDF5; `vibsand plot` draws it); required "
                                                        "without --fold")
    c.add_argument("--fold", nargs="?", const="fold", default=None, choices=("fold", "period-doubling"),
                   help="follow the curve of folds (or period doublings) in (--param, --param2) instead")
    c.add_argument("--param2", default=None, help="with --fold: the second parameter (" + ", ".join(CURVE_PARAMS) + ")")
    c.add_argument("--to2", type=float, default=None, help="with --fold: follow the curve until --param2 reaches this value")
    c.add_argument("--min-step", type=float, default=2e-3, help="with --fold: the smallest arclength step; the curve "
                                                                "ends where Newton fails there (default 2e-3)")
    c.set_defaults(func=cmd_continue)


def _source_args(p) -> None:
    p.add_argument("file", metavar="FILE.h5", help="a file of states (run output, shoot or branch file) or a built-in "
                                                  "state name (radial-oscillon)")
    p.add_argument("--member", type=int, default=None, help="the member whose final state starts (default 0)")
    p.add_argument("--select", default=None, help="instead of --member: the first member with this verdict, e.g. oscillon")
    p.add_argument("--periods", type=int, default=2, help="p, drive periods of the orbit (default 2)")
    p.add_argument("--device", default="cpu", help="Warp device of the launches (default cpu)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    p.add_argument("--overwrite", action="store_true", help="replace an existing -o file (never FILE.h5 itself, "
                                                            "never a file another process is writing)")


def _say(args, msg: str) -> None:
    if not args.quiet:
        print(msg, file=sys.stderr if args.json else sys.stdout, flush=True)


def _source(args):
    """The shared arguments of vibsand.shoot / continue_branch / fold_curve from the parsed options."""
    return dict(member=args.member, select=args.select, periods=args.periods, device=args.device,
                out=args.output, overwrite=args.overwrite, log=lambda m: _say(args, m))


def cmd_shoot(args) -> int:
    """`vibsand shoot`: vibsand.shoot, printed."""
    shot = api.shoot(args.file, tol=args.tol, max_iter=args.max_iter, **_source(args))
    res = shot.result
    if args.json:
        print(json.dumps(shot.to_json(), indent=1))
    else:
        fl = res.floquet
        print(("converged" if res.converged else "NOT converged: " + res.reason)
              + f" after {res.iterations} Newton steps ({shot.wall_s:.1f} s); amplitude {res.amplitude:.6g}, "
              f"verdict {shot.verdict}")
        print(f"neutral multiplier (mass) {fl.neutral.real:.8f}")
        print("leading multipliers of the constant-mass map: " + ", ".join(_fmt(s) for s in fl.multipliers[:6]))
        print(f"largest |s| = {fl.max_multiplier:.6f}: " + ("stable" if fl.stable else "unstable"))
        if shot.output is not None:
            print(f"wrote {shot.output}")
    return 0 if res.converged else 1


def _fmt(s) -> str:
    return f"{s.real:+.6f}" + (f"{s.imag:+.6f}i" if abs(s.imag) > 0 else "")


def cmd_continue(args) -> int:
    """`vibsand continue`: vibsand.continue_branch (or, with --fold, vibsand.fold_curve), printed."""
    if args.fold is not None:
        return cmd_fold(args)
    if args.to is None:
        raise InputError("--to", "missing", "continue needs --to VALUE (or --fold with --param2 and --to2)")
    if args.output is None:
        raise InputError("-o", "missing", "continue needs -o BRANCH.h5")
    br = api.continue_branch(args.file, args.param, args.to, step=args.step, max_step=args.max_step,
                             max_points=args.max_points, **_source(args))
    out = br.to_json()
    out.update(output=br.output, verdicts=br.verdicts)
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        for b in br.bifurcations:
            print(f"{b['kind']} at {args.param} = {b['param']:.6f} (amplitude {b['amplitude']:.4f})")
        print(f"{len(br.points)} points in {br.wall_s:.0f} s; stopped: {br.stop_reason}; wrote {br.output}")
    return 0


def cmd_fold(args) -> int:
    """`vibsand continue --fold`: a curve of folds (or period doublings) in (--param, --param2), printed."""
    cur = api.fold_curve(args.file, args.param, args.param2, args.to2, kind=args.fold, search_to=args.to,
                         step=args.step, max_step=args.max_step, min_step=args.min_step, max_points=args.max_points,
                         **_source(args))
    out = cur.to_json()
    out.update(verdicts=cur.verdicts, source=cur.source, member=cur.member)
    if cur.output is not None:
        out["output"] = cur.output
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        for c in cur.cusps:
            print(f"cusp at {args.param} = {c['param']:.6f}, {args.param2} = {c['param2']:.6f}"
                  + (" (extrapolated: the curve ended before it)" if c.get("extrapolated") else ""))
        print(f"{len(cur.points)} points, {cur.launches} launches ({cur.launches_per_point:.2f} a point) in "
              f"{cur.wall_s:.0f} s; stopped: {cur.stopped}" + (f"; wrote {cur.output}" if cur.output else ""))
    return 0
