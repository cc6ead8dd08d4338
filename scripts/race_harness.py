#!/usr/bin/env python3
"""Two `vibsand run`s of different scenes on one output at the same instant, N times.

Scenes A and B differ only in gamma. Each trial starts two processes that import vibsand first,
then wait for one shared start instant (plus an optional random offset, --jitter-ms) and call
`vibsand run SCENE -o OUT` on the same fresh OUT. A trial passes when exactly one run exits 0 and
the other exits 2 with one `vibsand: error:` line, and the file is complete, holds the winner's
scene text, and equals that scene's uninterrupted run dataset for dataset, bit for bit
(vibsand.io.store.differing_datasets). Anything else is counted by kind: both exited 0, a mixed file
(datasets of one scene under the other's text, or of neither), a file that does not open, ...

HDF5's own file locking is switched off in the children by default (--hdf5-locking on keeps it), so
that only vibsand's lock stands between the two runs.

    python3 scripts/race_harness.py --trials 50 --json race.json
    python3 scripts/race_harness.py --trials 3 --time-limit 120     # a smoke test

Bounded: at most --trials trials and no new trial after --time-limit seconds.
"""
from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from vibsand.errors import error_line

SCENE = """
name = "race-{tag}"
periods = 8
[model]
cells = 16
effects = ["saturation", "advection"]
drive = "delta"
[parameters]
length = 10.0
D1 = 0.3
D2 = 0.3
gamma = {gamma}
[parameters.grid]
v0 = [0.2, 0.9, 1.5]
[initial]
noise = 0.01
[record]
snapshots = true
snapshot_every = 2
[numerics]
batch_size = 1
periods_per_launch = 4
threads = 1
[verdict]
last = 4
"""

CHILD = r"""
import sys, time
from vibsand.cli.main import main
import vibsand.scan.runner, vibsand.io.store, vibsand.sim.solver   # the slow imports happen before the start instant
t = float(sys.argv[1])
while time.time() < t:
    time.sleep(max(0.0, min(0.01, t - time.time())))
sys.exit(main(sys.argv[2:]))
"""


