#!/usr/bin/env python3
"""The radial oscillon where its fold curve reaches lowest in Gamma: exact state, stability, branch, shape.

A thin example over vibsand.orbit (docs/oscillons.md, "Where the oscillon region reaches lowest"):
from a fold file (`vibsand continue --fold`, or scripts/fold_curves.py --fold-file) it takes the
point of lowest Gamma among those clear of a cusp (|c2| above --c2-min of its largest value),
time-steps the fold state --periods periods at Gamma_fold + --offset (it falls onto the stable
state born in the fold), converges it by Newton (the exact 2-period state and its multipliers),
continues it in Gamma down to its fold and up by --up, and measures its shape in the two
phases of its cycle: the peak's height over its diameter at half height (a jet) and the
crater's depth and rim. Writes the state as a shoot file (the built-in state's format), its
branch, JSON and two figures. The shape is read at --phases strobe phases a period over its
two-period cycle (``Orbit.shift``): the tallest and the deepest moment of the centre.

    python scripts/low_oscillon.py FOLDS.h5 --out docs/img --state vibsand/builtin_states/radial-oscillon-low.h5 \\
        --json docs/low_oscillon.json
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from vibsand.cli import argtypes
from vibsand.io.orbit_io import read_fold, write_branch, write_shoot
from vibsand.io.states import load_state, resolve
from vibsand.orbit.branch import continue_branch
from vibsand.orbit.fold import MID_FLIGHT
from vibsand.orbit.shoot import Orbit, newton, state_verdicts
from vibsand.sim import machine


def shape(r, h) -> dict:
    """The peak's height above the far layer, its half width at half height, their ratio; the
    crater's depth below the far layer and the rim's height above it."""
    far = float(np.median(h[-max(4, h.size // 8):]))
    top = float(h[0] - far)
    half = np.flatnonzero(h - far < 0.5 * top) if top > 0 else np.array([])
    width = float(r[half[0]]) if half.size else float("nan")
    return dict(peak=top, half_width=width, aspect=top / (2 * width) if width == width and width > 0 else float("nan"),
                centre_depth=float(far - h[0]), rim=float(h.max() - far), far=far)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folds", help="a fold file of the radial oscillon (or a built-in one: radial-oscillon-folds)")
    ap.add_argument("--member", type=argtypes.int_at_least(0), default=None,
                    help="take this point of the curve instead of the lowest clear of a cusp")
    ap.add_argument("--c2-min", type=float, default=0.25, help="points with |c2| below this share of its largest "
                                                               "are too near a cusp (default 0.25)")
    ap.add_argument("--offset", type=float, default=0.03, help="Gamma above the fold to take the state at")
    ap.add_argument("--periods", type=argtypes.int_at_least(1), default=300, help="time steps onto the stable state")
    ap.add_argument("--up", type=float, default=0.6, help="continue the branch this far up in Gamma")
    ap.add_argument("--max-points", type=argtypes.int_at_least(2), default=60,
                    help="points per branch at most (the branch down stops at its fold before that)")
    ap.add_argument("--phases", type=argtypes.int_at_least(1), default=16, help="strobe phases a period the shape is looked at")
    ap.add_argument("--device", default="cpu", type=argtypes.device())
    ap.add_argument("--state", default=None, help="write the exact state here (a shoot file)")
    ap.add_argument("--branch", default=None, help="write its branch here")
    ap.add_argument("--out", default=None, help="folder of the figures")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    argtypes.require_device(ap, args.device)
    t0 = time.perf_counter()
    path = resolve(args.folds, "folds")
    fold = read_fold(path)
    c2 = np.abs(fold["c2"])
    ok = np.flatnonzero(c2 >= args.c2_min * c2.max())
    k = int(ok[np.argmin(fold["values"][ok])]) if args.member is None else args.member
    if not 0 <= k < fold["values"].size:
        ap.error(f"argument --member: {k}: allowed range is [0, {fold['values'].size - 1}]")
    st = load_state(args.folds, member=k)
    g_fold = float(fold["values"][k])
    print(f"fold point {k}: gamma = {g_fold:.5f}, {fold['param2']} = {fold['values2'][k]:.5f}", flush=True)
    base = Orbit({**st.params, "gamma": g_fold + args.offset}, st.effects, st.cells, periods=2, drive=st.drive,
                 device=args.device, strobe_phase=st.phase)
    u = base.pack(st.h, st.v)
    ens = base.ensemble(u[None])
    ens.advance(args.periods)
    h1, v1 = ens.state()
    res = newton(base, base.pack(h1, v1)[0])
    fl = res.floquet
    print(f"Newton at gamma = {g_fold + args.offset:.5f}: converged {res.converged}, residuals "
          f"{[f'{x:.2e}' for x in res.residuals]}, max |s| = {fl.max_multiplier:.4f}", flush=True)
    out = dict(machine=machine.describe(args.device), fold_file=args.folds, member=k, gamma_fold=g_fold,
               params={k2: st.params[k2] for k2 in ("gamma", "omega", "B1", "eta", "kappa", "v_f", "D1", "D2", "B0")},
               gamma=g_fold + args.offset, converged=bool(res.converged), residuals=res.residuals,
               multipliers=[[float(s.real), float(s.imag)] for s in fl.multipliers[:6]],
               max_multiplier=fl.max_multiplier, stable=bool(fl.stable), amplitude=res.amplitude)
    out["params"]["gamma"] = g_fold + args.offset
    verdict = state_verdicts(base, res.u)[0]
    out["verdict"] = verdict
    if args.state:
        write_shoot(args.state, base, res, verdict, source=f"{Path(args.folds).name} member {k}: the oscillon "
                                                           f"{args.offset:g} above its fold, by Newton")
    # its shape over the two periods of its cycle, at --phases strobe phases a period: the peak's
    # tallest moment (height over diameter: a jet) and the crater's deepest (depth, rim)
    P1 = base.flow(res.u[None], periods=1)[0][0]
    r = (np.arange(base.cells) + 0.5) * base.params["length"] / base.cells
    frames = []
    for k2 in range(args.phases):
        ph = k2 / args.phases
        U2 = np.vstack([res.u, P1]) if k2 == 0 else base.shift(np.vstack([res.u, P1]), ph)[0]
        frames += [(ph, 0, base.unpack(U2[0])[0]), (ph, 1, base.unpack(U2[1])[0])]
    tall = max(frames, key=lambda f: f[2][0])
    deep = min(frames, key=lambda f: f[2][0])
    peak, crater = tall[2], deep[2]
    out["shape"] = dict(peak=dict(shape(r, peak), phase=tall[0] + tall[1]), crater=dict(shape(r, crater),
                                                                                      phase=deep[0] + deep[1]))
    print(f"shape: {out['shape']}", flush=True)
    # its branch in Gamma (at mid-flight, where the strobe never meets a kick), down to its fold and up
    half, orb_half = base.shift(res.u[None], MID_FLIGHT)
    branches = {}
    for name, to in (("down", g_fold - 0.1), ("up", min(g_fold + args.up, 3.72))):
        br = continue_branch(orb_half, half[0], "gamma", to, stop_after=("fold",) if name == "down" else (),
                             max_points=args.max_points, ds_max=0.05)
        branches[name] = br
        out[f"branch_{name}"] = br.to_json()
        print(f"branch {name}: {len(br.points)} points, {br.stop_reason}; bifurcations "
              f"{[(b['kind'], round(b['param'], 5)) for b in br.bifurcations]}", flush=True)
    if args.branch:
        br = branches["up"]
        U = np.array([p.u for p in br.points])
        at0 = dataclasses.replace(orb_half, strobe_phase=0.0)
        U0 = orb_half.shift(U, 0.0, params={"gamma": br.values})[0]
        for p, u0 in zip(br.points, U0):
            p.u, p.amplitude = u0, float(at0.amplitude(u0))
        write_branch(args.branch, at0, br, state_verdicts(at0, U0, param="gamma", values=br.values),
                     source="the low-Gamma radial oscillon")
    if args.out:
        out["figures"] = [str(p) for p in figures(r, peak, crater, branches, out, Path(args.out))]
    out["wall_s"] = time.perf_counter() - t0
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=float))
    return 0


def figures(r, peak, crater, branches, out, folder: Path):
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    from vibsand.viz.radial import radial_pair

    folder.mkdir(parents=True, exist_ok=True)
    p1 = radial_pair(r, peak, crater, folder / "low_oscillon_surface.png", labels=("peak phase", "crater phase"),
                     title=f"the radial oscillon at Gamma = {out['gamma']:.4f} (fold {out['gamma_fold']:.4f}): its tallest "
                     "and deepest moments")
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    ax[0].plot(r, peak, label=f"tallest (phase {out['shape']['peak']['phase']:.3f} periods)")
    ax[0].plot(r, crater, label=f"deepest (phase {out['shape']['crater']['phase']:.3f} periods)")
    ax[0].set_xlabel("r [h0]")
    ax[0].set_ylabel("h [h0]")
    ax[0].legend(fontsize=8)
    for name, br in branches.items():
        ax[1].plot(br.values, br.amplitude, ".-", ms=3, label=f"branch ({name})")
    ax[1].axvline(out["gamma_fold"], color="k", lw=0.8, ls="--", label="fold")
    ax[1].set_xlabel("Gamma")
    ax[1].set_ylabel("amplitude (mid-flight) [h0]")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    p2 = folder / "low_oscillon.png"
    fig.savefig(p2, dpi=120)
    plt.close(fig)
    return [p1, p2]


if __name__ == "__main__":
    raise SystemExit(argtypes.run_script(main))
