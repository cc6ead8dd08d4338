"""The picture of the completely inelastic ball (`vibsand theory bounce --plot`, the paper's Fig. 1).

Every impact speed f of the attractor over Gamma as a dot, with the period-1 branch, the
locked states and the period doubling marked (docs/model.md, "The drive"). Used by the
command line and by ``vibsand.scan.reproduce``; matplotlib is imported on the first call.
"""
from __future__ import annotations

import numpy as np

from vibsand.theory import ball
from vibsand.viz.backend import pyplot

__all__ = ["bounce_figure"]


def bounce_figure(gamma_min: float = 0.8, gamma_max: float = 8.0, n: int = 2000, *, seed: int = 0,
                  max_dots: int = 200):
    """f over Gamma like the paper's Fig. 1: every impact speed of each attractor as a dot."""
    plt = pyplot()
    g = np.linspace(gamma_min, gamma_max, n)
    att = ball.attractor(g, seed=seed)
    k = min(att.f.shape[1], max_dots)
    ff = att.f[:, :k]
    gg = np.broadcast_to(g[:, None], ff.shape)
    ok = np.isfinite(ff)
    fig, ax = plt.subplots(figsize=(8, 5), constrained_layout=True)
    ax.scatter(gg[ok], ff[ok], s=0.6, c="k", lw=0, rasterized=True, label="impact speeds of the attractor")
    ax.scatter(g[g <= 1], np.zeros((g <= 1).sum()), s=0.6, c="k", lw=0, rasterized=True)
    # the period-1 branch: stable up to the period doubling, unstable (dashed) beyond
    g1 = np.linspace(max(gamma_min, 1.0), min(gamma_max, ball.GAMMA_PD), 400)
    if g1.size and g1[-1] > g1[0]:
        ax.plot(g1, ball.impact_speed(g1), "-", color="tab:blue", lw=1.0, label="period-1 branch")
    g2 = np.linspace(max(gamma_min, ball.GAMMA_PD), gamma_max, 50)
    if g2[-1] > g2[0]:
        ax.plot(g2, np.full(g2.size, 2 * np.pi), "--", color="tab:blue", lw=0.8, label="locked state, unstable")
    ax.axvspan(ball.GAMMA_LOCK, ball.GAMMA_PD, color="tab:orange", alpha=0.2, lw=0,
               label=r"locked: never rests, $f = 2\pi$ ($\sqrt{1+\pi^2} < \Gamma < \sqrt{4+\pi^2}$)")
    ax.axvline(ball.GAMMA_PD, color="tab:red", lw=0.8, ls=":")
    ax.annotate(r"period doubling $\Gamma = \sqrt{4+\pi^2}$", (ball.GAMMA_PD, 2 * np.pi),
                xytext=(ball.GAMMA_PD + 0.9, 9.0), fontsize=8, color="tab:red",
                arrowprops=dict(arrowstyle="->", color="tab:red", lw=0.6))
    g_pd2 = float(np.sqrt(4 + 4 * np.pi**2))
    if gamma_max > ball.GAMMA_LOCK2:
        ax.axvspan(ball.GAMMA_LOCK2, g_pd2, color="tab:green", alpha=0.2, lw=0,
                   label=r"locked over two periods, $f = 4\pi$")
    ch = att.chaotic
    if ch.any():
        ax.plot(g[ch], np.full(ch.sum(), -0.4), "|", color="tab:purple", ms=4, label="no cycle <= 64 periods (sample)")
    ax.set_xlim(gamma_min, gamma_max)
    ax.set_xlabel(r"$\Gamma = A\bar\omega^2/g$")
    ax.set_ylabel(r"impact speed $f$ [$g/\bar\omega$]  ($v_0 = f/\omega$)")
    ax.set_title("Completely inelastic ball on a vibrating plate: impact speeds of the attractor")
    ax.legend(loc="upper left", fontsize=8)
    return fig
