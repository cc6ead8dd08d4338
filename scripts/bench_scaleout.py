"""Scale-out benchmark: one scan on 1, 2, ... Dask workers against a single-process run.

    python3 scripts/bench_scaleout.py --device cpu --workers 1,2 --json docs/scale-out.json
    python3 scripts/bench_scaleout.py --device cuda --workers 1,2,4,8 --grid 16 --periods 200

The scan is the built-in oscillon-map scene (every effect, ball drive, the paper's localized
initial condition) at a chosen size: a --grid x --grid Gamma x omega grid, --periods periods,
--cells cells, --repeats seeds per point. For each worker count a local cluster is started
(one worker process per core or per GPU, one thread each), every worker loads the scan's
kernels once (warm-up, timed apart), and the scan runs into its own HDF5 file; then the
file is compared with the single-process run's dataset by dataset, bit for bit (NaN padding
included). Worker counts are run interleaved --rounds times; the table gives the median and
the best scan time. Prints the table and writes it, with the machine, as JSON.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vibsand.cli import argtypes
from vibsand.errors import InputError  # noqa: E402
from vibsand.io.store import differing_datasets  # noqa: E402
from vibsand.scan.scene import builtin_path, parse_scene  # noqa: E402
from vibsand.scan.verdict import LAST_MIN  # noqa: E402
from vibsand.sim import machine  # noqa: E402


def scene_text(grid: int, periods: int, cells: int, repeats: int, batch_size: int) -> str:
    """oscillon-map at another size (same physics, same ranges)."""
    text = builtin_path("oscillon-map").read_text(encoding="utf-8")
    # (the start of a line of the scene, the line that replaces it)
    lines = (("periods =", f"periods = {periods}"),
             ("cells =", f"cells = {cells}"),
             ("gamma = {", f"gamma = {{ start = 2.1, stop = 2.9, num = {grid} }}"),
             ("omega = {", f"omega = {{ start = 1.2, stop = 2.0, num = {grid} }}"),
             ("batch_size =", f"batch_size = {batch_size}"),
             ("last =", f"last = {min(50, periods)}"))
    out = []
    for line in text.splitlines():
        s = line.strip()
        out.append(next((new for start, new in lines if s.startswith(start)), line))
    text = "\n".join(out) + "\n"
    if repeats > 1:
        text += f"\n[seeds]\nrepeats = {repeats}\n"
    return text


def bit_equal(a, b) -> tuple[bool, list]:
    bad = differing_datasets(a, b)
    return not bad, bad


def _warm(scene_text_, name, device, dask_worker=None):
    """On a worker: load every kernel of the scan (one member per ensemble group, one period)."""
    from vibsand.scan.batch import make_ensemble
    from vibsand.scan.distributed import PLUGIN_NAME
    from vibsand.scan.scene import parse_scene as ps

    sc = ps(scene_text_, name=name)
    dev = dask_worker.plugins[PLUGIN_NAME].device
    seen = {}
    for i, k in enumerate(sc.members.group_keys()):
        seen.setdefault(k, i)
    t = time.perf_counter()
    for k, i in seen.items():
        make_ensemble(sc, k, np.array([i]), dev).advance(1)
    return time.perf_counter() - t


def machine_busy_s():
    """CPU-seconds the whole machine has been busy (all processes), from /proc/stat; None elsewhere."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):  # pragma: no cover
        return None
    idle = v[3] + (v[4] if len(v) > 4 else 0)
    return (sum(v[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def _proc_cpu_s():
    t = os.times()
    return t.user + t.system


def loadavg():
    try:
        return list(os.getloadavg())
    except OSError:  # pragma: no cover
        return None


def summarize(runs, single, members, dev) -> list:
    """Print the table of the clean runs (and same-round pairs); return its rows.

    Two measures of scaling: the wall-clock speed-up of the medians, and one that the
    machine's own speed drift cancels from: ``scaling = n * u_n / u_1`` with the
    utilization ``u = (CPU time the workers spent in chunks) / (n * scan wall time)``, i.e.
    the fraction of worker time that computed members (idle tails, Dask, the client and
    other processes are what it loses).
    """
    def util(x):
        return sum(w["cpu_seconds"] for w in x["per_worker"].values()) / (x["workers"] * x["scan_s"])

    by_n = {}
    for row in runs:
        row["utilization"] = util(row)
        if row["clean"]:
            by_n.setdefault(row["workers"], []).append(row)
    dropped = [(x["workers"], x["round"]) for x in runs if not x["clean"]]
    if dropped:
        print("\nleft out of the table (other processes used cores meanwhile): "
              + ", ".join(f"{w} workers run {i}" for w, i in dropped))
    base = statistics.median(x["scan_s"] for x in by_n[1]) if 1 in by_n else None
    u1 = statistics.median(x["utilization"] for x in by_n[1]) if 1 in by_n else None
    table = []
    for n, rows in sorted(by_n.items()):
        med = statistics.median(x["scan_s"] for x in rows)
        u = statistics.median(x["utilization"] for x in rows)
        table.append({"workers": n, "devices": rows[0]["devices"], "runs": len(rows), "scan_s_median": med,
                      "scan_s_best": min(x["scan_s"] for x in rows), "scan_s_all": sorted(x["scan_s"] for x in rows),
                      "startup_s": statistics.median(x["startup_s"] for x in rows),
                      "warmup_s": statistics.median(x["warmup_s"] for x in rows),
                      "members_per_s": members / med, "worker_s_per_member": med * n / members,
                      "chunk_cpu_s_per_member": statistics.median(x["chunk_cpu_s_per_member"] for x in rows),
                      "total_s_median": statistics.median(x["total_s"] for x in rows),
                      "utilization": u, "scaling": n * u / u1 if u1 else None,
                      "speedup": base / med if base else None,
                      "speedup_vs_single": single["seconds"] / med if single else None,
                      "bit_equal_to_single": all(x["bit_equal_to_single"] for x in rows) if single else None})
    print()
    f2 = lambda x, w=9: f"{x:{w}.2f}" if x is not None else f"{'-':>{w}}"  # noqa: E731
    print(f"{'workers':>7} {'devices':>8} {'runs':>4} {'scan s':>8} {'best s':>8} {'total s':>8} {'members/s':>10} "
          f"{'worker-s/member':>16} {'CPU-s/member':>13} {'util.':>6} {'scaling':>8} {'speed-up':>9} {'(total)':>8} "
          f"{'bit-equal':>9}")
    if single:
        print(f"{'single':>7} {dev:>8} {1:4d} {single['seconds']:8.2f} {single['seconds']:8.2f} {'':>8} "
              f"{single['members_per_s']:10.3f} {single['seconds'] / members:16.3f} "
              f"{single['cpu_s'] / members:13.3f} {'':>6} {'':>8} {'':>9} {'':>8} {'(ref)':>9}")
    t1 = next((t["total_s_median"] for t in table if t["workers"] == 1), None)
    for t in table:
        d = ",".join(sorted(set(t["devices"])))
        t["speedup_total"] = t1 / t["total_s_median"] if t1 else None
        print(f"{t['workers']:7d} {d:>8} {t['runs']:4d} {t['scan_s_median']:8.2f} {t['scan_s_best']:8.2f} "
              f"{t['total_s_median']:8.2f} {t['members_per_s']:10.3f} {t['worker_s_per_member']:16.3f} "
              f"{t['chunk_cpu_s_per_member']:13.3f} {t['utilization']:6.3f} {f2(t['scaling'], 8)} "
              f"{f2(t['speedup'])} {f2(t['speedup_total'], 8)} {str(t['bit_equal_to_single']):>9}")
    pairs = []
    for r in sorted({x["round"] for x in runs}):
        one = [x for x in runs if x["round"] == r and x["clean"] and x["workers"] == 1]
        for x in runs:
            if x["round"] == r and x["clean"] and x["workers"] > 1 and one:
                pairs.append((r, x["workers"], one[0]["scan_s"] / x["scan_s"]))
    if pairs:
        print("same-round clean pairs, 1 worker / n workers: "
              + ", ".join(f"run {r}: {n} workers {q:.2f}x" for r, n, q in pairs))
    return table


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", type=argtypes.device(), default="cpu", help="cpu or cuda (workers: one per core / per GPU)")
    ap.add_argument("--workers", type=argtypes.ints_in(1, 1024, empty=False), default=None, help="comma-separated worker counts (default: 1 and all cores or GPUs)")
    ap.add_argument("--grid", type=argtypes.int_at_least(1), default=6, help="Gamma x omega points per axis (default 6: 36 members)")
    ap.add_argument("--periods", type=argtypes.int_at_least(LAST_MIN), default=100,
                    help=f"drive periods, at least {LAST_MIN}: the verdict needs {LAST_MIN} (default 100)")
    ap.add_argument("--cells", type=argtypes.int_at_least(8), default=256, help="cells per layer (default 256)")
    ap.add_argument("--repeats", type=argtypes.int_at_least(1), default=1, help="seeds per point (default 1)")
    ap.add_argument("--batch-size", type=argtypes.int_at_least(1), default=32, help="the scene's batch size (default 32)")
    ap.add_argument("--chunks-per-worker", type=argtypes.int_at_least(1), default=None, help="default: 8 on cpu, 2 on cuda")
    ap.add_argument("--rounds", type=argtypes.int_at_least(1), default=1, help="interleaved rounds over the worker counts (default 1)")
    ap.add_argument("--max-foreign", type=argtypes.number_in(0), default=0.1,
                    help="a run is clean when other processes used at most this many cores meanwhile "
                         "(default 0.1); the table has clean runs only")
    ap.add_argument("--clean-runs", type=argtypes.int_at_least(0), default=0,
                    help="instead of --rounds: repeat until every worker count has this many clean runs, waiting "
                         "for the machine to be quiet before each (for shared machines)")
    ap.add_argument("--wait-s", type=argtypes.number_in(0), default=300.0, help="longest wait for quiet before a run (default 300)")
    ap.add_argument("--budget-s", type=argtypes.number_in(0), default=1800.0, help="give up on --clean-runs after this (default 1800)")
    ap.add_argument("--keep-files", action="store_true", help="keep every run's HDF5 file (default: the single one)")
    ap.add_argument("--scheduler", default=None, help="use a running cluster for every row instead (no --workers)")
    ap.add_argument("--no-single", action="store_true", help="skip the single-process run (no equality check)")
    ap.add_argument("--out-dir", default=None, help="where the HDF5 files go (default: a temporary directory)")
    ap.add_argument("--json", default=None, help="write the results here")
    ap.add_argument("--report", default=None, metavar="JSON", help="print the table of a saved --json file and exit")
    args = ap.parse_args(argv)
    if args.report:
        doc = json.loads(Path(args.report).read_text())
        print(f"{doc['machine'].get('cpu_model')}, {doc['machine'].get('cpu_count')} cores; "
              f"{doc['scene']['members']} members")
        summarize(doc["runs"], doc["single"], doc["scene"]["members"], doc["machine"].get("device", "cpu"))
        return 0

    from vibsand.scan.distributed import cuda_devices_here, dask_backend
    from vibsand.scan.runner import run_scene

    cuda = args.device.startswith("cuda")
    if args.scheduler and args.workers:
        ap.error("argument --workers: not with --scheduler (the cluster has the workers it has)")
    if not (args.scheduler and args.no_single):     # the single-process run is local
        argtypes.require_device(ap, args.device)
    gpus = cuda_devices_here() if cuda and not args.scheduler else []
    # 0: the running cluster as it is (its workers' devices are checked through the cluster)
    counts = [0] if args.scheduler else args.workers or sorted({1, len(gpus) if cuda else machine.cpu_count()})
    text = scene_text(args.grid, args.periods, args.cells, args.repeats, args.batch_size)
    try:
        scene = parse_scene(text, name="scaleout")
    except InputError as e:     # what the flags made of the built-in scene is out of range
        ap.error(f"the scene these flags make: {e}")
    out_dir = Path(args.out_dir or tempfile.mkdtemp(prefix="vibsand-scaleout-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    dev = "cuda:0" if cuda else "cpu"
    print(f"scan: oscillon-map at {args.grid}x{args.grid} points x {args.repeats} seeds = {scene.size} members, "
          f"{args.periods} periods, {args.cells} cells, on {args.device}; files in {out_dir}", flush=True)

    single = None
    ref = out_dir / "single.h5"
    t_budget = time.monotonic() + args.budget_s

    def allowed_foreign(n):
        # not even the cores a run leaves free: on this kind of VM a busy neighbour core slows a
        # worker too (measured: one worker 37 s with 0.3 other cores busy, 46 s with 0.8)
        return args.max_foreign

    def wait_quiet(n):
        """Wait until other processes leave a run of n workers its cores (sampled over 3 s), at most --wait-s."""
        t_end = min(time.monotonic() + args.wait_s, t_budget)
        while True:
            m0, t0 = machine_busy_s(), time.monotonic()
            time.sleep(3.0)
            if m0 is None:
                return
            busy = (machine_busy_s() - m0) / (time.monotonic() - t0)
            if busy <= allowed_foreign(n) or time.monotonic() > t_end:
                return

    if not args.no_single:
        # warm this process's kernels first, so that the timed run is compute only
        run_scene(parse_scene(text.replace(f"num = {args.grid}", "num = 1"), name="warm"), out_dir / "warm.h5",
                  device=dev, overwrite=True, progress=False, threads=1)
        if args.clean_runs:
            wait_quiet(1)
        la0 = loadavg()
        c0, m0 = time.process_time(), machine_busy_s()
        s = run_scene(scene, ref, device=dev, overwrite=True, progress=False, threads=1)
        cpu = time.process_time() - c0
        fc = (machine_busy_s() - m0 - cpu) / s.seconds if m0 is not None else None
        single = {"seconds": s.seconds, "cpu_s": cpu, "members_per_s": scene.size / s.seconds,
                  "foreign_cores": fc, "loadavg_before": la0, "loadavg_after": loadavg()}
        print(f"single process (1 thread): {s.seconds:.1f} s; other processes used "
              f"{fc if fc is None else round(fc, 2)} cores meanwhile", flush=True)

    def one_run(n, r):
        out = out_dir / f"w{n}-r{r}.h5"
        la0 = loadavg()
        t0 = time.perf_counter()
        kw = dict(scheduler=args.scheduler) if args.scheduler else dict(workers=n)
        with dask_backend(dev, chunks_per_worker=args.chunks_per_worker, **kw) as b:
            started = time.perf_counter() - t0
            b.check_device(dev)
            t1 = time.perf_counter()
            warm = b.client.run(_warm, text, "scaleout", dev)
            warm_s = time.perf_counter() - t1
            # CPU used by other processes during the scan: machine busy time minus ours
            m0, c0, w0 = machine_busy_s(), _proc_cpu_s(), b.client.run(_proc_cpu_s)
            s = run_scene(scene, out, device=dev, overwrite=True, progress=False, backend=b)
            m1, c1, w1 = machine_busy_s(), _proc_cpu_s(), b.client.run(_proc_cpu_s)
            ours = (c1 - c0) + sum(w1[k] - w0[k] for k in w1 if k in w0)
            foreign = (m1 - m0 - ours) if m0 is not None else None
            devices = sorted(w["device"] for w in b.session_info()["workers"])
            stats = dict(b.stats)
        total = time.perf_counter() - t0
        eq, bad = bit_equal(ref, out) if single else (None, [])
        fcores = foreign / s.seconds if foreign is not None else None
        row = {"workers": len(devices), "requested": n, "round": r, "devices": devices, "startup_s": started, "warmup_s": warm_s,
               "warmup_per_worker_s": sorted(warm.values()), "scan_s": s.seconds, "total_s": total,
               "members_per_s": scene.size / s.seconds,
               "worker_s_per_member": s.seconds * len(devices) / scene.size,
               "chunk_cpu_s_per_member": sum(w["cpu_seconds"] for w in stats["per_worker"].values()) / scene.size,
               "chunks": stats["chunks"], "resubmitted": stats["resubmitted"],
               "per_worker": stats["per_worker"], "bit_equal_to_single": eq, "differing": bad,
               "own_cpu_s": ours, "client_cpu_s": c1 - c0,
               "worker_overhead_cpu_s": sum(w1[k] - w0[k] for k in w1 if k in w0)
               - sum(w["cpu_seconds"] for w in stats["per_worker"].values()),
               "foreign_cpu_s": foreign, "foreign_cores": fcores,
               "clean": fcores is None or fcores <= allowed_foreign(len(devices)),
               "loadavg_before": la0, "loadavg_after": loadavg()}
        if not args.keep_files:
            out.unlink(missing_ok=True)
        fc = f"{fcores:.2f}" if fcores is not None else "?"
        print(f"  {len(devices)} workers, run {r}: scan {s.seconds:.1f} s (start-up {started:.1f} s, warm-up "
              f"{warm_s:.1f} s); other processes used {fc} cores meanwhile ({'clean' if row['clean'] else 'left out'})"
              f"; bit-equal: {eq}", flush=True)
        return row

    runs = []
    r = 0
    while True:
        for n in counts:
            clean = sum(1 for x in runs if x["requested"] == n and x["clean"])
            if args.clean_runs and clean >= args.clean_runs:
                continue
            if args.clean_runs:
                wait_quiet(n)
            runs.append(one_run(n, r))
        r += 1
        if args.clean_runs:
            done = all(sum(1 for x in runs if x["requested"] == n and x["clean"]) >= args.clean_runs for n in counts)
            if done or time.monotonic() > t_budget:
                break
        elif r >= args.rounds:
            break

    table = summarize(runs, single, scene.size, dev)
    if args.json:
        info = dict(machine.describe(args.device, argv=argv), gpus=gpus)
        doc = {"machine": info, "scene": {"grid": args.grid, "periods": args.periods, "cells": args.cells,
                                          "repeats": args.repeats, "members": scene.size, "text": text},
               "single": single, "table": table, "runs": runs, "max_foreign_cores": args.max_foreign,
               "command": " ".join(sys.argv)}
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=1, default=float))
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(argtypes.run_script(main))
