"""Figs. 1-3 of the paper from the theory alone: the inelastic ball's impact speed (Fig. 1), the neutral
curves of the paper's three fits (Fig. 2) and their dispersion relation beside the measured wavelengths
(Fig. 3); no PDE is run.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from vibsand.scan.paper import (
    EXPERIMENT_ONSET,
    FITS,
    TWO_PI,
    _num,
    _plt,
    experiment_gamma_c,
    umbanhowar_swinney_wavelength,
)
from vibsand.theory import ball, linear
from vibsand.viz.ball import bounce_figure

__all__ = ["fig1", "fig2", "fig3"]


def _plain_log_ticks(axis) -> None:
    """Ticks of a log axis spanning a decade or two at 1, 2, 3, 5 x 10^k, labelled as plain numbers
    (0.6, 2, 30) instead of matplotlib's 6 x 10^-1 labels, which overlap on such short axes."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 3.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


# ----------------------------------------------------------------------------------- Fig. 1
def fig1(out: Path, quick: bool, say) -> dict:
    """Fig. 1: the inelastic ball's impact speed f(Gamma); its key numbers."""
    plt = _plt()
    fig = bounce_figure(0.8, 8.0, 600 if quick else 2000)
    fig.axes[0].set_title("Fig. 1: impact speed f of the completely inelastic ball, every impact of the attractor")
    fig.savefig(out / "fig1.png", dpi=110)
    plt.close(fig)
    g = np.array([1.5, 2.0, 2.5, 3.0, 3.5])
    f = ball.impact_speed(g)
    res = {"gamma": g.tolist(), "f": [float(x) for x in f], "gamma_lock": ball.GAMMA_LOCK,
           "gamma_period_doubling": ball.GAMMA_PD, "f_locked": TWO_PI}
    say("Fig. 1  impact speed f(Gamma) of the completely inelastic ball  -> fig1.png")
    say("  " + ", ".join(f"f({a:g}) = {b:.4f}" for a, b in zip(g, f)) + "  [g/omega_bar]")
    say(f"  locked (never rests, f = 2 pi = {TWO_PI:.4f}) for {ball.GAMMA_LOCK:.4f} < Gamma < {ball.GAMMA_PD:.4f}; "
        f"period doubling at {ball.GAMMA_PD:.4f}")
    return res


# ----------------------------------------------------------------------------------- Fig. 2
def _gamma_c_curve(omega, B, d1, d2):
    out = np.full(omega.size, np.nan)
    for i, w in enumerate(omega):
        c = linear.critical(B=B, D1=d1 / w, D2=d2 / w, omega=float(w))
        if c.Gamma_c is not None:
            out[i] = c.Gamma_c
    return out


def fig2(out: Path, quick: bool, say) -> dict:
    """Fig. 2: the neutral curves of the paper's three fits against the experimental onset; their numbers."""
    plt = _plt()
    om = np.geomspace(0.5, 6.0, 40 if quick else 120)
    fig, ax = plt.subplots(figsize=(7, 4.8), constrained_layout=True)
    res = {"fits": []}
    say("Fig. 2  neutral curves Gamma_c(omega), D_i = d_i / omega  -> fig2.png")
    say(f"  {'fit (B, D1 w, D2 w)':>24s}  {'delta':>6s}  {'Gamma_c(1)':>10s}  {'Gamma_c(4)':>10s}  "
        f"{'exp. (1, 4)':>11s}  {'max |dev|':>9s}")
    for k, (label, B, d1, d2) in enumerate(FITS):
        g = _gamma_c_curve(om, B, d1, d2)
        ax.plot(om, g, "-", color=f"C{k}", lw=1.5, label=label + f"  ($\\delta$ = {d2 / d1:.3g})")
        at = {}
        for w in sorted(EXPERIMENT_ONSET):
            c = linear.critical(B=B, D1=d1 / w, D2=d2 / w, omega=w)
            at[w] = c.Gamma_c
            ax.plot([w], [c.Gamma_c], "o", color=f"C{k}", ms=4)
        dev = max(abs(at[w] - EXPERIMENT_ONSET[w]) for w in at)
        res["fits"].append({"label": label, "B": B, "d1": d1, "d2": d2, "delta": d2 / d1,
                            "gamma_c_omega1": at[1.0], "gamma_c_omega4": at[4.0], "max_dev_experiment": dev,
                            "omega": om.tolist(), "gamma_c": [_num(x) for x in g]})
        say(f"  {f'({B:g}, {d1:g}, {d2:g})':>24s}  {d2 / d1:>6.3g}  {at[1.0]:>10.4f}  {at[4.0]:>10.4f}  "
            f"{'2.7, 2.3':>11s}  {dev:>9.3f}")
    ew = np.array(sorted(EXPERIMENT_ONSET))
    eg = np.array([EXPERIMENT_ONSET[w] for w in ew])
    ax.plot(om[(om >= 1) & (om <= 4)], experiment_gamma_c(om[(om >= 1) & (om <= 4)]), "k--", lw=1)
    ax.plot(ew, eg, "ks", ms=8, mfc="none", mew=1.5,
            label="experiment (Bizon et al., $h_0$ = 2.98 mm): 2.7 at $\\omega$ = 1, 2.3 at $\\omega$ = 4")
    ax.set_xscale("log")
    _plain_log_ticks(ax.xaxis)
    ax.set_xlabel(r"$\omega = \bar\omega \sqrt{h_0/g}$")
    ax.set_ylabel(r"$\Gamma_c$ (linear onset of subharmonic waves)")
    ax.set_title("Fig. 2: neutral curves of the paper's three fits (linear Floquet theory)", fontsize=10)
    ax.set_ylim(2.0, 3.4)
    ax.legend(fontsize=7.5, loc="upper right")
    fig.savefig(out / "fig2.png", dpi=110)
    plt.close(fig)
    return res


