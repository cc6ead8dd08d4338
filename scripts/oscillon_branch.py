#!/usr/bin/env python3
"""The radial oscillon as an exact periodic state: Newton, stability checks, its Gamma branch.

A thin example over vibsand.orbit.shoot and vibsand.orbit.branch (docs/oscillons.md has the results):

1. grow the oscillon from its seeded initial condition for --grow periods (float32, as the
   default scene does), then converge it with Newton in float64 (residuals printed);
   compare with the state that long time stepping reaches from the same start;
2. check both stability answers by time stepping: a small perturbation along the leading
   Floquet vector of the stable state decays, and one of a state on the unstable part of the
   branch grows, each at its multiplier's rate (projection on the left Floquet vector);
3. continue it in Gamma down round the low-Gamma fold and up to the drive's period doubling,
   writing both branches (`vibsand plot BRANCH.h5` draws them);
4. time-step the state at Gamma steps of --scan-step across the fold, for --scan-periods
   periods each, and report the last Gamma where it survives and the first where it decays.

    python scripts/oscillon_branch.py --out docs/img --json docs/oscillon_branch.json
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from vibsand.cli import argtypes
from vibsand.io.orbit_io import write_branch
from vibsand.io.states import load_state
from vibsand.orbit.branch import continue_branch
from vibsand.orbit.shoot import Orbit, newton
from vibsand.scan.verdict import VERDICTS, Thresholds, classify
from vibsand.sim import machine
from vibsand.sim.params import ParamTable
from vibsand.sim.solver import Ensemble


def grow(st, periods, device):
    """The oscillon grown from the shipped state's own parameters and seeded initial condition."""
    prm = dict(st.params)
    ens = Ensemble(ParamTable({k: np.array([v]) for k, v in prm.items()}), effects=st.effects, n_cells=st.cells,
                   precision="float32", device=device, ic="oscillon", seeds=[368])
    ens.run(periods)
    h, v = ens.state()
    return h[0].astype(np.float64), v[0].astype(np.float64)


def leading_rate(orb, u, fl, j=0, eps=1e-6, maps=3):
    """Time-step u + eps Re(r_j) `maps` times; the measured ratios of l_j^T (x_k - u)."""
    x = u + eps * np.real(fl.right[:, j])
    left = fl.left[:, j]
    c = [left @ (x - u)]
    for _ in range(maps):
        x = orb.flow(x[None])[0][0]
        c.append(left @ (x - u))
    ratios = [complex(c[k + 1] / c[k]) for k in range(maps)]
    s = complex(fl.multipliers[j])
    return dict(multiplier=[s.real, s.imag], measured=[[r.real, r.imag] for r in ratios],
                rel_error=max(abs(r - s) / abs(s) for r in ratios))


def scan(st, u, gammas, periods, device):
    """Time-step the state at each Gamma (float64); the verdicts over the last 50 periods."""
    m = len(gammas)
    orb = Orbit(st.params, st.effects, st.cells, device=device)
    ens = orb.ensemble(np.repeat(np.asarray(u)[None], m, 0), params={"gamma": gammas})
    obs = ens.run(periods).obs
    code, met = classify(obs[:, -50:], ens.status.numpy(), ens.params["length"], Thresholds(), radial=True)
    return [dict(gamma=float(g), verdict=VERDICTS[int(c)], amp=float(a)) for g, c, a in zip(gammas, code, met["amp_max"])]


