"""`vibsand reproduce [--out DIR] [--quick]`: the paper's figures from the model alone (see vibsand.scan.reproduce)."""
from __future__ import annotations

import sys
from pathlib import Path

from vibsand.cli.libs import scan_reproduce
from vibsand.errors import InputError
from vibsand.sim import compile_note

__all__ = ["register"]


def register(sub) -> None:
    """Add the `reproduce` command's parser to the subparsers `sub`."""
    p = sub.add_parser(
        "reproduce",
        help="regenerate the paper's figures 1-6 and the radial oscillon, printing each figure's key numbers",
        description="Regenerate, from the model alone and with the paper's parameters, Fig. 1 (f(Gamma)), Fig. 2 "
                    "(neutral curves vs the experimental onset), Fig. 3 (dispersion vs Umbanhowar & Swinney), "
                    "Fig. 4 (hysteresis loop), Fig. 5/6 (the oscillon setup: two phases, space-time diagram) and "
                    "the radial oscillon setup; the key numbers go to stdout and DIR/reproduce.json.",
    )
    p.add_argument("--out", default="vibsand-reproduce", metavar="DIR",
                   help="output directory for fig1.png ... fig6.png, fig_radial.png, reproduce.json "
                        "(default: ./vibsand-reproduce; `--out docs/img` regenerates docs/gallery.md's pictures)")
    p.add_argument("--quick", action="store_true",
                   help="CI mode: 2 hysteresis seeds, 60-period oscillon runs, no initial-condition search")
    p.set_defaults(func=_cmd)


def _cmd(args) -> int:
    """`vibsand reproduce`: vibsand.scan.reproduce.reproduce into --out, its compile notes on stderr."""
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError("--out", str(out), "exists and is not a directory")
    try:  # before any figure is computed
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError("--out", str(out), f"cannot create the directory: {e.strerror or e}") from None
    before = compile_note.listen(lambda line: print(f"vibsand: {line}", file=sys.stderr, flush=True))
    try:
        scan_reproduce.reproduce(out, quick=args.quick, say=lambda s: print(s, flush=True))
    finally:
        compile_note.listen(before)
    return 0
