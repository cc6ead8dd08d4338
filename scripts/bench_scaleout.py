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
import platform
import socket
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vibsand.scene import builtin_path, parse_scene  # noqa: E402


def scene_text(grid: int, periods: int, cells: int, repeats: int, batch_size: int) -> str:
    """oscillon-map at another size (same physics, same ranges)."""
    text = builtin_path("oscillon-map").read_text(encoding="utf-8")
    out = []
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("periods ="):
            line = f"periods = {periods}"
        elif s.startswith("cells ="):
            line = f"cells = {cells}"
        elif s.startswith("gamma = {"):
            line = f"gamma = {{ start = 2.1, stop = 2.9, num = {grid} }}"
        elif s.startswith("omega = {"):
            line = f"omega = {{ start = 1.2, stop = 2.0, num = {grid} }}"
        elif s.startswith("batch_size ="):
            line = f"batch_size = {batch_size}"
        elif s.startswith("last ="):
            line = f"last = {min(50, periods)}"
        out.append(line)
    text = "\n".join(out) + "\n"
    if repeats > 1:
        text += f"\n[seeds]\nrepeats = {repeats}\n"
    return text


def datasets(path) -> dict:
    import h5py

    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda n, o: out.__setitem__(n, o[...]) if isinstance(o, h5py.Dataset) else None)
    return out


def bit_equal(a, b) -> tuple[bool, list]:
    da, db = datasets(a), datasets(b)
    bad = sorted(set(da) ^ set(db))
    for k in sorted(set(da) & set(db)):
        x, y = da[k], db[k]
        if x.dtype != y.dtype or x.shape != y.shape:
            bad.append(k)
        elif x.dtype.kind == "f":
            if not np.array_equal(x.view(f"u{x.dtype.itemsize}"), y.view(f"u{y.dtype.itemsize}")):
                bad.append(k)
        elif not np.array_equal(x, y):
            bad.append(k)
    return not bad, bad


def _warm(scene_text_, name, device, dask_worker=None):
    """On a worker: load every kernel of the scan (one member per ensemble group, one period)."""
    from vibsand.distributed import PLUGIN_NAME
    from vibsand.runner import _make_ensemble
    from vibsand.scene import parse_scene as ps

    sc = ps(scene_text_, name=name)
    dev = dask_worker.plugins[PLUGIN_NAME].device
    seen = {}
    for i, k in enumerate(sc.members.group_keys()):
        seen.setdefault(k, i)
    t = time.perf_counter()
    for k, i in seen.items():
        _make_ensemble(sc, k, np.array([i]), dev).advance(1)
    return time.perf_counter() - t