def classify(out: Path, results: dict, refs: dict, texts: dict) -> tuple:
    """(outcome, detail) of one trial; outcome 'ok' when one run won cleanly and the other was refused."""
    import h5py

    from vibsand.io.store import ScanFile, differing_datasets

    rcs = {k: r[0] for k, r in results.items()}
    winners = [k for k, rc in rcs.items() if rc == 0]
    if len(winners) == 2:
        return "both_exit_0", ""
    if not winners:
        return "none_exit_0", json.dumps({k: (r[0], r[1][-300:]) for k, r in results.items()})
    w = winners[0]
    loser = "b" if w == "a" else "a"
    rc_l, err_l = results[loser]
    one, line = error_line(err_l)
    if rc_l != 2 or not one:
        return "loser_not_refused_cleanly", f"rc {rc_l}: {err_l[-300:]}"
    try:
        with ScanFile(h5py.File(out, "r")) as f:
            text, complete = f.scene_text, int(f.complete)
    except OSError as e:
        return "file_does_not_open", str(e)
    if text != texts[w]:
        return "mixed_label", f"winner {w}, file labelled {'a' if text == texts['a'] else 'b'}"
    if not complete:
        return "incomplete", ""
    diff = differing_datasets(refs[w], out)
    if diff:
        return "mixed_data", ",".join(diff[:5])
    return "ok", line


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=50, help="number of trials (at most)")
    ap.add_argument("--time-limit", type=float, default=900.0, help="no new trial after this many seconds")
    ap.add_argument("--jitter-ms", type=float, default=0.0,
                    help="each run starts at the shared instant plus a random offset in [0, this] ms")
    ap.add_argument("--hdf5-locking", choices=("on", "off"), default="off",
                    help="HDF5's own file locking in the runs (default off: only vibsand's lock guards)")
    ap.add_argument("--workdir", default=None, help="directory for scenes and outputs (default: a temporary one)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", default=None, help="write the counts and every trial's outcome here")
    args = ap.parse_args(argv)
    if not 1 <= args.trials <= 10000:
        print(f"race_harness: error: --trials = {args.trials}: allowed range is [1, 10000]", file=sys.stderr)
        return 2
    from vibsand.scan.runner import run_scene
    from vibsand.scan.scene import parse_scene
    from vibsand.sim.machine import describe

    rng = random.Random(args.seed)
    work = Path(args.workdir or tempfile.mkdtemp(prefix="race-"))
    work.mkdir(parents=True, exist_ok=True)
    texts, files, refs = {}, {}, {}
    for tag, gamma in (("a", 2.5), ("b", 3.0)):
        texts[tag] = SCENE.format(tag=tag, gamma=gamma)
        files[tag] = work / f"{tag}.toml"
        files[tag].write_text(texts[tag])
        refs[tag] = work / f"ref-{tag}.h5"
        if refs[tag].exists():
            refs[tag].unlink()
        run_scene(parse_scene(texts[tag], name=f"race-{tag}", origin=str(files[tag])), refs[tag], progress=False)
    env = dict(os.environ)
    if args.hdf5_locking == "off":
        env["HDF5_USE_FILE_LOCKING"] = "FALSE"
    counts, trials = {}, []
    t_start = time.time()
    for k in range(args.trials):
        if time.time() - t_start > args.time_limit:
            break
        out = work / f"out-{k}.h5"
        for p in (out, out.with_name(out.name + ".lock")):
            if p.exists():
                p.unlink()
        t0 = time.time() + 4.0  # both processes are importing by then
        procs = {}
        for tag in ("a", "b"):
            start = t0 + rng.uniform(0.0, args.jitter_ms / 1000.0)
            procs[tag] = subprocess.Popen([sys.executable, "-c", CHILD, repr(start), "run", str(files[tag]), "-o",
                                           str(out), "--no-progress"], stdout=subprocess.PIPE,
                                          stderr=subprocess.PIPE, text=True, env=env, cwd=work)
        results = {}
        for tag, p in procs.items():
            try:
                so, se = p.communicate(timeout=300)
            except subprocess.TimeoutExpired:
                p.kill()
                so, se = p.communicate()
            results[tag] = (p.returncode, se)
        outcome, detail = classify(out, results, refs, texts)
        winner = [t for t, r in results.items() if r[0] == 0]
        counts[outcome] = counts.get(outcome, 0) + 1
        trials.append({"trial": k, "outcome": outcome, "winner": winner[0] if len(winner) == 1 else None,
                       "rc": {t: r[0] for t, r in results.items()}, "detail": detail})
        print(f"trial {k}: {outcome} (winner {trials[-1]['winner']}; {detail[:120]})", flush=True)
        if outcome == "ok":
            for p in (out, out.with_name(out.name + ".journal")):
                if p.is_file():
                    p.unlink()
    n = len(trials)
    wins = {t: sum(1 for x in trials if x["outcome"] == "ok" and x["winner"] == t) for t in ("a", "b")}
    lost_race = sum(1 for x in trials if x["outcome"] == "ok" and "another vibsand run" in x["detail"])
    print(f"{n} trials in {time.time() - t_start:.0f} s: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
          + f"; A won {wins['a']}, B won {wins['b']}; the loser was refused by the lock in {lost_race}, by the "
          f"finished file's scene text in {counts.get('ok', 0) - lost_race}")
    if args.json:
        doc = {"machine": describe("cpu", argv=argv), "trials": n, "counts": counts, "wins": wins, "refused_by_lock": lost_race,
               "jitter_ms": args.jitter_ms, "hdf5_locking": args.hdf5_locking, "records": trials}
        Path(args.json).write_text(json.dumps(doc, indent=1))
    return 0 if counts.get("ok", 0) == n else 1


if __name__ == "__main__":
    sys.exit(main())
