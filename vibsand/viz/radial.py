"""Pictures of axisymmetric layers: h(r) rendered as a surface of revolution.

``surface_of_revolution(r, h, path)`` draws z = h(r) over the disk (x, y) = r (cos a, sin a)
with matplotlib's 3D axes; ``radial_pair(r, h_a, h_b, path)`` draws two consecutive
stroboscopic profiles side by side as surfaces (for period-2 motion: the peak and the
crater phases). Both write a PNG and return its path.
"""
from __future__ import annotations

import numpy as np

from vibsand.viz.backend import pyplot
from vibsand.viz.members import save_figure

__all__ = ["surface_of_revolution", "radial_pair"]


def _surface(ax, r, h, *, n_angles=96, vmin=None, vmax=None, cmap="viridis"):
    a = np.linspace(0.0, 2.0 * np.pi, n_angles)
    rr = np.concatenate([[0.0], np.asarray(r, dtype=float)])
    hh = np.concatenate([[h[0]], np.asarray(h, dtype=float)])     # h_r = 0 on the axis
    R, A = np.meshgrid(rr, a)
    Z = np.broadcast_to(hh, R.shape)
    X, Y = R * np.cos(A), R * np.sin(A)
    import matplotlib.colors as mcolors

    norm = mcolors.Normalize(vmin=np.min(h) if vmin is None else vmin, vmax=np.max(h) if vmax is None else vmax)
    import matplotlib

    colors = matplotlib.colormaps[cmap](norm(Z))
    ax.plot_surface(X, Y, Z, facecolors=colors, rstride=1, cstride=1, linewidth=0, antialiased=False, shade=False)
    ax.set_xlabel("x / h0")
    ax.set_ylabel("y / h0")
    ax.set_zlabel("h / h0")
    ax.view_init(elev=28, azim=-60)
    return norm


def surface_of_revolution(r, h, path, *, title="", cmap="viridis"):
    """Render h(r) (cell centres r) as a surface of revolution into the PNG `path`."""
    plt = pyplot()

    fig = plt.figure(figsize=(6.4, 5.2))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    _surface(ax, r, h, cmap=cmap)
    ax.set_title(title or "h(r) as a surface of revolution", fontsize=10)
    return save_figure(fig, path, plt, dpi=110)


def radial_pair(r, h_a, h_b, path, *, labels=("period k", "period k + 1"), title=""):
    """Two consecutive stroboscopic profiles as surfaces on a common colour and z scale."""
    plt = pyplot()

    lo = float(min(np.min(h_a), np.min(h_b)))
    hi = float(max(np.max(h_a), np.max(h_b)))
    fig = plt.figure(figsize=(11, 4.8))
    for k, (h, lab) in enumerate(((h_a, labels[0]), (h_b, labels[1]))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        _surface(ax, r, h, vmin=lo, vmax=hi)
        ax.set_zlim(lo, hi if hi > lo else lo + 1e-6)
        ax.set_title(lab, fontsize=10)
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(fig, path, plt, dpi=110)