def loadavg():
    try:
        return list(os.getloadavg())
    except OSError:  # pragma: no cover
        return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu", help="cpu or cuda (workers: one per core / per GPU)")
    ap.add_argument("--workers", default=None, help="comma-separated worker counts (default: 1 and all cores or GPUs)")
    ap.add_argument("--grid", type=int, default=6, help="Gamma x omega points per axis (default 6: 36 members)")
    ap.add_argument("--periods", type=int, default=100, help="drive periods (default 100)")
    ap.add_argument("--cells", type=int, default=256, help="cells per layer (default 256)")
    ap.add_argument("--repeats", type=int, default=1, help="seeds per point (default 1)")
    ap.add_argument("--batch-size", type=int, default=32, help="the scene's batch size (default 32)")
    ap.add_argument("--chunks-per-worker", type=int, default=None, help="default: 8 on cpu, 2 on cuda")
    ap.add_argument("--rounds", type=int, default=1, help="interleaved rounds over the worker counts (default 1)")
    ap.add_argument("--scheduler", default=None, help="use a running cluster for every row instead (no --workers)")
    ap.add_argument("--no-single", action="store_true", help="skip the single-process run (no equality check)")
    ap.add_argument("--out-dir", default=None, help="where the HDF5 files go (default: a temporary directory)")
    ap.add_argument("--json", default=None, help="write the results here")
    args = ap.parse_args(argv)

    from vibsand.distributed import cpu_count, cuda_devices_here, dask_backend
    from vibsand.runner import run_scene

    cuda = args.device.startswith("cuda")
    gpus = cuda_devices_here() if cuda else []
    if cuda and not gpus:
        print("no CUDA device here", file=sys.stderr)
        return 2
    top = len(gpus) if cuda else cpu_count()
    counts = [int(x) for x in args.workers.split(",")] if args.workers else sorted({1, top})
    text = scene_text(args.grid, args.periods, args.cells, args.repeats, args.batch_size)
    scene = parse_scene(text, name="scaleout")
    out_dir = Path(args.out_dir or tempfile.mkdtemp(prefix="vibsand-scaleout-"))
    out_dir.mkdir(parents=True, exist_ok=True)
    dev = "cuda:0" if cuda else "cpu"
    print(f"scan: oscillon-map at {args.grid}x{args.grid} points x {args.repeats} seeds = {scene.size} members, "
          f"{args.periods} periods, {args.cells} cells, on {args.device}; files in {out_dir}", flush=True)

    single = None
    ref = out_dir / "single.h5"
    if not args.no_single:
        # warm this process's kernels first, so that the timed run is compute only
        run_scene(parse_scene(text.replace(f"num = {args.grid}", "num = 1"), name="warm"), out_dir / "warm.h5",
                  device=dev, overwrite=True, progress=False, threads=1)
        la0 = loadavg()
        s = run_scene(scene, ref, device=dev, overwrite=True, progress=False, threads=1)
        single = {"seconds": s.seconds, "members_per_s": scene.size / s.seconds, "loadavg_before": la0,
                  "loadavg_after": loadavg()}
        print(f"single process (1 thread): {s.seconds:.1f} s", flush=True)

    runs = []
    for r in range(args.rounds):
        for n in counts:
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
                s = run_scene(scene, out, device=dev, overwrite=True, progress=False, backend=b)
                devices = sorted(w["device"] for w in b.session_info()["workers"])
                stats = dict(b.stats)
            total = time.perf_counter() - t0
            eq, bad = bit_equal(ref, out) if single else (None, [])
            row = {"workers": len(devices), "round": r, "devices": devices, "startup_s": started, "warmup_s": warm_s,
                   "warmup_per_worker_s": sorted(warm.values()), "scan_s": s.seconds, "total_s": total,
                   "members_per_s": scene.size / s.seconds,
                   "worker_s_per_member": s.seconds * len(devices) / scene.size,
                   "chunks": stats["chunks"], "resubmitted": stats["resubmitted"],
                   "per_worker": stats["per_worker"], "bit_equal_to_single": eq, "differing": bad,
                   "loadavg_before": la0, "loadavg_after": loadavg()}
            runs.append(row)
            print(f"  {len(devices)} workers, round {r}: scan {s.seconds:.1f} s (start-up {started:.1f} s, "
                  f"warm-up {warm_s:.1f} s), equal: {eq}", flush=True)

    table = []
    by_n = {}
    for row in runs:
        by_n.setdefault(row["workers"], []).append(row)
    base = statistics.median(x["scan_s"] for x in by_n[min(by_n)]) if by_n else float("nan")
    for n, rows in sorted(by_n.items()):
        med = statistics.median(x["scan_s"] for x in rows)
        best = min(x["scan_s"] for x in rows)
        table.append({"workers": n, "devices": rows[0]["devices"], "scan_s_median": med, "scan_s_best": best,
                      "startup_s": statistics.median(x["startup_s"] for x in rows),
                      "warmup_s": statistics.median(x["warmup_s"] for x in rows),
                      "members_per_s": scene.size / med, "worker_s_per_member": med * n / scene.size,
                      "speedup": base * min(by_n) / med if med else float("nan"),
                      "efficiency": base * min(by_n) / med / n if med else float("nan"),
                      "bit_equal_to_single": all(x["bit_equal_to_single"] for x in rows) if single else None})
    print()
    hdr = f"{'workers':>7} {'devices':>14} {'scan s':>8} {'best s':>8} {'members/s':>10} {'worker-s/member':>16} " \
          f"{'speed-up':>9} {'effic.':>7} {'start s':>8} {'bit-equal':>9}"
    print(hdr)
    if single:
        print(f"{'single':>7} {dev:>14} {single['seconds']:8.2f} {single['seconds']:8.2f} "
              f"{single['members_per_s']:10.3f} {single['seconds'] / scene.size:16.3f} {'':>9} {'':>7} {'':>8} {'(ref)':>9}")
    for t in table:
        d = ",".join(sorted(set(t["devices"])))
        print(f"{t['workers']:7d} {d:>14} {t['scan_s_median']:8.2f} {t['scan_s_best']:8.2f} {t['members_per_s']:10.3f} "
              f"{t['worker_s_per_member']:16.3f} {t['speedup']:9.2f} {t['efficiency']:7.2f} {t['startup_s']:8.1f} "
              f"{str(t['bit_equal_to_single']):>9}")
    if args.json:
        import warp  # noqa: F401  (version below)
        from importlib.metadata import version

        info = {"host": socket.gethostname(), "platform": platform.platform(), "cpu_count": cpu_count(),
                "cpu_model": _cpu_model(), "device": args.device, "gpus": gpus,
                "versions": {p: version(p) for p in ("warp-lang", "dask", "distributed", "numpy", "h5py")}}
        doc = {"machine": info, "scene": {"grid": args.grid, "periods": args.periods, "cells": args.cells,
                                          "repeats": args.repeats, "members": scene.size, "text": text},
               "single": single, "table": table, "runs": runs, "command": " ".join(sys.argv)}
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=1, default=float))
        print(f"\nwrote {args.json}")
    return 0


def _cpu_model() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:  # pragma: no cover
        pass
    return platform.processor()


if __name__ == "__main__":
    sys.exit(main())
