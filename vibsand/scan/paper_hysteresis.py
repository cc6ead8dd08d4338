"""Fig. 4 of the paper: the hysteresis loop of a Gamma ramp (fluidization only), run by
:func:`vibsand.scan.runner.run_scene` on the built-in ``hysteresis`` scene with the paper's parameters,
its onset and decay per seed read from the file (:mod:`vibsand.scan.ramp`) beside the linear onsets.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from vibsand.io.store import ScanFile
from vibsand.scan.paper import HYSTERESIS, HYSTERESIS_EFFECTS, _num, _plt
from vibsand.scan.runner import run_scene
from vibsand.scan.scene import builtin_path, scene_from_dict
from vibsand.theory import linear

__all__ = ["hysteresis_scene", "fig4"]


# ----------------------------------------------------------------------------------- Fig. 4
def hysteresis_scene(quick: bool):
    """The built-in ``hysteresis`` scene with the paper's Fig. 4 parameters enforced.

    Quick: 2 seeds instead of the scene's; the ramp (levels, dwell) is the scene's.
    """
    try:
        import tomllib
    except ModuleNotFoundError:  # pragma: no cover - Python 3.10
        import tomli as tomllib
    text = builtin_path("hysteresis").read_text(encoding="utf-8")
    d = tomllib.loads(text)
    d.setdefault("parameters", {}).update(HYSTERESIS)
    d.setdefault("model", {})["effects"] = list(HYSTERESIS_EFFECTS)
    d["model"]["drive"] = "ball"
    if quick:
        d.setdefault("seeds", {})["repeats"] = 2
    d["name"] = "reproduce-fig4" + ("-quick" if quick else "")
    return scene_from_dict(d, text=text, name=d["name"], origin="builtin:hysteresis (vibsand reproduce)")


def fig4(out: Path, quick: bool, say, workdir: Path) -> dict:
    """Fig. 4: the hysteresis loop of a Gamma ramp (a scene run in `workdir`); its onset and decay."""
    plt = _plt()
    scene = hysteresis_scene(quick)
    path = workdir / "fig4-hysteresis.h5"
    summ = run_scene(scene, path, overwrite=True, progress=False, command="vibsand reproduce (fig. 4)")
    with ScanFile.open(path) as f:
        g = f.ramp("gamma")
        d = f.ramp("direction")
        amp = f.ramp("amp")
        onset = f.ramp("onset")
        decay = f.ramp("decay")
    p = HYSTERESIS
    # linear onset of the flat layer (v = 0: D2 = D2_0 (1 + eta)) and of fully fluidized waves (D2 = D2_0)
    lin_flat = linear.critical(B=p["B0"], D1=p["D1"], D2=p["D2"] * (1 + p["eta"]), omega=p["omega"]).Gamma_c
    lin_fluid = linear.critical(B=p["B0"], D1=p["D1"], D2=p["D2"], omega=p["omega"]).Gamma_c
    ok_on, ok_de = np.isfinite(onset), np.isfinite(decay)
    on_m = float(np.mean(onset[ok_on])) if ok_on.any() else float("nan")
    de_m = float(np.mean(decay[ok_de])) if ok_de.any() else float("nan")
    width = np.where(ok_on & ok_de, onset - decay, np.nan)
    w_m = float(np.nanmean(width)) if np.isfinite(width).any() else float("nan")
    up = d > 0
    top = int(np.flatnonzero(up)[-1])
    dn = np.concatenate([[top], np.flatnonzero(d < 0)])
    fig, ax = plt.subplots(figsize=(7, 4.6), constrained_layout=True)
    for j in range(amp.shape[0]):
        ax.plot(g[up], amp[j, up], color="C3", lw=0.4, alpha=0.35)
        ax.plot(g[dn], amp[j, dn], color="C0", lw=0.4, alpha=0.35)
    with np.errstate(all="ignore"):
        mean = np.nanmean(amp, axis=0)
    ax.plot(g[up], mean[up], "-o", color="C3", ms=3.5, label=r"$\Gamma$ up (mean over seeds)")
    ax.plot(g[dn], mean[dn], "-s", color="C0", ms=3.5, label=r"$\Gamma$ down (mean over seeds)")
    ax.axvline(lin_flat, color="C3", ls=":", lw=1,
               label=f"linear onset of the flat layer (D2 = D2_0 (1+$\\eta$)): {lin_flat:.3f}")
    ax.axvline(lin_fluid, color="C0", ls=":", lw=1, label=f"linear onset with D2 = D2_0 (fluidized): {lin_fluid:.3f}")
    ax.axhline(scene.verdict.flat_amp, color="k", ls="--", lw=0.6, label=f"flat threshold {scene.verdict.flat_amp:g}")
    ax.set_xlabel(r"$\Gamma$")
    ax.set_ylabel(r"wave amplitude max h - min h at the end of each level [$h_0$]")
    ax.set_title(f"Fig. 4: hysteresis, fluidization only ($\\eta$ = 0.5, $v_f$ = 0.2, $\\omega$ = 1.62105, "
                 f"D1 = D2 = 0.37, B = 0.45)\n{amp.shape[0]} seeds: onset {on_m:.3f}, decay {de_m:.3f}, "
                 f"width {w_m:.3f}", fontsize=9)
    ax.legend(fontsize=7.5, loc="upper left")
    fig.savefig(out / "fig4.png", dpi=110)
    plt.close(fig)
    r = scene.ramp
    res = {"seeds": int(amp.shape[0]), "levels": [float(x) for x in g], "direction": [int(x) for x in d],
           "amp_mean": [_num(x) for x in mean], "onset": [_num(x) for x in onset],
           "decay": [_num(x) for x in decay], "onset_mean": _num(on_m), "decay_mean": _num(de_m),
           "width_mean": _num(w_m), "linear_onset_flat": lin_flat, "linear_onset_fluidized": lin_fluid,
           "ramp": {"gamma_min": r.gamma_min, "gamma_max": r.gamma_max, "levels_up": int(up.sum()),
                    "dwell": r.dwell}, "seconds": summ.seconds}
    say(f"Fig. 4  hysteresis loop, {amp.shape[0]} seeds, Gamma {r.gamma_min:g} -> {r.gamma_max:g} -> {r.gamma_min:g} "
        f"in {int(up.sum())} levels of {r.dwell} periods (run_scene, {summ.seconds:.1f} s)  -> fig4.png")
    say(f"  onset (up)   Gamma = {on_m:.3f}  (per seed {', '.join(f'{x:.3g}' for x in onset)})")
    say(f"  decay (down) Gamma = {de_m:.3f}  (per seed {', '.join(f'{x:.3g}' for x in decay)})")
    say(f"  loop width onset - decay = {w_m:.3f}; linear theory: flat layer {lin_flat:.3f}, fluidized {lin_fluid:.3f}")
    return res
