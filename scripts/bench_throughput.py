#!/usr/bin/env python3
"""Throughput of the production kernels and of peers of the same scheme, side by side.

Measures cell-updates/s (time steps x cells per second; one Heun step = one update of a
cell) and member-periods/s for the Warp kernels (tiled: one block per member, state in
shared memory; loop: one thread per member), and for peers of the same discrete step
(vibsand.sim.peers): NumPy and JAX jit (where installed) on the CPU, PyTorch eager, torch.compile
and JAX jit on the GPU, one step per call. Every number in one JSON file comes from one
process on one device.

Examples:
    python scripts/bench_throughput.py --device cpu --sizes 64x256 --peers numpy
    python scripts/bench_throughput.py --device cuda:0 --json bench.json
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from vibsand.cli import argtypes
from vibsand.sim import machine
from vibsand.sim.forms import FORMS
from vibsand.sim.params import PAPER_OSCILLON, ParamTable
from vibsand.sim.solver import EFFECT_NAMES, Effects, Ensemble


def member_table(m, n, rng, *, neutral=None):
    cols = {k: np.full(m, v) for k, v in PAPER_OSCILLON.items()}
    cols["gamma"] = rng.uniform(2.3, 2.7, m)
    cols.update(length=np.full(m, 40.0 * n / 256.0), ic_amp=np.full(m, 1.0), noise=np.full(m, 0.02))
    if neutral:
        cols.update(neutral)
    return ParamTable(cols)


def sync(device):
    import warp as wp

    wp.synchronize_device(device)


def median_repeat(rates):
    """Index of the median of the repeats' rates (the lower middle one for an even count)."""
    return int(np.argsort(rates, kind="stable")[(len(rates) - 1) // 2])


def time_warp(m, n, *, precision, effects, kernel, device, periods, rng, neutral=None, block_dim=0, fast_math=False,
              element_barriers=False, time_order=2, max_registers=0, vector_math=True, cells_per_lane=0, repeats=1):
    ens = Ensemble(member_table(m, n, rng, neutral=neutral), effects=effects, n_cells=n, precision=precision,
                   device=device, kernel=kernel, ic="oscillon", seeds=np.arange(m), block_dim=block_dim,
                   fast_math=fast_math, time_order=time_order, max_registers=max_registers, vector_math=vector_math,
                   cells_per_lane=cells_per_lane)
    if element_barriers:   # the first tiled version: a block barrier after every shared-tile write
        from vibsand.kernels.tiled import build_tiled_kernel

        ens.step_kernel = build_tiled_kernel(ens.spec.but(phase_barriers=False, one_lane=False, vector_math=False))
    ens.advance(1)                     # compile, load and warm up
    walls, counts, ok = [], [], True
    for _ in range(repeats):           # consecutive windows of the same run; the median one is reported
        sync(device)
        t0 = time.perf_counter()
        win = ens.advance(periods)
        sync(device)
        walls.append(time.perf_counter() - t0)
        counts.append(float(win.steps.sum()))
        ok = ok and bool(np.all(win.status == 0)) and bool(np.all(np.isfinite(win.obs[:, :, 1])))
    k = median_repeat([c / w for c, w in zip(counts, walls)])
    wall, steps = walls[k], counts[k]
    impl = (f"warp-{kernel}" + (f"-k{ens.spec.cells_per_lane}" if ens.spec.cells_per_lane else "")
            + ("-fastmath" if fast_math else "") + ("-elemsync" if element_barriers else "")
            + ("-euler" if time_order == 1 else "") + (f"-regs{max_registers}" if max_registers else "")
            + ("-scalarmath" if ens.spec.one_lane and not ens.spec.vector_math else ""))
    rec = dict(impl=impl, M=m, N=n, precision=precision, effects=list(effects.enabled),
               wall_s=wall, periods=periods, steps_per_member=steps / m,
               cell_updates_per_s=steps * n / wall, member_periods_per_s=m * periods / wall, ok=ok,
               repeat_walls_s=walls)
    if ens.kernel_form.blocks:
        rec["block_dim"] = ens.launch_block_dim
    if ens.spec.cells_per_lane:
        rec["cells_per_lane"] = ens.spec.cells_per_lane
    return rec


def peer_inputs(kind, m, n, precision, device, rng):
    dt_np = np.float32 if precision == "float32" else np.float64
    h = (1.0 + 0.05 * rng.standard_normal((m, n))).astype(dt_np)
    v = (0.05 * rng.standard_normal((m, n))).astype(dt_np)
    cols = {k: np.full((m, 1), val, dtype=dt_np) for k, val in PAPER_OSCILLON.items()}
    dx = 40.0 / 256.0
    dt = 0.4 * dx * dx / (2.0 * 0.376 * 3.0)
    if kind == "numpy":
        return h, v, cols, dx, dt
    if kind.startswith("torch"):
        import torch

        dev = "cuda" if str(device).startswith("cuda") else "cpu"
        t = lambda a: torch.as_tensor(a, device=dev)  # noqa: E731
        return t(h), t(v), {k: t(a) for k, a in cols.items()}, dx, dt
    if kind == "jax":
        import jax
        import jax.numpy as jnp

        if precision == "float64":
            jax.config.update("jax_enable_x64", True)
        return jnp.asarray(h), jnp.asarray(v), {k: jnp.asarray(a) for k, a in cols.items()}, dx, dt
    raise ValueError(kind)


def time_peer(kind, m, n, *, precision, device, rng, steps=20, oscillon=True, repeats=1):
    from vibsand.sim.peers import make_heun_step

    base = "torch" if kind.startswith("torch") else kind
    step = make_heun_step(base, oscillon=oscillon)
    h, v, p, dx, dt = peer_inputs(kind, m, n, precision, device, rng)
    gam = 0.5
    done = lambda a: a  # noqa: E731
    if kind == "torch-compile":
        import torch

        step = torch.compile(step, dynamic=False)
    if kind.startswith("torch"):
        import torch

        done = lambda a: (torch.cuda.synchronize() if a.is_cuda else None, a)[1]  # noqa: E731
    if kind == "jax":
        import jax

        step = jax.jit(step, static_argnums=())
        done = lambda a: a.block_until_ready()  # noqa: E731
    t_c = time.perf_counter()
    for _ in range(3):
        h, v = step(h, v, p, gam, dt, dx)
    done(h)
    compile_s = time.perf_counter() - t_c
    walls = []
    for _ in range(repeats):           # the median of the repeats is reported
        t0 = time.perf_counter()
        for _ in range(steps):
            h, v = step(h, v, p, gam, dt, dx)
        done(h)
        walls.append(time.perf_counter() - t0)
    wall = walls[median_repeat([1.0 / w for w in walls])]
    hh = np.asarray(h.cpu() if hasattr(h, "cpu") else h)
    return dict(impl=kind, M=m, N=n, precision=precision, effects=list(EFFECT_NAMES) if oscillon else [],
                wall_s=wall, steps=steps, warmup_s=compile_s, cell_updates_per_s=steps * m * n / wall, repeat_walls_s=walls,
                ok=bool(np.all(np.isfinite(hh))))


def splits(shape, n):
    """Whether a block size or cells-per-lane count (0: the default) splits a grid of n cells."""
    from vibsand.kernels.chunked import chunk_lanes

    bd, k = shape.get("block_dim", 0), shape.get("cells_per_lane", 0)
    if bd and (bd > n or n % bd):
        return False
    try:
        return not k or chunk_lanes(n, k) > 0
    except ValueError:
        return False


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", type=argtypes.device(), default="cpu")
    ap.add_argument("--sizes", type=argtypes.sizes(), default=None, help="comma list MxN (default: 1024,16384,65536 x 256,512,1024 on CUDA; 64x256 on CPU)")
    ap.add_argument("--precisions", type=argtypes.names_of("float32", "float64"), default="float32,float64")
    ap.add_argument("--effect-sets", type=argtypes.names_of("oscillon", "minimal"), default="oscillon,minimal")
    ap.add_argument("--kernels", type=argtypes.names_of("tiled", "chunked", "loop", "auto"), default=None,
                    help="tiled,chunked,loop (default: tiled, the solver's default where its tiles fit; chunked: CUDA)")
    ap.add_argument("--cpu-blocks", action="store_true",
                    help="CPU: run blocks of many lanes as Warp's cooperative fibers (config.enable_cpu_blocks), "
                         "so the chunked kernel runs there too: a check, far slower than the tiled kernel")
    ap.add_argument("--cells-per-lane", type=argtypes.ints_in(0, 1024), default="0",
                    help="comma list of the chunked kernel's cells per lane K to time (0: the solver's default)")
    ap.add_argument("--loop-sizes", type=argtypes.sizes(empty=True), default="16384x512", help="sizes at which the loop kernel is also timed on CUDA")
    ap.add_argument("--periods", type=argtypes.int_at_least(1), default=1)
    ap.add_argument("--peers", type=argtypes.names_of("numpy", "torch", "torch-compile", "jax"), default=None, help="numpy,torch,torch-compile,jax (default: those that import; numpy and jax on the CPU)")
    ap.add_argument("--peer-sizes", type=argtypes.sizes(), default=None, help="sizes for the peers (default: 16384x512 on CUDA, --sizes on CPU)")
    ap.add_argument("--peer-steps", type=argtypes.int_at_least(1), default=20)
    ap.add_argument("--repeats", type=argtypes.int_at_least(1), default=None,
                    help="timed repeats of every measurement, the median reported (default: 3 on the CPU, "
                         "where short timings vary run to run; 1 on CUDA)")
    ap.add_argument("--per-effect", action="store_true", help="time every single-effect kernel and the zero-weight variants")
    ap.add_argument("--scaling", action="store_true", help="time vs M, N and periods, and memory over a long run")
    ap.add_argument("--scaling-size", type=argtypes.sizes(4, 16), default=None, metavar="MxN",
                    help="--scaling: the size the scans double and halve from, at least 4x16 as they go down to M/4 "
                         "and N/2 (default 16384x512 on CUDA, 64x256 on CPU)")
    ap.add_argument("--memory-windows", type=argtypes.int_at_least(2), default=60,
                    help="--scaling: one-period launch windows of the long run whose memory is tracked "
                         "(default 60; the bytes in use are sampled at up to 61 points)")
    ap.add_argument("--block-dims", type=argtypes.ints_in(0, 1024), default="0",
                    help="comma list of tiled-kernel block sizes to time (0: the solver's default, the largest divisor of N up to 256)")
    ap.add_argument("--fast-math", action="store_true",
                    help="also time the tiled kernel (and the chunked one at every --cells-per-lane) built with "
                         "approximate div/sqrt/exp (CUDA --use_fast_math)")
    ap.add_argument("--element-barriers", action="store_true",
                    help="also time the tiled kernel with a block barrier after every shared-tile write")
    ap.add_argument("--euler", action="store_true",
                    help="also time the tiled kernel with forward Euler (time_order 1; one step is one stage, "
                         "so compare member-periods/s)")
    ap.add_argument("--scalar-math", action="store_true",
                    help="CPU: also time the tiled kernel without libmvec's vector exp/pow (the loop kernel's bits)")
    ap.add_argument("--max-registers", type=argtypes.ints_in(16, 255), default="",
                    help="comma list of register caps per thread; each is timed as a tiled variant at every "
                         "--block-dims entry (CUDA __maxnreg__)")
    ap.add_argument("--json", default="bench_throughput.json",
                    help="written after every record, so a run cut short keeps what it measured")
    ap.add_argument("--report", nargs="+", default=None, metavar="JSON",
                    help="print saved --json files as one markdown table (with ratios to the peers) and exit")
    args = ap.parse_args(argv)
    if args.report:
        docs = {}
        for path in args.report:     # every file readable and of this script, before any table
            try:
                with open(path) as fh:
                    docs[path] = json.load(fh)
            except (OSError, ValueError) as e:
                ap.error(f"argument --report: {path}: {getattr(e, 'strerror', None) or e}")
            if not isinstance(docs[path], dict) or not isinstance(docs[path].get("records"), list):
                ap.error(f"argument --report: {path}: not a bench_throughput.py --json file (no 'records' list)")
        return print_markdown(docs)
    args.device = argtypes.require_device(ap, args.device)
    if args.cpu_blocks:
        import warp as wp

        wp.config.enable_cpu_blocks = True
    variants = [kw for on, kw in ((args.element_barriers, dict(element_barriers=True)),
                                  (args.euler, dict(time_order=1)), (args.fast_math, dict(fast_math=True)),
                                  (args.scalar_math, dict(vector_math=False))) if on]
    variants += [dict(max_registers=r, block_dim=bd) for r in args.max_registers
                 for bd in args.block_dims]

    cuda = args.device.startswith("cuda")
    # every option is checked before a peer is imported or anything is timed
    repeats = args.repeats if args.repeats is not None else (1 if cuda else 3)
    scaling_size = args.scaling_size[0] if args.scaling_size else ((16384, 512) if cuda else (64, 256))
    sizes = args.sizes if args.sizes else (
        [(m, n) for m in (1024, 16384, 65536) for n in (256, 512, 1024)] if cuda else [(64, 256)])
    kernels = args.kernels if args.kernels else ["tiled"]
    loop_sizes = args.loop_sizes if cuda else []
    peer_sizes = args.peer_sizes if args.peer_sizes else ([(16384, 512)] if cuda else sizes)
    if args.peers is None:   # every peer that imports; on the CPU NumPy and JAX (XLA's CPU backend)
        peers = ["numpy"] if not cuda else []
        candidates = (("torch", "torch"), ("torch-compile", "torch"), ("jax", "jax")) if cuda else (("jax", "jax"),)
        for name, mod in candidates:
            try:
                __import__(mod)
                peers.append(name)
            except ImportError:
                pass
    else:
        peers = args.peers
    rng = np.random.default_rng(0)
    records = []
    effect_sets = {"oscillon": Effects.oscillon(), "minimal": Effects()}

    meta = machine.describe(args.device, argv=argv)

    def save():
        tmp = args.json + ".tmp"
        with open(tmp, "w") as fh:
            json.dump(dict(machine=meta, records=records), fh, indent=1)
        os.replace(tmp, args.json)

    def run(rec_fn, *a, tag=None, **k):
        """One record, with `tag`'s fields, appended and saved before the next measurement starts."""
        try:
            rec = rec_fn(*a, repeats=repeats, **k)
        except Exception as exc:  # a failing peer must not kill the table
            rec = dict(impl=k.get("kernel", a[0] if a else "?"), error=f"{type(exc).__name__}: {exc}"[:300])
        rec.update(tag or {})
        records.append(rec)
        print(json.dumps(rec), flush=True)
        save()
        return rec

    for prec in args.precisions:
        for es in args.effect_sets:
            for (m, n) in sizes:
                for kern in kernels:
                    opt = FORMS[kern].shape_option      # the form's launch shape and its sweep
                    sweep = {"block_dim": args.block_dims, "cells_per_lane": args.cells_per_lane}
                    shapes = [{opt: x} for x in sweep[opt]] if opt else [{}]
                    for shape in shapes:
                        if not splits(shape, n):
                            continue
                        run(time_warp, m, n, precision=prec, effects=effect_sets[es], kernel=kern,
                            device=args.device, periods=args.periods, rng=rng, **shape)
                    kvariants = variants if opt == "block_dim" else [
                        dict(max_registers=r, cells_per_lane=k) for r in args.max_registers
                        for k in args.cells_per_lane] + [
                        dict(fast_math=True, cells_per_lane=k) for k in args.cells_per_lane if args.fast_math
                    ] if opt == "cells_per_lane" else []
                    for variant in kvariants:
                        if not splits(variant, n):
                            continue
                        run(time_warp, m, n, precision=prec, effects=effect_sets[es], kernel=kern,
                            device=args.device, periods=args.periods, rng=rng, **variant)
                if (m, n) in loop_sizes and "loop" not in kernels:
                    run(time_warp, m, n, precision=prec, effects=effect_sets[es], kernel="loop", device=args.device,
                        periods=args.periods, rng=rng)
            for (m, n) in peer_sizes if es == "oscillon" else []:
                for peer in peers:
                    if peer == "numpy" and cuda and m * n > 16384 * 512:
                        continue
                    run(time_peer, peer, m, n, precision=prec, device=args.device if peer != "numpy" else "cpu",
                        rng=rng, steps=args.peer_steps if peer != "numpy" or not cuda else 2,
                        oscillon=(es == "oscillon"))
    # the per-effect and scaling scans time the first kernel, the chunked one at the first --cells-per-lane
    kern = kernels[0]
    shape = dict(cells_per_lane=args.cells_per_lane[0]) if FORMS[kern].shape_option == "cells_per_lane" else {}
    if args.per_effect:
        m, n = (16384, 512) if cuda else (32, 256)
        for name in EFFECT_NAMES:
            run(time_warp, m, n, precision="float32", effects=Effects.from_names([name]), kernel=kern, **shape,
                device=args.device, periods=args.periods, rng=rng, tag=dict(set=f"only {name}"))
        for name, neutral in (("repose", {"B1": np.zeros(m)}), ("fluidization", {"eta": np.zeros(m)})):
            for on in (True, False):
                eff = Effects.from_names([e for e in EFFECT_NAMES if on or e != name])
                run(time_warp, m, n, precision="float32", effects=eff, kernel=kern, device=args.device, **shape,
                    periods=args.periods, rng=rng, neutral=neutral,
                    tag=dict(set=f"{name} {'compiled in, weight 0' if on else 'compiled out'}"))
    if args.scaling:
        base_m, base_n = scaling_size
        for m in [base_m // 4, base_m // 2, base_m, base_m * 2]:
            run(time_warp, m, base_n, precision="float32", effects=Effects.oscillon(), kernel=kern, **shape,
                device=args.device, periods=args.periods, rng=rng, tag=dict(scan="M"))
        for n in [base_n // 2, base_n, base_n * 2]:
            run(time_warp, base_m, n, precision="float32", effects=Effects.oscillon(), kernel=kern, **shape,
                device=args.device, periods=args.periods, rng=rng, tag=dict(scan="N"))
        import warp as wp

        def used_bytes():
            """Device memory in use on CUDA; this process's resident set on the CPU."""
            if cuda:
                d = wp.get_device(args.device)
                return int(d.total_memory - d.free_memory)
            with open("/proc/self/statm") as fh:
                return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

        ens = Ensemble(member_table(base_m, base_n, rng), effects=Effects.oscillon(), n_cells=base_n,
                       device=args.device, kernel=kern, ic="oscillon", **shape)
        ens.advance(1)
        walls, steps = [], []
        for p in (1, 2, 4, 8):
            sync(args.device)
            t0 = time.perf_counter()
            w = ens.advance(p)
            sync(args.device)
            walls.append(time.perf_counter() - t0)
            steps.append(float(w.steps.sum()))
        rec = dict(impl=f"warp-{kern}", scan="periods", periods=[1, 2, 4, 8], wall_s=walls, steps=steps,
                   M=base_m, N=base_n)
        records.append(rec)
        print(json.dumps(rec), flush=True)
        # memory over a long run: many one-period launch windows, the bytes in use sampled along it.
        # growth_bytes is over the second half (after allocator warm-up), first_half_bytes before it
        n_windows = args.memory_windows
        marks = set(np.unique(np.linspace(0, n_windows, min(n_windows, 60) + 1).astype(int)).tolist())
        mem, at = [used_bytes()], [0]
        for k in range(1, n_windows + 1):
            ens.advance(1)
            if k in marks:
                sync(args.device)
                mem.append(used_bytes())
                at.append(k)
        half = int(np.searchsorted(at, n_windows // 2))
        first_half, growth = int(mem[half] - mem[0]), int(mem[-1] - mem[half])
        rec = dict(impl=f"warp-{kern}", scan="memory", windows=n_windows, used_bytes=mem, after_windows=at,
                   M=base_m, N=base_n, growth_bytes=growth, first_half_bytes=first_half)
        records.append(rec)
        print(json.dumps(rec), flush=True)
        # log-log slopes of the wall time: 1.0 is linear cost
        def slope(xs, ys):
            return float(np.polyfit(np.log(xs), np.log(ys), 1)[0])

        by = lambda key: [r for r in records if r.get("scan") == key and "wall_s" in r]  # noqa: E731
        fits = {}
        for key in ("M", "N"):   # wall time per step against the scanned size
            rs = by(key)
            if len(rs) > 1:
                fits[key] = slope([r[key] for r in rs], [r["wall_s"] / (r["steps_per_member"] * r["periods"]) for r in rs])
        fits["periods"] = slope([1, 2, 4, 8], walls)
        rec = dict(impl=f"warp-{kern}", scan="fits", slopes=fits,
                   note="log-log slope of wall time per step (M, N) and of wall time (periods)")
        records.append(rec)
        print(json.dumps(rec), flush=True)
        print(f"\nscaling: wall time ~ M^{fits.get('M', float('nan')):.3f} N^{fits.get('N', float('nan')):.3f} "
              f"periods^{fits['periods']:.3f}; memory over {n_windows} windows: {mem[0]} -> {mem[-1]} bytes in use "
              f"({first_half:+d} bytes over the first half, {growth:+d} over the second)")
    save()
    print_table(records, meta)
    return 0


def effects_label(r):
    return "oscillon" if len(r.get("effects", [])) == len(EFFECT_NAMES) else (
        "minimal" if not r.get("effects") else "+".join(r["effects"]))


def note_of(r):
    return r.get("set", r.get("scan", f"block {r['block_dim']}" if "block_dim" in r else ""))


def machine_of(data):
    """The machine block of a saved --json file; files written before vibsand.sim.machine kept it as
    "meta" with the versions as top-level keys (docs/bench_cpu*.json)."""
    if "machine" in data:
        return data["machine"]
    old = dict(data.get("meta", {}))
    old["versions"] = {("warp-lang" if k == "warp" else k): old.pop(k)
                       for k in ("warp", "numpy", "torch", "jax") if k in old}
    return old


def print_table(records, meta):
    print(f"\n# {meta['device_name']} ({meta['device']})")
    print(f"{'impl':<26}{'prec':<9}{'effects':<10}{'M':>7}{'N':>6}{'cell-upd/s':>12}{'mem-per/s':>11}  note")
    for r in records:
        if "error" in r:
            print(f"{r.get('impl', '?'):<26}error: {r['error'][:80]}")
            continue
        if "cell_updates_per_s" not in r:
            continue
        eff = effects_label(r)
        if eff not in ("oscillon", "minimal"):
            eff = "+".join(e[:4] for e in r["effects"])
        mps = r.get("member_periods_per_s")
        note = note_of(r)
        print(f"{r['impl']:<26}{r['precision']:<9}{eff[:9]:<10}{r['M']:>7}{r['N']:>6}{r['cell_updates_per_s']:>12.3g}"
              f"{(f'{mps:.3g}' if mps else '-'):>11}  {note}{'' if r.get('ok', True) else ' NOT OK'}")


def print_markdown(docs):
    """One markdown table of saved runs ({path: loaded --json file}); the ratio column divides by
    the fastest peer of the same size and precision in the same file (so every ratio is measured
    in one process). Below it, the machine of each file."""
    print("| implementation | precision | effects | M x N | cell-updates/s | member-periods/s | vs torch.compile | vs best peer | note |")
    print("|---|---|---|---|---|---|---|---|---|")
    for data in docs.values():
        recs = [r for r in data["records"] if "cell_updates_per_s" in r]
        peers = {}
        for r in recs:
            if not r["impl"].startswith("warp"):
                peers.setdefault((r["M"], r["N"], r["precision"], effects_label(r)), {})[r["impl"]] = r["cell_updates_per_s"]
        for r in recs:
            eff = effects_label(r)
            p = peers.get((r["M"], r["N"], r["precision"], eff), {})
            tc = p.get("torch-compile")
            best = max(p.values()) if p else None
            mps = r.get("member_periods_per_s")
            rat = lambda x, r=r: f"{r['cell_updates_per_s'] / x:.2f}x" if x and r["impl"].startswith("warp") else ""  # noqa: E731
            note = note_of(r)
            print(f"| {r['impl']} | {r['precision']} | {eff} | {r['M']} x {r['N']} | {r['cell_updates_per_s']:.3g} | "
                  f"{f'{mps:.3g}' if mps else ''} | {rat(tc)} | {rat(best)} | {note}{'' if r.get('ok', True) else ' NOT OK'} |")
        for r in data["records"]:
            if "error" in r:
                print(f"| {r.get('impl', '?')} | error: {r['error'][:100]} | | | | | | | |")
    print()
    for path, data in docs.items():
        mach = machine_of(data)
        print(f"{path}: {mach.get('device_name', '?')} ({mach.get('device', '?')}), "
              f"Warp {mach['versions'].get('warp-lang', '?')}, {mach.get('time', '')}")
    return 0


if __name__ == "__main__":
    sys.exit(argtypes.run_script(main))
