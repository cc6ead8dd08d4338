#!/usr/bin/env python3
"""Is there a planar oscillon? The radial oscillon laid out as a planar layer, and where it goes.

1. ``--write-state``: the built-in state ``radial-oscillon-as-planar`` (package data): the
   shipped radial oscillon's h(r), v(r) as a planar h(x), v(x) on 0 <= x <= L with walls at
   both ends, i.e. one half of a mirror-symmetric layer (the wall at x = 0 is the mirror
   plane). It is an initial condition, not a solution of the planar problem.
2. Time-steps it at the radial oscillon's own parameters for --periods periods and reports the
   verdict and the amplitude; if the end state is periodic, converges it with Newton
   (``vibsand.orbit.shoot``) and reports its multipliers.
The hypercube search over the hysteresis and transport parameters is the built-in scene
``planar-search`` (`vibsand run planar-search`), seeded with this state.

    python scripts/planar_question.py --write-state --json docs/planar_question.json
"""
from __future__ import annotations

import argparse
import sys
import time

from vibsand.cli import argtypes
from vibsand.io.orbit_io import write_states
from vibsand.io.states import STATE_DIR, load_state
from vibsand.orbit.shoot import Orbit, newton
from vibsand.scan.verdict import VERDICTS, Thresholds, classify
from vibsand.sim import machine
from vibsand.sim.solver import Effects

NAME = "radial-oscillon-as-planar"


def planar_orbit(st, device="cpu"):
    return Orbit(st.params, Effects.oscillon(geometry="planar", boundary="wall"), st.cells, periods=2, device=device)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", type=argtypes.device(), default="cpu")
    ap.add_argument("--periods", type=argtypes.int_at_least(50), default=300)
    ap.add_argument("--write-state", action="store_true", help=f"(re)write the built-in state {NAME}")
    ap.add_argument("--json", default="planar_question.json")
    args = ap.parse_args(argv)
    args.device = argtypes.require_device(ap, args.device)
    t0 = time.perf_counter()
    st = load_state("radial-oscillon")
    orb = planar_orbit(st, args.device)
    u = orb.pack(st.h, st.v)
    if args.write_state:
        write_states(STATE_DIR / f"{NAME}.h5", fmt="vibsand-states", orbits=[orb], U=u[None], t=st.t,
                     verdicts=["not run"],
                     attrs=dict(source="builtin:radial-oscillon as a planar layer (scripts/planar_question.py)"))
    res = dict(machine=machine.describe(args.device, argv=argv), state=NAME)
    ens = orb.ensemble(u)
    obs = ens.run(args.periods).obs
    code, met = classify(obs[:, -50:], ens.status.numpy(), orb.params["length"], Thresholds())
    amp = obs[0, :, 1]
    res["time_stepping"] = dict(periods=obs.shape[1], verdict=VERDICTS[int(code[0])], amp_first=float(amp[0]),
                                amp_last=float(amp[-1]), **{k: float(x[0]) for k, x in met.items()})
    print("planar layer from the radial oscillon:", res["time_stepping"], flush=True)
    if VERDICTS[int(code[0])] not in ("flat", "invalid"):
        h, v = ens.state()
        nw = newton(orb, orb.pack(h[0], v[0]))
        res["newton"] = nw.to_json(orb)
        print("Newton from the end state:", {k: res["newton"][k] for k in ("converged", "max_multiplier", "stable")})
    machine.write_result(args.json, res, t0)
    return 0


if __name__ == "__main__":
    sys.exit(argtypes.run_script(main))
