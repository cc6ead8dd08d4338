#!/usr/bin/env python3
"""Make the built-in states (vibsand/builtin_states/*.h5, package data; vibsand.io.states).

radial-oscillon: the built-in scene ``radial-oscillon`` (the oscillon of
docs/radial-oscillon.md grown from its seeded initial condition) run in float64 for 300
periods without snapshots; the file's final state is the state. The script checks that it is
the exact period-2 localized state (verdict "oscillon", d2/d1 < 1e-9 over the last periods)
and exits 1 otherwise.

    python scripts/make_states.py [--out vibsand/builtin_states] [--periods 300]
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from vibsand.cli import argtypes
from vibsand.io.states import STATE_DIR, load_state
from vibsand.kernels.observe import OBS
from vibsand.scan.runner import run_scene
from vibsand.scan.scene import builtin_path, parse_scene


def _replace_once(text: str, old: str, new: str) -> str:
    if text.count(old) != 1:
        raise SystemExit(f"make_states: the built-in scene no longer has exactly one {old!r}")
    return text.replace(old, new)


def state_scene_text(periods: int) -> str:
    """The radial-oscillon scene in float64, `periods` long, final state only."""
    text = builtin_path("radial-oscillon").read_text(encoding="utf-8")
    text = _replace_once(text, 'name = "radial-oscillon"', 'name = "radial-oscillon-state"')
    text = _replace_once(text, "periods = 300", f"periods = {periods}")
    text = _replace_once(text, 'precision = "float32"', 'precision = "float64"')
    text = _replace_once(text, "snapshots = true", "snapshots = false")
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(STATE_DIR), help="folder of the state files")
    ap.add_argument("--periods", type=argtypes.int_at_least(60), default=300)
    args = ap.parse_args(argv)
    out = Path(args.out) / "radial-oscillon.h5"
    out.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    s = run_scene(parse_scene(state_scene_text(args.periods), name="radial-oscillon-state",
                              origin="scripts/make_states.py"), out, overwrite=True, progress=False)
    wall = time.perf_counter() - t0
    from vibsand.io.store import ScanFile

    with ScanFile.open(out) as f:
        o = f.obs(i=0)[-50:]
    ratio = float(np.max(o[:, OBS["d2"]]) / np.min(o[:, OBS["d1"]]))
    st = load_state(out, member=0)
    print(f"{out}: verdict {st.verdict}, amplitude {o[-1, OBS['amp']]:.6f}, max d2 / min d1 over the last 50 "
          f"periods {ratio:.2e}, axis h {st.h[0]:.6f}, t = {st.t:.6f}, {wall:.1f} s")
    ok = st.verdict == "oscillon" and ratio < 1e-9 and s.complete
    if not ok:
        print("make_states: the grown state is not the exact period-2 oscillon", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(argtypes.run_script(main))
