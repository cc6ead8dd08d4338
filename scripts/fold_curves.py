#!/usr/bin/env python3
"""Fold curves of the radial oscillon in (Gamma, X) for X in B1, eta, kappa, v_f, omega (or in (alpha, X)).

A thin example over vibsand.orbit.fold (docs/oscillons.md, "Fold curves"): the built-in
radial oscillon is continued in Gamma to its low-Gamma fold, and from there the curve of folds
is followed in each plane (Gamma, X), both ways from the oscillon's own X, until X reaches the
ends of --ranges, the curve leaves the drive's period-1 range or runs into a cusp. Where the
curve passes the --landings values of X, the fold at exactly that X is solved for (the check
against one-parameter continuations). Writes the curves, their cusps and costs as JSON and one
figure, fold_curves.png, with a panel per plane.

With --param alpha the first parameter is the radial layer's metric exponent instead (face areas
r^alpha; docs/oscillons.md, "From the disk to the line"): the oscillon is continued from the disk,
alpha = 1, towards the line, alpha = 0, to its fold in alpha, and that fold is followed in (alpha, X).

    python scripts/fold_curves.py --json docs/fold_curves.json --out docs/img
    python scripts/fold_curves.py --param alpha --planes B1,eta,kappa,gamma --json docs/alpha_folds.json \
        --out docs/img --figure alpha_folds.png
    python scripts/fold_curves.py --planes B1 --max-points 3 --json /tmp/f.json   # a smoke test
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from vibsand.cli import argtypes
from vibsand.io.states import load_state
from vibsand.orbit.fold import fold_curve, start
from vibsand.orbit.shoot import Orbit, newton
from vibsand.sim import machine
from vibsand.theory.ball import GAMMA_PD

#: the far ends each plane's curve is followed towards (X below and above the oscillon's own)
RANGES = {"B1": (8.0, 25.0), "eta": (1.0, 12.0), "kappa": (0.05, 0.5), "v_f": (0.1, 1.2), "omega": (1.0, 4.0),
          "D1": (0.1, 1.0), "D2": (0.02, 0.3), "B0": (0.02, 0.3), "gamma": (2.4, GAMMA_PD - 1e-3), "alpha": (0.0, 1.0)}
#: where the first parameter's continuation looks for the fold, and the range its curve stays in
SEARCH = {"gamma": (2.9, (1.0, GAMMA_PD)), "alpha": (0.0, (0.0, 1.0))}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--state", default="radial-oscillon", help="the stored oscillon (default: the built-in one)")
    ap.add_argument("--member", type=argtypes.int_at_least(0), default=None,
                    help="the member of --state to start from (default: its first)")
    ap.add_argument("--param", default="gamma", choices=tuple(SEARCH), help="the first parameter (default gamma)")
    ap.add_argument("--planes", default="B1,omega,eta,kappa,v_f", help="the second parameters X")
    ap.add_argument("--figure", default="fold_curves.png", help="the figure's file name in --out")
    ap.add_argument("--ranges", default="", help="override the far ends of planes, X=lo,hi;... (default: RANGES)")
    ap.add_argument("--cells", type=argtypes.int_at_least(0), default=0, help="remap the state to this many cells first (0: as stored)")
    ap.add_argument("--safety", type=argtypes.number_in(0.0, 1.0, lo_open=True), default=None, help="the time-step safety factor (default the solver's)")
    ap.add_argument("--max-points", type=argtypes.int_at_least(2), default=40, help="points per curve and direction at most")
    ap.add_argument("--max-step", type=float, default=0.2, help="the largest arclength step")
    ap.add_argument("--min-step", type=float, default=2e-3, help="the smallest arclength step: a curve whose Newton "
                                                                 "fails there ends (near a cusp: extrapolated)")
    ap.add_argument("--landings", default="B1=13.6,13.7", help="X values to solve the fold at exactly, X=v,v;...")
    ap.add_argument("--search-to", type=float, default=None, help="where the first parameter's continuation "
                    "looks for the fold if Newton finds none at once (default: SEARCH)")
    ap.add_argument("--device", default="cpu", type=argtypes.device())
    ap.add_argument("--fold-file", default=None, metavar="PLANE=FILE",
                    help="write the curve of PLANE (both directions joined) as a fold file, e.g. B1=folds.h5")
    ap.add_argument("--check", type=argtypes.int_at_least(0), default=0, metavar="K",
                    help="time-step K points of the first plane's curve for --check-periods periods at Gamma_fold "
                         "-+ --check-offset: the state should decay below the fold and survive above it")
    ap.add_argument("--check-periods", type=argtypes.int_at_least(4), default=500)
    ap.add_argument("--check-from", default=None, metavar="FOLDS.h5",
                    help="only check K points of this fold file (or built-in name): across the curve, in Gamma where "
                         "it runs across the rows, in its second parameter where it runs up at constant X")
    ap.add_argument("--check-offset", type=float, default=0.02)
    ap.add_argument("--json", default=None)
    ap.add_argument("--out", default=None, help="folder of fold_curves.png")
    args = ap.parse_args(argv)
    argtypes.require_device(ap, args.device)
    if args.param != "gamma" and (args.check or args.check_from):
        ap.error("--check and --check-from time-step across Gamma folds: they need --param gamma")
    if args.param in args.planes.split(","):
        ap.error(f"--planes must not hold --param {args.param}")
    t0 = time.perf_counter()
    if args.check_from:
        out = dict(machine=machine.describe(args.device), checks=check_file(args.check_from, args.check or 3,
                                                                            args.check_periods, args.check_offset,
                                                                            args.device))
        if args.json:
            Path(args.json).write_text(json.dumps(out, indent=1))
        return 0
    st = load_state(args.state, member=args.member)
    h, v, cells = st.h, st.v, st.cells
    if args.cells and args.cells != st.cells:
        h, v = st.remapped(args.cells)
        cells = args.cells
    kw = {} if args.safety is None else dict(safety=args.safety)
    orbit = Orbit(st.params, st.effects, cells, periods=2, drive=st.drive, device=args.device,
                  strobe_phase=st.phase, **kw)
    u = orbit.pack(h, v)
    if cells != st.cells or args.safety is not None:
        res = newton(orbit, u)
        print(f"shoot at {cells} cells: converged {res.converged}, residuals {res.residuals}", flush=True)
        u = res.u
    ranges = {**RANGES, **_values_by_name(args.ranges)}
    landings = _values_by_name(args.landings)
    par = args.param
    search_to, par_range = SEARCH[par]
    search_to = search_to if args.search_to is None else args.search_to
    out = dict(machine=machine.describe(args.device), state=args.state, cells=cells, safety=orbit.safety, param=par,
               planes={})
    # the oscillon's fold in par (the low-Gamma fold), once: its state (at mid-flight) starts every plane's curves
    planes = [p for p in args.planes.split(",") if p]
    # the fold in par alone needs no plane; its second parameter is then only carried along
    (p0, *_), orb = start(orbit, u, par, (planes or [next(x for x in ("B1", "gamma") if x != par)])[0], search_to=search_to,
                          progress=lambda p: print(f"  (to the fold) {par} = {p.lam:.6f}", flush=True))
    print(f"fold at {par} = {p0.a:.6f} in {time.perf_counter() - t0:.0f} s", flush=True)
    out["fold"] = p0.a
    if args.json:             # the fold alone (--planes ""), and the start of a longer run
        Path(args.json).write_text(json.dumps(out, indent=1))
    for x in planes:
        lo, hi = ranges[x]
        plane = dict(start=[p0.a, float(orb.params[x])], branches=[])
        curves = []
        for to2 in (lo, hi):
            t2 = time.perf_counter()
            first, _ = start(orb, p0.u, par, x)
            cur = fold_curve(orb, None, par, x, to2, start=first, max_points=args.max_points,
                             ds_max=args.max_step, ds_min=args.min_step, bounds={par: par_range, x: (lo, hi)},
                             at2=landings.get(x, ()),
                             progress=lambda p, x=x, t2=t2: print(f"  {par} = {p.a:.6f}  {x} = {p.b:.6f}  "
                                                                  f"Newton {p.newton}  "
                                                                  f"({time.perf_counter() - t2:.0f} s)", flush=True))
            curves.append(cur)
            d = cur.to_json()
            d["landings"] = [[m.a, m.b] for m in cur.landings]
            d["members"] = first[3].s.members
            d[f"lowest_{par}"] = float(cur.curve[:, 0].min())
            plane["branches"].append(d)
            print(f"  -> {cur.stopped}; {len(cur.points)} points, {cur.launches_per_point:.2f} launches a point, "
                  f"{cur.wall_s:.0f} s; cusps {d['cusps']}", flush=True)
        plane[f"lowest_{par}"] = min(b[f"lowest_{par}"] for b in plane["branches"])
        if args.fold_file and args.fold_file.split("=")[0] == x:
            write_fold_file(orb, curves[0].joined(curves[1]), args.fold_file.split("=", 1)[1], args.state)
        out["planes"][x] = plane
        if args.check and "checks" not in out:
            out["checks"] = check(orb, curves, args.check, args.check_periods, args.check_offset)
        out["wall_s"] = time.perf_counter() - t0
        if args.json:         # after every plane, so a long run that is stopped keeps the planes it finished
            Path(args.json).write_text(json.dumps(out, indent=1))
    if args.out:
        print(figure(out, Path(args.out), args.figure))
    return 0


def _values_by_name(text: str) -> dict:
    """{X: (v, v, ...)} from "X=v,v;Y=v,..." (--ranges, --landings)."""
    out = {}
    for part in filter(None, text.split(";")):
        k, vals = part.split("=")
        out[k] = tuple(float(x) for x in vals.split(","))
    return out


def check(orb, curves, k: int, periods: int, offset: float) -> list:
    """Time-step k states spread along the curves from their fold point at Gamma_fold -+ offset (one launch)."""
    from vibsand.orbit.shoot import state_verdicts

    pts = [p for c in curves for p in c.points[1:]] + [curves[0].points[0]]
    pts = sorted(pts, key=lambda p: p.b)
    pick = [pts[int(round(i))] for i in np.linspace(0, len(pts) - 1, k)]
    U, gam, other = [], [], []
    for p in pick:
        for sgn in (-1.0, 1.0):
            U.append(p.u)
            gam.append(p.a + sgn * offset)
            other.append(p.b)
    cols = {"gamma": np.array(gam), curves[0].param2: np.array(other)}
    t0 = time.perf_counter()
    verdicts = state_verdicts(orb, np.array(U), params=cols, periods=periods)
    rows = [dict(fold=[p.a, p.b], below=verdicts[2 * i], above=verdicts[2 * i + 1]) for i, p in enumerate(pick)]
    for r in rows:
        print(f"  check at gamma_fold = {r['fold'][0]:.5f} ({curves[0].param2} = {r['fold'][1]:.5g}): "
              f"-{offset:g}: {r['below']}, +{offset:g}: {r['above']}  ({periods} periods)", flush=True)
    print(f"  checks in {time.perf_counter() - t0:.0f} s", flush=True)
    return rows


def check_file(path: str, k: int, periods: int, offset: float, device: str) -> list:
    """Time-step k points of a fold file either side of the curve for `periods` periods (one launch):
    -+ offset in Gamma on the part that runs across the rows of X, -+ offset in X (the curve's second
    parameter) on the part that runs up in Gamma at constant X."""
    from vibsand.io.orbit_io import read_fold
    from vibsand.io.states import resolve
    from vibsand.orbit.shoot import state_verdicts

    src = resolve(path, "--check-from")
    fold = read_fold(src)
    x = fold["param2"]
    xs = fold["values2"]
    upright = xs >= xs.max() - 1e-3
    across = np.flatnonzero(~upright)
    pick = list(across[np.round(np.linspace(0, across.size - 1, max(k - 1, 1))).astype(int)])
    pick.append(int(np.flatnonzero(upright)[upright.sum() // 2]))
    U, cols, rows = [], {"gamma": [], x: []}, []
    orbit = None
    for i in pick:
        st = load_state(str(src), member=int(i))
        orb = Orbit(st.params, st.effects, st.cells, periods=2, drive=st.drive, device=device,
                    strobe_phase=st.phase)
        orbit = orbit or orb
        step = (offset, 0.0) if not upright[i] else (0.0, offset)
        for sgn in (-1.0, 1.0):
            U.append(orb.pack(st.h, st.v))
            cols["gamma"].append(st.params["gamma"] + sgn * step[0])
            cols[x].append(st.params[x] + sgn * step[1])
        rows.append(dict(fold=[float(fold["values"][i]), float(xs[i])], across="gamma" if not upright[i] else x))
    v = state_verdicts(orbit, np.array(U), params={kk: np.array(vv) for kk, vv in cols.items()}, periods=periods)
    for j, r in enumerate(rows):
        r["below"], r["above"] = (v[2 * j], v[2 * j + 1])
        print(f"  check at gamma = {r['fold'][0]:.5f}, {x} = {r['fold'][1]:.5g}, across in {r['across']}: "
              f"-{offset:g}: {r['below']}, +{offset:g}: {r['above']}  ({periods} periods)", flush=True)
    return rows


def write_fold_file(orb, cur, path: str, source: str) -> None:
    """The curve's states at phase 0 (as the state it started from) into a fold file."""
    import dataclasses

    from vibsand.io.orbit_io import write_fold
    from vibsand.orbit.fold import states_at
    from vibsand.orbit.shoot import state_verdicts

    U = states_at(orb, cur, 0.0)
    at0 = dataclasses.replace(orb, strobe_phase=0.0)
    cols = {cur.param: np.array([p.a for p in cur.points]), cur.param2: np.array([p.b for p in cur.points])}
    for p, u in zip(cur.points, U):
        p.amplitude = float(at0.amplitude(u))
    write_fold(path, at0, cur, U, state_verdicts(at0, U, params=cols), source=f"{source}: fold curve")
    print(f"wrote {path} ({len(cur.points)} points)", flush=True)


