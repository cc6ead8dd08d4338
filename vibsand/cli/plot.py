"""`vibsand plot OUT.h5 [-o DIR]`: the figures of a run (see vibsand.viz.plot)."""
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
    p.add_argument("--branch", action="append", default=[], metavar="BRANCH.h5",
                   help="mark the folds and other bifurcations of a continuation branch, or draw a fold curve "
                        "(`vibsand continue [--fold]`; a file or a built-in state such as radial-oscillon-folds) "
                        "on the map; repeatable")
    p.set_defaults(func=_cmd)


def _cmd(args) -> int:
    import os
    from pathlib import Path

    from vibsand.errors import InputError
    from vibsand.viz.plot import plot_file

    if Path(args.file).is_dir():
        raise InputError("file", args.file, "is a directory, not a vibsand output file")
    if Path(args.file).exists() or os.path.islink(args.file):
        from vibsand.io.outpath import check_input

        check_input(args.file, "file")   # a FIFO or a device: refused before HDF5 opens (and blocks on) it
    from vibsand.io.store import BRANCH_FORMAT, FOLD_FORMAT, in_use

    if Path(args.file).is_file() and in_use(args.file):
        raise InputError("file", args.file, "is open for writing in another process (a run still going?): plot it "
                         "when the run has ended, or stopped (it resumes later)")
    if _format(args.file) == BRANCH_FORMAT:   # a branch of `vibsand continue`
        from vibsand.viz.branch import plot_branch

        out = args.output or str(Path(args.file).with_name(Path(args.file).stem + "-plots"))
        print(plot_branch(args.file, out))
        return 0
    if _format(args.file) == FOLD_FORMAT:     # a fold curve of `vibsand continue --fold`
        from vibsand.viz.branch import plot_fold

        out = args.output or str(Path(args.file).with_name(Path(args.file).stem + "-plots"))
        print(plot_fold(args.file, out))
        return 0
    from vibsand.sim.params import SPECS

    for name, opt in ((args.x, "--x"), (args.y, "--y")):  # before any figure is drawn (plot_map checks late)
        if name is not None and name not in SPECS:
            raise InputError(opt, name, "not a parameter; known: " + ", ".join(sorted(SPECS)))

    for p in plot_file(args.file, args.output, member=args.member, x=args.x, y=args.y, branches=args.branch):
        print(p)
    return 0


def _format(path) -> str:
    """The file's format attribute ('' where it has none or is not HDF5; plot_file then says why)."""
    try:
        import h5py

        from vibsand.io.store import file_format

        with h5py.File(path, "r") as f:
            return file_format(f)
    except (OSError, ValueError):
        return ""
