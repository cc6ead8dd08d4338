"""`vibsand plot OUT.h5 [-o DIR]`: the figures of a run (see vibsand.viz.plot)."""
from __future__ import annotations

from vibsand.cli.libs import api

__all__ = ["register"]


def register(sub) -> None:
    """Add the `plot` command's parser to the subparsers `sub`."""
    p = sub.add_parser(
        "plot",
        help="draw the figures of a run's HDF5 file (space-time, profiles, amplitude, map, hysteresis)",
        description="Draw PNG figures from a vibsand HDF5 file into a directory.",
    )
    p.add_argument("file", help="a vibsand output file (from `vibsand run`)")
    p.add_argument("-o", "--output", default=None, help="output directory (default: <file stem>-plots next to the file)")
    p.add_argument("--member", type=int, default=None,
                   help="member for the space-time, profile and amplitude plots (default: the first oscillon)")
    p.add_argument("--x", default=None, help="parameter on the map's x axis (default: omega, or the first varying)")
    p.add_argument("--y", default=None, help="parameter on the map's y axis (default: gamma, or the second varying)")
    p.add_argument("--branch", action="append", default=[], metavar="BRANCH.h5",
                   help="mark the folds and other bifurcations of a continuation branch, or draw a fold curve "
                        "(`vibsand continue [--fold]`; a file or a built-in state such as radial-oscillon-folds) "
                        "on the map; repeatable")
    p.set_defaults(func=_cmd)


def _cmd(args) -> int:
    """`vibsand plot`: vibsand.plot, its figures' paths printed."""
    for p in api.plot(args.file, args.output, member=args.member, x=args.x, y=args.y, branch=args.branch or ()):
        print(p)
    return 0