def figure(out: dict, folder: Path, name: str = "fold_curves.png") -> Path:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    planes = out["planes"]
    fig, axes = plt.subplots(1, len(planes), figsize=(4.2 * len(planes), 4.0), squeeze=False)
    for ax, (x, pl) in zip(axes[0], planes.items()):
        for b in pl["branches"]:
            c = np.array(b["curve"])
            ax.plot(c[:, 1], c[:, 0], ".-", color="C3", ms=3, lw=1.6)
            for cx in b["cusps"]:
                ax.plot(cx[1], cx[0], "*", color="k", ms=12, mfc="w")
        ax.plot(pl["start"][1], pl["start"][0], "o", color="C0", ms=7, label="the oscillon's fold")
        ax.set_xlabel(x)
        par = out.get("param", "gamma")
        ax.set_ylabel(f"{par} at the fold")
        ax.set_title(f"lowest {par} {pl['lowest_' + par]:.3f}", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    what = "the boundary of where it exists" if out.get("param", "gamma") == "gamma" else \
        "below alpha_fold (towards the line) the oscillon has gone"
    fig.suptitle(f"fold curves of the radial oscillon ({out['cells']} cells): {what}; cusps as stars", fontsize=10)
    fig.tight_layout()
    folder.mkdir(parents=True, exist_ok=True)
    p = folder / name
    fig.savefig(p, dpi=120)
    plt.close(fig)
    return p


if __name__ == "__main__":
    raise SystemExit(argtypes.run_script(main))