def stages_1_to_4(args, st, orb, res, out, t0):
    h, v = grow(st, args.grow, args.device)
    u_grown = orb.pack(h, v)
    nw = newton(orb, u_grown, progress=lambda i, r: print(f"Newton iteration {i}: relative residual {r:.3e}", flush=True))
    res["newton"] = nw.to_json(orb) | dict(grown_periods=args.grow, jacobian_s=nw.jacobian_s)
    # the same start, time-stepped in float64 for --long more periods (an even number: same phase)
    x = u_grown
    for _ in range(args.long // 2):
        x = orb.flow(x[None])[0][0]
    diff = float(np.abs(x - nw.u).max() / np.abs(nw.u).max())
    res["newton"]["vs_time_stepping"] = dict(periods=args.grow + 2 * (args.long // 2), rel_max_diff=diff)
    print(f"Newton state vs {args.long} more periods of time stepping: max relative difference {diff:.2e}", flush=True)
    res["stable_check"] = leading_rate(orb, nw.u, nw.floquet)
    print("stable state, leading multiplier vs time stepping:", res["stable_check"], flush=True)
    # 2./3. the branch down round the fold (and back up the unstable part), then up
    progress = progress_printer(t0)
    down = continue_branch(orb, nw.u, "gamma", 2.9, ds=0.02, max_points=args.down_points, progress=progress)
    write_branch(out / "oscillon_branch_down.h5", orb, down, ["oscillon"] * len(down.points),
                 source="radial-oscillon")
    res["branch_down"] = down.to_json()
    unstable = [p for p in down.points if not p.stable]
    if unstable:
        p = unstable[min(len(unstable) - 1, len(unstable) // 2)]
        o2 = orb.with_param("gamma", p.lam)
        res["unstable_check"] = dict(gamma=p.lam, **leading_rate(o2, p.u, p.floquet))
        print("unstable state, leading multiplier vs time stepping:", res["unstable_check"], flush=True)
    if not args.skip_up:
        up = continue_branch(orb, nw.u, "gamma", 3.7241, ds=0.02, max_points=200, progress=progress)
        write_branch(out / "oscillon_branch_up.h5", orb, up, ["oscillon"] * len(up.points), source="radial-oscillon")
        res["branch_up"] = up.to_json()
    # 4. time stepping across the fold
    folds = [b["param"] for b in down.bifurcations if b["kind"] == "fold"]
    if folds:
        g0 = np.floor(folds[0] / args.scan_step) * args.scan_step
        gam = np.round(g0 + args.scan_step * np.arange(-3, 5), 6)
        sc = scan(st, nw.u, gam, args.scan_periods, args.device)
        alive = [r["gamma"] for r in sc if r["verdict"] == "oscillon"]
        dead = [r["gamma"] for r in sc if r["verdict"] != "oscillon"]
        res["scan"] = dict(step=args.scan_step, periods=args.scan_periods, members=sc,
                           last_decaying=max([g for g in dead if not alive or g < min(alive)], default=None),
                           first_surviving=min(alive, default=None), fold=folds[0])
        print("time-stepping scan:", res["scan"], flush=True)
    res["_newton"] = nw


def progress_printer(t0):
    def progress(p):
        print(f"  gamma {p.lam:.5f} amp {p.amplitude:.4f} max|s| {p.floquet.max_multiplier:.4f} "
              f"{'stable' if p.stable else 'unstable'} ({time.perf_counter() - t0:.0f} s)", flush=True)
    return progress


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", type=argtypes.device(), default="cpu")
    ap.add_argument("--grow", type=argtypes.int_at_least(25), default=200, help="periods grown from the IC")
    ap.add_argument("--long", type=argtypes.int_at_least(25), default=400, help="periods of the long time-stepping check")
    ap.add_argument("--down-points", type=argtypes.int_at_least(2), default=40)
    ap.add_argument("--scan-step", type=float, default=0.01)
    ap.add_argument("--scan-periods", type=argtypes.int_at_least(75), default=500)
    ap.add_argument("--skip-up", action="store_true", help="no continuation up to the drive's period doubling")
    ap.add_argument("--fold-b1", type=argtypes.scan(0), default=None, metavar="START,STOP,STEP",
                    help="B1 values at which to locate the low-Gamma fold (the fold line over an existence map)")
    ap.add_argument("--fold-start", type=float, default=3.1, help="Gamma where each fold search starts")
    ap.add_argument("--only-folds", action="store_true", help="only the fold line (stage 5)")
    ap.add_argument("--out", default=".")
    ap.add_argument("--json", default="oscillon_branch.json")
    args = ap.parse_args(argv)
    args.device = argtypes.require_device(ap, args.device)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    res = dict(machine=machine.describe(args.device, argv=argv))
    t0 = time.perf_counter()
    st = load_state("radial-oscillon")
    orb = Orbit(st.params, st.effects, st.cells, periods=2, device=args.device)
    if args.only_folds:
        nw = newton(orb, orb.pack(st.h, st.v))
    else:
        stages_1_to_4(args, st, orb, res, out, t0)
        nw = res.pop("_newton")
    # 5. the fold line: at each B1, Newton at --fold-start, then down in Gamma to the first fold
    if args.fold_b1:
        line = []
        progress = progress_printer(t0)
        a, b, step = args.fold_b1
        for b1 in np.round(np.arange(a, b + 0.5 * step, step), 6):
            ob = Orbit({**st.params, "B1": b1, "gamma": args.fold_start}, st.effects, st.cells, periods=2,
                       device=args.device)
            start = newton(ob, nw.u)
            if not start.converged:
                line.append(dict(B1=float(b1), fold=None, reason=start.reason))
                continue
            fb = continue_branch(ob, start.u, "gamma", 2.5, ds=0.02, max_points=40, stop_after=("fold",),
                                 progress=progress)
            write_branch(out / f"fold_B1_{b1:g}.h5", ob, fb, ["oscillon"] * len(fb.points), source="radial-oscillon")
            f = [b["param"] for b in fb.bifurcations if b["kind"] == "fold"]
            line.append(dict(B1=float(b1), fold=f[0] if f else None, points=len(fb.points), wall_s=fb.wall_s,
                             reason=fb.stop_reason))
            print(f"B1 = {b1:g}: fold at Gamma = {line[-1]['fold']}", flush=True)
        res["fold_line"] = line
    machine.write_result(args.json, res, t0)
    return 0


if __name__ == "__main__":
    sys.exit(argtypes.run_script(main))