# ----------------------------------------------------------------------------------- Fig. 3
def fig3(out: Path, quick: bool, say) -> dict:
    """Fig. 3: the critical wavelength against omega beside Umbanhowar & Swinney's; its numbers."""
    plt = _plt()
    om = np.geomspace(0.5, 6.0, 40 if quick else 120)
    lam_us = umbanhowar_swinney_wavelength(om)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.6), constrained_layout=True)
    res = {"fits": [], "omega": om.tolist(), "us_wavelength": lam_us.tolist()}
    say("Fig. 3  dispersion q_c(omega) vs Umbanhowar & Swinney, lambda/h0 = 1 + 1.1 (f*)^-1.32  -> fig3.png")
    say(f"  {'fit':>6s}  {'q_c(1)':>8s}  {'q_c(4)':>8s}  {'lam/h0(1)':>9s}  {'lam/h0(4)':>9s}  "
        f"{'U&S(1)':>7s}  {'U&S(4)':>7s}  {'rms log(lam/U&S), 1<=w<=4':>26s}")
    sel = (om >= 1.0) & (om <= 4.0)
    for k, (label, B, d1, d2) in enumerate(FITS):
        q = linear.dispersion(om, B=B, d1=d1, d2=d2)
        lam = TWO_PI / q
        a1.plot(om, q, "-", color=f"C{k}", lw=1.5, label=label)
        a2.plot(om / TWO_PI, lam, "-", color=f"C{k}", lw=1.5, label=label)
        q1, q4 = (float(linear.dispersion(w, B=B, d1=d1, d2=d2)) for w in (1.0, 4.0))
        us1, us4 = (float(umbanhowar_swinney_wavelength(w)) for w in (1.0, 4.0))
        rms = float(np.sqrt(np.mean(np.log(lam[sel] / lam_us[sel]) ** 2)))
        res["fits"].append({"label": label, "q_c_omega1": q1, "q_c_omega4": q4, "wavelength_omega1": TWO_PI / q1,
                            "wavelength_omega4": TWO_PI / q4, "us_wavelength_omega1": us1,
                            "us_wavelength_omega4": us4, "rms_log_ratio_1_4": rms, "q_c": q.tolist()})
        say(f"  {k + 1:>6d}  {q1:>8.4f}  {q4:>8.4f}  {TWO_PI / q1:>9.3f}  {TWO_PI / q4:>9.3f}  {us1:>7.3f}  "
            f"{us4:>7.3f}  {rms:>26.3f}")
    best = int(np.argmin([fit["rms_log_ratio_1_4"] for fit in res["fits"]]))
    res["closest_fit"] = best + 1
    say(f"  closest to Umbanhowar & Swinney over 1 <= omega <= 4: fit {best + 1} "
        f"(delta = {FITS[best][3] / FITS[best][2]:.3g}; the paper found delta = 0.057 best)")
    a1.plot(om, TWO_PI / lam_us, "k--", lw=1.2, label=r"Umbanhowar & Swinney: $\lambda/h_0 = 1 + 1.1 f^{*-1.32}$")
    a2.plot(om / TWO_PI, lam_us, "k--", lw=1.2, label=r"Umbanhowar & Swinney: $\lambda/h_0 = 1 + 1.1 f^{*-1.32}$")
    for a in (a1, a2):
        a.set_xscale("log")
        a.set_yscale("log")
        _plain_log_ticks(a.xaxis)
        _plain_log_ticks(a.yaxis)
        a.legend(fontsize=7.5)
    a1.set_xlabel(r"$\omega$")
    a1.set_ylabel(r"critical wavenumber $q_c$ [$1/h_0$]")
    a2.set_xlabel(r"$f^* = \omega / 2\pi$")
    a2.set_ylabel(r"wavelength $\lambda / h_0 = 2\pi / q_c$")
    fig.suptitle("Fig. 3: dispersion relation of the three fits and the measured wavelengths", fontsize=10)
    fig.savefig(out / "fig3.png", dpi=110)
    plt.close(fig)
    return res
