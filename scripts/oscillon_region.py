#!/usr/bin/env python3
"""The oscillon region in (Gamma, omega) against the experiments' band: docs/img/oscillon_region.png.

A thin example over vibsand.io.orbit_io: draws the fold curves of fold files in (gamma, omega)
(`vibsand continue --fold --param gamma --param2 omega`), the oscillon existing above them, and
shades the experiments' numbers:

* the onset of patterns on increasing Gamma for a layer of 2.98 mm, from Gamma_c = 2.7 at
  omega = 1 to 2.3 at omega = 4 (Bizon et al., PRL 80, 57 (1998), as Eggers & Riecke quote it),
  drawn as a line;
* oscillons at Gamma about 2.3-2.6 and f about 20-35 Hz, i.e. omega = 2 pi f sqrt(h0/g) about
  2-3.7 for h0 = 2.8-3 mm (Umbanhowar, Melo & Swinney, Nature 382, 793 (1996)), as a box; these
  figures are the ones usually quoted from that paper, not read from its figures here.

    python scripts/oscillon_region.py FOLDS.h5 [MORE.h5 ...] --out docs/img/oscillon_region.png
"""
from __future__ import annotations

import argparse

import numpy as np

from vibsand.cli import argtypes
from vibsand.io.orbit_io import read_fold


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folds", nargs="*", help="fold files in (gamma, omega)")
    ap.add_argument("--curves", default=None, help="a scripts/fold_curves.py JSON: its omega plane is drawn too")
    ap.add_argument("--checks", default=None, help="a `scripts/fold_curves.py --check-from` JSON of the fold files: "
                    "each checked point marked by the verdict 0.02 inside the region")
    ap.add_argument("--label", default="", help="the fold files' legend label (default: their parameters)")
    ap.add_argument("--out", default="oscillon_region.png")
    ap.add_argument("--title", default="")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.2, 5.0))
    ax.add_patch(plt.Rectangle((2.0, 2.3), 1.7, 0.3, color="C2", alpha=0.25,
                               label="oscillons in experiments (Umbanhowar et al. 1996)"))
    ax.plot([1.0, 4.0], [2.7, 2.3], "--", color="C2", lw=1.5, label="onset of patterns, 2.98 mm (Bizon et al. 1998)")
    for k, path in enumerate(args.folds):
        curve = read_fold(path)
        if {curve["param"], curve["param2"]} != {"gamma", "omega"}:
            ap.error(f"{path}: a curve in ({curve['param']}, {curve['param2']}), not in (gamma, omega)")
        g, w = (curve["values"], curve["values2"]) if curve["param"] == "gamma" else (curve["values2"], curve["values"])
        order = np.argsort(w)
        bp = curve["base_params"]
        lab = args.label or (f"fold curve (B1 {bp['B1']:.3g}, eta {bp['eta']:.3g}, kappa {bp['kappa']:.3g}, "
                             f"v_f {bp['v_f']:.3g})")
        ax.plot(w[order], g[order], ".-", color=f"C{3 + k}", lw=2, ms=4, label=lab)
        ax.fill_between(w[order], g[order], 3.7242, color=f"C{3 + k}", alpha=0.12)
    if args.curves:
        import json

        doc = json.load(open(args.curves))
        pl = doc["planes"].get("omega")
        if pl is None:
            ap.error(f"{args.curves}: no omega plane")
        c = np.array(sorted([p for b in pl["branches"] for p in b["curve"]], key=lambda p: p[1]))
        ax.plot(c[:, 1], c[:, 0], ".-", color="C0", lw=2, ms=4, label="fold curve at the oscillon's own parameters "
                                                                       f"(eta 3.19), {doc['cells']} cells")
        ax.fill_between(c[:, 1], c[:, 0], 3.7242, color="C0", alpha=0.10)
    if args.checks:
        import json

        rows = json.load(open(args.checks))["checks"]
        # inside the region: 0.02 above the fold in Gamma, or 0.02 below it in omega where the curve runs up
        inside = [(r["fold"], r["above"] if r["across"] == "gamma" else r["below"]) for r in rows]
        osc = np.array([f for f, v in inside if v == "oscillon"]).reshape(-1, 2)
        other = [(f, v) for f, v in inside if v != "oscillon"]
        ax.plot(osc[:, 1], osc[:, 0], "o", color="k", ms=5, label="oscillon verdict 0.02 inside (500 periods)")
        if other:
            o = np.array([f for f, _ in other])
            names = sorted({v for _, v in other})
            ax.plot(o[:, 1], o[:, 0], "o", mfc="none", color="k", ms=5,
                    label=f"{' / '.join(names)} verdict 0.02 inside (500 periods)")
    ax.axhline(3.7242, color="k", lw=0.8)
    ax.text(1.02, 3.68, "the ball period-doubles (Gamma = 3.7242)", fontsize=7)
    ax.set_xlabel("omega (drive frequency, units of sqrt(g / h0))")
    ax.set_ylabel("Gamma")
    ax.set_xlim(1.0, 4.0)
    ax.set_ylim(2.0, 3.8)
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(args.title or "where vibsand's radial oscillon exists (shaded above its fold curve)", fontsize=9)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(argtypes.run_script(main))
