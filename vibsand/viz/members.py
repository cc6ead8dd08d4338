"""What the figures of one member share: its label, its grid, its last snapshots, and the one way a
figure is written. ``plot``, ``oscillon`` and ``radial`` import it at module level (and so need no import
of one another's helpers)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["member_label", "xlabel", "positions", "last_two_snapshots", "save_figure"]


def member_label(f, i: int) -> str:
    """One line naming member i of the open output f: its drive parameters, those the scene varies, its seed
    and its verdict."""
    g = f.params_group()
    parts = [f"member {i}"]
    delta = f.drive(i) == "delta"
    for name in ("v0", "omega") if delta else ("gamma", "omega"):
        if name == "gamma" and f.has_ramp:  # members/params/gamma is only the ramp's first level
            lv = f.ramp("gamma")
            parts.append(f"Gamma ramped {lv[0]:.4g} -> {lv.max():.4g} -> {lv[-1]:.4g}")
            continue
        parts.append(f"{'Gamma' if name == 'gamma' else name} = {g[name][i]:.4g}")
    varying = f.varying
    for name in varying:
        if name in g and name not in ("gamma", "omega", "v0"):
            parts.append(f"{name} = {g[name][i]:.4g}")
    parts.append(f"seed {f.seed(i)}")
    v = int(f.verdicts(i))
    names = f.verdict_names
    parts.append(names[v] if 0 <= v < len(names) else "not done")
    return ", ".join(parts)


def xlabel(f, i) -> str:
    """The space axis's label of member i: r / h0 (radial) or x / h0."""
    return "r / h0" if f.geometry(i) == "radial" else "x / h0"


def positions(f, i):
    """(cell centres (N,), N) of member i's grid, in units of h0."""
    n = f.cells(i)
    length = float(f.param("length", i))
    return (np.arange(n) + 0.5) * (length / n), n


def save_figure(fig, path: Path, plt, *, rect=None, dpi=120) -> Path:
    """Lay out, write and close a figure; returns its path (every PNG of vibsand goes through here)."""
    fig.tight_layout(**({} if rect is None else dict(rect=rect)))
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def last_two_snapshots(f, i, n):
    """((h, period), (h, period)) of member i's last two complete stroboscopic snapshots, or None."""
    if not f.has_snapshots:
        return None
    h = f.snapshot_h(i)[:, :n]
    per = f.snapshot_periods()
    ok = np.flatnonzero(np.isfinite(h).all(axis=1))
    if ok.size < 2:
        return None
    a, b = ok[-2], ok[-1]
    return (h[a], int(per[a])), (h[b], int(per[b]))
