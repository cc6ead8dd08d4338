"""The figure of a branch file (`vibsand continue`): amplitude and stability along the branch.

Left: the amplitude max h - min h of the periodic state against the continued parameter,
solid where the state is stable (every non-neutral |multiplier| < 1), dashed where it is
not, with the located bifurcations marked and named. Middle: the largest non-neutral
|multiplier| along the branch, with the stability boundary |s| = 1. Right: the state h at the
branch's first and last points and at each fold.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from vibsand.io.orbit_io import read_branch, read_fold
from vibsand.io.store import BRANCH_FORMAT, ScanFile
from vibsand.viz.backend import pyplot

__all__ = ["plot_branch", "plot_fold"]

_MARKERS = {"fold": ("o", "C3"), "period-doubling": ("s", "C2"), "torus": ("D", "C4"),
            "drive-lock": ("|", "0.4"), "drive-period-doubling": ("x", "k")}


def _runs(mask):
    """(start, stop) index ranges of equal values of mask, overlapping by one point."""
    edges = np.flatnonzero(np.diff(mask.astype(int))) + 1
    starts = np.r_[0, edges]
    stops = np.r_[edges + 1, mask.size]
    return [(int(a), int(min(b, mask.size))) for a, b in zip(starts, stops)]


def plot_branch(path, outdir) -> Path:
    """branch.png in `outdir`: a branch file's amplitude and largest multiplier along its parameter; its path."""
    plt = pyplot()

    b = read_branch(path)
    with ScanFile.open(path, field="branch", formats=(BRANCH_FORMAT,)) as f:
        h = f.final_h()
        geometry = f.geometry(0)
        length = float(f.param("length", 0))
    x, amp, stable = b["values"], b["amplitude"], b["stable"]
    name = b["param"]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    ax = axes[0]
    for a, z in _runs(stable):
        ax.plot(x[a:z], amp[a:z], "-" if stable[a] else "--", color="C0", lw=1.8)
    ax.plot([], [], "-", color="C0", label="stable")
    ax.plot([], [], "--", color="C0", label="unstable")
    seen = set()
    for bif in b["bifurcations"]:
        mk, col = _MARKERS.get(bif["kind"], ("*", "k"))
        lab = bif["kind"] if bif["kind"] not in seen else None
        seen.add(bif["kind"])
        ax.plot(bif["param"], bif["amplitude"], mk, color=col, ms=9, mfc="none", mew=2, label=lab)
        ax.annotate(f"{bif['kind']}\n{name} = {bif['param']:.4f}", (bif["param"], bif["amplitude"]),
                    textcoords="offset points", xytext=(8, -22), fontsize=7, color=col)
    ax.set_xlabel(name)
    ax.set_ylabel("amplitude max h - min h [h0]")
    ax.legend(fontsize=8, loc="best")
    ax.set_title(f"branch in {name} ({x.size} points)", fontsize=10)
    ax = axes[1]
    ax.plot(x, b["max_multiplier"], ".-", color="C1", ms=3)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel(name)
    ax.set_ylabel("largest non-neutral |multiplier|")
    ax.set_title("stability: |s| < 1 is stable", fontsize=10)
    ax = axes[2]
    n = h.shape[1]
    r = (np.arange(n) + 0.5) * length / n
    picks = [(0, "first point"), (x.size - 1, "last point")]
    for bif in b["bifurcations"]:
        if bif["kind"] == "fold":
            k = int(np.argmin(np.abs(x - bif["param"]) + np.abs(amp - bif["amplitude"])))
            picks.append((k, f"at the fold ({name} = {x[k]:.4f})"))
    for k, lab in picks:
        ax.plot(r, h[k], lw=1.2, label=f"{lab}: {name} = {x[k]:.4g}, {'stable' if stable[k] else 'unstable'}")
    ax.set_xlabel("r [h0]" if geometry == "radial" else "x [h0]")
    ax.set_ylabel("h [h0] at the strobe phase")
    ax.legend(fontsize=7)
    ax.set_title("the periodic state", fontsize=10)
    return _save(fig, plt, outdir, "branch.png")


def _save(fig, plt, outdir, name: str) -> Path:
    """Lay out `fig`, write it as outdir/name (the folder made if need be), close it."""
    fig.tight_layout()
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    p = out / name
    fig.savefig(p, dpi=120)
    plt.close(fig)
    return p


def plot_fold(path, outdir) -> Path:
    """The figure of a fold file (`vibsand continue --fold`): the curve in (param, param2) with its
    cusps, and the amplitude and largest non-neutral |multiplier| along it. Written as fold.png."""
    plt = pyplot()

    b = read_fold(path)
    x, y = b["values"], b["values2"]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    ax = axes[0]
    ax.plot(x, y, ".-", color="C3", lw=1.8, ms=4, label=f"{b['kind']} curve")
    for k, c in enumerate(b["cusps"]):
        ax.plot(c["param"], c["param2"], "*", color="k", ms=12, mfc="none", mew=1.5,
                label=("cusp" + (" (extrapolated)" if c["extrapolated"] else "")) if k == 0 else None)
    ax.set_xlabel(b["param"])
    ax.set_ylabel(b["param2"])
    ax.legend(fontsize=8)
    ax.set_title(f"{b['kind']} curve ({x.size} points)", fontsize=10)
    ax = axes[1]
    ax.plot(y, b["amplitude"], ".-", color="C0", ms=3)
    ax.set_xlabel(b["param2"])
    ax.set_ylabel("amplitude max h - min h [h0]")
    ax.set_title("the state on the curve", fontsize=10)
    ax = axes[2]
    ax.plot(y, b["max_multiplier"], ".-", color="C1", ms=3)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xlabel(b["param2"])
    ax.set_ylabel("largest non-neutral |multiplier|")
    ax.set_title("a multiplier sits at " + ("+1" if b["kind"] == "fold" else "-1") + " along the curve", fontsize=10)
    return _save(fig, plt, outdir, "fold.png")
