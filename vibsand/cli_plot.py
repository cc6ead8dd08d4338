"""`vibsand plot OUT.h5 [-o DIR]`: the figures of a run (see vibsand.plot)."""
from __future__ import annotations

__all__ = ["register"]


def register(sub) -> None:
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
    p.set_defaults(func=_cmd)


def _cmd(args) -> int:
    from .plot import plot_file

    for p in plot_file(args.file, args.output, member=args.member, x=args.x, y=args.y):
        print(p)
    return 0
