#!/usr/bin/env python3
"""Nsight Compute profile of one launch of the advance kernel, exported as text and CSV.

Three subcommands:

    target   what the profiler runs: one ensemble of the benchmark's case (oscillon physics,
             the members of bench_throughput.py), one warm-up launch of --warmup-periods, then
             the profiled launch of --periods drive periods. The CUDA build carries line
             information (Warp's ``config.lineinfo``) with ``#line`` directives to the Python
             sources, so the profiler's source view maps each machine instruction to the line
             of the ``wp.func`` it came from (line information does not change the code).
    profile  runs ``target`` under ``ncu --set full --import-source yes`` for each kernel,
             selecting the advance kernel by name (``-k regex:advance_<kernel>``), skipping the
             warm-up launch (``--launch-skip 1 --launch-count 1``), and exports each report as
             ``ncu --import R --page details --csv``, ``--page raw --csv`` (with the metric
             instances, for the instruction mix) and ``--page source --csv`` (the SASS with its
             stall samples). Where ``ncu`` is missing, or the device is the CPU, it runs the
             target alone and says so (a check of the flags, without a profile).
    summary  the numbers that say what limits a kernel, read from exported raw and source CSVs:
             throughputs, issue-slot use, stall reasons with their shares, occupancy and its
             limits, spills, instruction mix, branch efficiency, memory throughputs, and the
             source lines with the most stall samples (JSON and a table); with a sassmap of the
             same build beside them, each hot instruction is named by its Warp function.
    sassmap  no GPU needed: compiles the kernel for sm_90 here with line information, disassembles
             it (nvdisasm -gi, the ``[sass]`` extra) and maps every machine instruction to its
             chain of inlined Python frames, so each one is named by the ``wp.func`` it came from
             (the innermost Python frame) and the integrator phase that called it; prints the
             static instruction count, mix, spills and special-function instructions per function.

Examples (on the GPU machine, Warp on PYTHONPATH):
    python3 scripts/profile_kernel.py profile --kernels chunked,tiled --size 16384x512 --out /tmp/prof
    python3 scripts/profile_kernel.py summary /tmp/prof --json /tmp/prof/summary.json
    python3 scripts/profile_kernel.py sassmap --kernel chunked --json docs/gpu/sassmap_chunked.json  (no GPU)
"""
from __future__ import annotations

import argparse
import csv
import io
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


# ------------------------------------------------------------------------------------------ target
def target(args) -> int:
    import numpy as np
    import warp as wp

    wp.config.lineinfo = bool(args.lineinfo)     # before any module is built: modules copy it when made
    if args.cpu_blocks:
        wp.config.enable_cpu_blocks = True
    sys.path.insert(0, str(HERE))
    from bench_throughput import member_table, sync

    from vibsand.sim.solver import Effects, Ensemble

    m, n = args.size
    rng = np.random.default_rng(0)
    ens = Ensemble(member_table(m, n, rng), effects=Effects.oscillon(), n_cells=n, precision=args.precision,
                   device=args.device, kernel=args.kernel, ic="oscillon", seeds=np.arange(m),
                   cells_per_lane=args.cells_per_lane, max_registers=args.max_registers, block_dim=args.block_dim)
    t0 = time.perf_counter()
    ens.advance(args.warmup_periods)               # compile, load, warm up: the launch ncu skips
    sync(args.device)
    warm_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    win = ens.advance(args.periods)                # the profiled launch
    sync(args.device)
    wall = time.perf_counter() - t0
    steps = float(win.steps.sum())
    kern = ens.step_kernel
    rec = dict(kernel=args.kernel, kernel_name=kern.key if hasattr(kern, "key") else str(kern),
               module=getattr(kern.module, "name", ""), M=m, N=n, precision=args.precision,
               periods=args.periods, warmup_periods=args.warmup_periods, block_dim=ens.launch_block_dim,
               cells_per_lane=ens.spec.cells_per_lane, max_registers=args.max_registers,
               lineinfo=bool(args.lineinfo), steps_per_member=steps / m, cell_updates=steps * n,
               wall_s=wall, warmup_s=warm_s, cell_updates_per_s=steps * n / wall,
               ok=bool(np.all(win.status == 0)),
               note="wall_s under a profiler includes its replays; time with bench_throughput.py")
    print(json.dumps(rec), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rec, indent=1))
    return 0 if rec["ok"] else 1


def target_argv(args, kernel: str, json_path: str | None) -> list:
    m, n = args.size
    argv = [sys.executable, str(HERE / "profile_kernel.py"), "target", "--device", args.device, "--kernel", kernel,
            "--size", f"{m}x{n}", "--precision", args.precision, "--periods", str(args.periods),
            "--warmup-periods", str(args.warmup_periods), "--cells-per-lane", str(args.cells_per_lane),
            "--max-registers", str(args.max_registers), "--block-dim", str(args.block_dim)]
    if not args.lineinfo:
        argv.append("--no-lineinfo")
    if args.cpu_blocks:
        argv.append("--cpu-blocks")
    if json_path:
        argv += ["--json", json_path]
    return argv


# ----------------------------------------------------------------------------------------- profile
def run_logged(cmd, log, timeout=None) -> int:
    """Run cmd, its output appended to `log`; the exit status (124 on a timeout, when the command's whole
    process group is ended: the profiler and the program it runs)."""
    import signal

    with open(log, "a") as fh:
        fh.write(f"\n$ {' '.join(map(str, cmd))}\n")
        fh.flush()
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            return proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            fh.write("timed out\n")
            return 124


def export(ncu: str, rep: Path, stem: Path, log: Path) -> dict:
    """The report's pages as CSV/text files beside it; {page: path} of those that came out."""
    done = {}
    pages = [
        ("details", ["--page", "details", "--csv"]),
        ("details_txt", ["--page", "details", "--print-details", "all"]),
        ("raw", ["--page", "raw", "--csv", "--print-metric-instances", "details"]),
        ("raw_values", ["--page", "raw", "--csv", "--print-metric-instances", "values"]),
        ("source_sass", ["--page", "source", "--csv", "--print-source", "sass"]),
        ("source_cuda_sass", ["--page", "source", "--csv", "--print-source", "cuda,sass"]),
        ("source_cuda", ["--page", "source", "--csv", "--print-source", "cuda"]),
    ]
    for name, extra in pages:
        path = stem.parent / f"{stem.name}_{name}.{'txt' if name.endswith('_txt') else 'csv'}"
        with open(path, "w") as fh, open(log, "a") as lg:
            lg.write(f"\n$ {ncu} --import {rep} {' '.join(extra)} > {path.name}\n")
            lg.flush()
            rc = subprocess.run([ncu, "--import", str(rep), *extra], stdout=fh, stderr=lg).returncode
        if rc == 0 and path.stat().st_size > 0:
            done[name] = str(path)
        else:
            path.unlink(missing_ok=True)
            with open(log, "a") as lg:
                lg.write(f"(export {name} failed, rc={rc})\n")
    return done


def profile(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = out / "profile.log"
    ncu = shutil.which(args.ncu) if args.ncu else None
    cuda = args.device.startswith("cuda")
    results = {}
    for kernel in args.kernels:
        tjson = str(out / f"{kernel}_target.json")
        if not (ncu and cuda):
            why = "the CPU has no Nsight Compute profile" if not cuda else f"{args.ncu} not found"
            print(f"{kernel}: {why}; the target alone (no profile)", flush=True)
            rc = run_logged(target_argv(args, kernel, tjson), log, timeout=args.timeout)
            results[kernel] = dict(rc=rc, profiled=False)
            continue
        rep = out / f"{kernel}.ncu-rep"
        cmd = [ncu, "--set", "full", "--import-source", "yes", "-k", f"regex:advance_{kernel}",
               "--launch-skip", str(args.launch_skip), "--launch-count", "1", "--clock-control", args.clock_control,
               "-f", "-o", str(rep.with_suffix("")), *target_argv(args, kernel, tjson)]
        t0 = time.perf_counter()
        rc = run_logged(cmd, log, timeout=args.timeout)
        took = time.perf_counter() - t0
        print(f"{kernel}: ncu rc={rc} in {took:.0f} s, report {rep.name} {rep.stat().st_size if rep.exists() else 0} B",
              flush=True)
        pages = export(ncu, rep, out / kernel, log) if rep.exists() else {}
        results[kernel] = dict(rc=rc, profiled=rep.exists(), seconds=round(took, 1), pages=sorted(pages))
        if "raw" in pages or "raw_values" in pages:
            summ = summarize(out, kernel)
            (out / f"{kernel}_summary.json").write_text(json.dumps(summ, indent=1))
            print_summary(kernel, summ)
    (out / "profile_index.json").write_text(json.dumps(results, indent=1))
    return 0 if all(r["rc"] == 0 for r in results.values()) else 1


# ----------------------------------------------------------------------------------------- summary
def read_ncu_csv(path: Path):
    """(header, units, rows) of an ncu --csv page (lines before the header, e.g. ==PROF== notes, skipped)."""
    text = Path(path).read_text(errors="replace")
    lines = [ln for ln in text.splitlines() if ln.startswith('"')]
    rows = list(csv.reader(io.StringIO("\n".join(lines))))
    if not rows:
        return [], [], []
    header = rows[0]
    units, body = ([], rows[1:])
    if len(rows) > 1 and (not rows[1][0] or rows[1][0] == "" or all(not c or not c[0].isdigit() for c in rows[1][:3])):
        units, body = rows[1], rows[2:]
    return header, units, body


def number(s):
    try:
        return float(str(s).replace(",", ""))
    except ValueError:
        return None


STALLS = ("barrier", "branch_resolving", "dispatch_stall", "drain", "imc_miss", "lg_throttle", "long_scoreboard",
          "math_pipe_throttle", "membar", "mio_throttle", "misc", "no_instruction", "not_selected", "selected",
          "short_scoreboard", "sleeping", "tex_throttle", "wait")

METRICS = {   # what to report: ncu metric name
    "duration_ns": "gpu__time_duration.sum",
    "sm_throughput_pct": "sm__throughput.avg.pct_of_peak_sustained_elapsed",
    "compute_memory_throughput_pct": "gpu__compute_memory_throughput.avg.pct_of_peak_sustained_elapsed",
    "issue_slots_busy_pct": "sm__inst_issued.avg.pct_of_peak_sustained_active",
    "issue_active_pct": "smsp__issue_active.avg.pct_of_peak_sustained_active",
    "ipc_per_sm": "sm__inst_executed.avg.per_cycle_active",
    "ipc_issued_per_sm": "sm__inst_issued.avg.per_cycle_active",
    "warp_cycles_per_issued": "smsp__average_warp_latency_per_inst_issued.ratio",
    "eligible_warps_per_scheduler": "smsp__warps_eligible.avg.per_cycle_active",
    "active_warps_per_scheduler": "smsp__warps_active.avg.per_cycle_active",
    "no_eligible_pct": "smsp__issue_inst0.avg.pct_of_peak_sustained_active",
    "achieved_occupancy_pct": "sm__warps_active.avg.pct_of_peak_sustained_active",
    "theoretical_occupancy_pct": "sm__maximum_warps_per_active_cycle_pct",
    "theoretical_warps_per_sm": "sm__maximum_warps_avg_per_active_cycle",
    "registers_per_thread": "launch__registers_per_thread",
    "block_size": "launch__block_size",
    "grid_size": "launch__grid_size",
    "shared_per_block_static": "launch__shared_mem_per_block_static",
    "shared_per_block_dynamic": "launch__shared_mem_per_block_dynamic",
    "stack_size": "launch__stack_size",
    "blocks_limit_registers": "launch__occupancy_limit_registers",
    "blocks_limit_shared": "launch__occupancy_limit_shared_mem",
    "blocks_limit_warps": "launch__occupancy_limit_warps",
    "blocks_limit_blocks": "launch__occupancy_limit_blocks",
    "waves_per_sm": "launch__waves_per_multiprocessor",
    "local_load_inst": "smsp__sass_inst_executed_op_local_ld.sum",
    "local_store_inst": "smsp__sass_inst_executed_op_local_st.sum",
    "local_bytes_l1": "l1tex__t_bytes_pipe_lsu_mem_local_op_ld.sum",
    "spill_requests": "sass__inst_executed_register_spilling",
    "inst_executed": "smsp__inst_executed.sum",
    "thread_inst_executed": "smsp__thread_inst_executed.sum",
    "threads_per_inst": "smsp__thread_inst_executed_per_inst_executed.ratio",
    "branch_efficiency_pct": "smsp__sass_average_branch_targets_threads_uniform.pct",
    "branch_inst": "smsp__sass_inst_executed_op_branch.sum",
    "divergent_branch_targets": "smsp__sass_branch_targets_threads_divergent.sum",
    "l1_throughput_pct": "l1tex__throughput.avg.pct_of_peak_sustained_active",
    "l2_throughput_pct": "lts__throughput.avg.pct_of_peak_sustained_elapsed",
    "dram_throughput_pct": "dram__throughput.avg.pct_of_peak_sustained_elapsed",
    "dram_bytes_per_s": "dram__bytes.sum.per_second",
    "l1_hit_rate_pct": "l1tex__t_sector_hit_rate.pct",
    "shared_inst": "smsp__inst_executed_op_shared.sum",
    "shared_bank_conflicts": "l1tex__data_bank_conflicts_pipe_lsu_mem_shared.sum",
    "sm_clock_hz": "smsp__cycles_elapsed.avg.per_second",
    "pipe_fma_pct": "sm__inst_executed_pipe_fma.avg.pct_of_peak_sustained_active",
    "pipe_alu_pct": "sm__inst_executed_pipe_alu.avg.pct_of_peak_sustained_active",
    "pipe_fp64_pct": "sm__inst_executed_pipe_fp64.avg.pct_of_peak_sustained_active",
    "pipe_xu_pct": "sm__inst_executed_pipe_xu.avg.pct_of_peak_sustained_active",
    "pipe_lsu_pct": "sm__inst_executed_pipe_lsu.avg.pct_of_peak_sustained_active",
    "pipe_cbu_pct": "sm__inst_executed_pipe_cbu.avg.pct_of_peak_sustained_active",
    "pipe_adu_pct": "sm__inst_executed_pipe_adu.avg.pct_of_peak_sustained_active",
    "pipe_uniform_pct": "sm__inst_executed_pipe_uniform.avg.pct_of_peak_sustained_active",
}

OPCODE_FAMILIES = {   # the instruction mix by family: the leading opcode name (before any '.')
    "fp32": ("FADD", "FMUL", "FFMA", "FMNMX", "FSET", "FSETP", "FSEL", "FCHK", "FRND", "FSWZADD", "FMUL32I", "FADD32I",
             "FFMA32I"),
    "fp64": ("DADD", "DMUL", "DFMA", "DSETP", "DMNMX"),
    "integer": ("IADD3", "IMAD", "IMADSP", "ISETP", "LOP3", "SHF", "LEA", "IABS", "IMNMX", "FLO", "POPC", "BREV",
                "IDP", "I2I", "IADD", "IMUL", "VIADD", "VIMNMX", "SGXT", "BMSK", "PRMT", "LOP", "SHL", "SHR"),
    "conversion": ("F2F", "F2I", "I2F", "FRND", "I2FP", "F2IP"),
    "mufu (special functions)": ("MUFU",),
    "shuffle": ("SHFL",),
    "block barrier": ("BAR", "ERRBAR", "MEMBAR", "DEPBAR", "NANOSLEEP"),
    "convergence (BSSY/BSYNC/WARPSYNC)": ("BSYNC", "BSSY", "WARPSYNC"),
    "shared memory": ("LDS", "STS", "LDSM", "ATOMS"),
    "local memory": ("LDL", "STL"),
    "global memory": ("LDG", "STG", "LD", "ST", "RED", "ATOMG", "ATOM"),
    "branch": ("BRA", "BRX", "JMP", "JMX", "CALL", "RET", "EXIT", "BREAK", "BPT", "YIELD", "KILL"),
    "move / predicate": ("MOV", "MOV32I", "SEL", "P2R", "R2P", "PLOP3", "CS2R", "S2R", "S2UR", "R2UR", "UMOV", "VOTE",
                         "VOTEU", "PSETP", "ULDC", "NOP"),
}


def opcode_family(op: str) -> str:
    base = op.split(".")[0].upper()
    if base.startswith("U") and base not in ("UMOV",) and base[1:] in {o for v in OPCODE_FAMILIES.values() for o in v}:
        return "uniform datapath"
    for fam, ops in OPCODE_FAMILIES.items():
        if base in ops:
            return fam
    return "other"


def raw_metrics(out: Path, kernel: str) -> dict:
    """{metric: (value string, unit)} of the first kernel row of the raw page."""
    for name in ("raw", "raw_values"):
        p = out / f"{kernel}_{name}.csv"
        if p.exists():
            header, units, rows = read_ncu_csv(p)
            if rows:
                u = units if units else [""] * len(header)
                return {h: (rows[0][i] if i < len(rows[0]) else "", u[i] if i < len(u) else "")
                        for i, h in enumerate(header)}
    return {}


def instances(s: str):
    """[(name, value)] of an instanced metric cell ("NAME: v; NAME: v" or "v;v;...")."""
    out = []
    for part in re.split(r"[;|]", s):
        part = part.strip()
        if not part:
            continue
        if ":" in part:
            k, _, v = part.rpartition(":")
            out.append((k.strip().strip("()"), number(v)))
        else:
            out.append((None, number(part)))
    return out


def source_hotspots(out: Path, kernel: str, top: int = 25) -> dict:
    """The SASS lines with the most stall samples (and where they map to), from the source page."""
    for name in ("source_cuda_sass", "source_sass"):
        p = out / f"{kernel}_{name}.csv"
        if not p.exists():
            continue
        header, _units, rows = read_ncu_csv(p)
        if not header:
            continue
        low = [h.lower() for h in header]

        def col(*keys, low=low):
            for i, h in enumerate(low):
                if all(k in h for k in keys):
                    return i
            return None

        c_src = col("source")
        c_addr = col("address")
        c_all = col("warp stall sampling", "all")
        c_not = col("warp stall sampling", "not")
        c_exec = col("instructions executed")
        if c_all is None or c_src is None:
            continue
        recs, cur_line = [], ""
        for r in rows:
            if len(r) <= max(c_all, c_src):
                continue
            src = r[c_src]
            samples = number(r[c_all])
            addr = r[c_addr] if c_addr is not None else ""
            if not addr or addr.strip() in ("", "-"):      # a source line of the cuda,sass view
                cur_line = src.strip()
                continue
            recs.append(dict(address=addr, sass=src.strip(), samples=samples or 0.0,
                             not_issued=number(r[c_not]) if c_not is not None else None,
                             executed=number(r[c_exec]) if c_exec is not None else None, line=cur_line))
        total = sum(x["samples"] for x in recs) or 1.0
        named = name_by_sassmap(out, kernel, recs)
        hot = sorted(recs, key=lambda x: -x["samples"])[:top]
        for x in hot:
            x["share"] = x["samples"] / total
        by_op = {}
        for x in recs:
            op = x["sass"].split()[0] if x["sass"] else "?"
            if op.startswith("@"):
                op = x["sass"].split()[1] if len(x["sass"].split()) > 1 else op
            fam = opcode_family(op)
            by_op[fam] = by_op.get(fam, 0.0) + x["samples"]
        res = dict(view=name, instructions=len(recs), total_samples=total, hot=hot,
                   samples_by_family={k: v / total for k, v in sorted(by_op.items(), key=lambda kv: -kv[1])})
        if named:
            res["sassmap_matched"] = named
            for key in ("leaf", "form"):
                agg = {}
                for x in recs:
                    if key in x:
                        agg[x[key]] = agg.get(x[key], 0.0) + x["samples"]
                res[f"samples_by_{key}"] = {k: v / total for k, v in sorted(agg.items(), key=lambda kv: -kv[1])[:30]}
        return res
    return {}


def name_by_sassmap(out: Path, kernel: str, recs: list) -> float:
    """Name each profiled instruction by its Warp function, from `<kernel>_sassmap.json` (sassmap --rows of the
    same build) beside the reports: matched by offset from the kernel's first instruction, kept only where
    the opcodes agree. Returns the share of instructions matched (0 without a map)."""
    p = Path(out) / f"{kernel}_sassmap.json"
    if not p.exists() or not recs:
        return 0.0
    rows = {r["offset"]: r for r in json.loads(p.read_text()).get("sass", [])}

    def addr(x):
        a = str(x["address"]).strip()
        try:
            return int(a, 16) if a.lower().startswith("0x") or re.search("[a-f]", a.lower()) else int(a)
        except ValueError:
            return None

    addrs = [addr(x) for x in recs]
    base = min(a for a in addrs if a is not None) if any(a is not None for a in addrs) else 0
    hit = 0
    for x, a in zip(recs, addrs):
        r = rows.get(a - base) if a is not None else None
        op = x["sass"].split()[1] if x["sass"].startswith("@") and len(x["sass"].split()) > 1 else (x["sass"].split() or [""])[0]
        if r and r["op"].split(".")[0] == op.split(".")[0]:
            x["leaf"], x["form"] = r["leaf"], r["form"]
            hit += 1
    return hit / len(recs)


def summarize(out: Path, kernel: str) -> dict:
    raw = raw_metrics(Path(out), kernel)
    res = dict(kernel=kernel)
    if not raw:
        return res
    for key, metric in METRICS.items():
        if metric in raw:
            res[key] = number(raw[metric][0]) if number(raw[metric][0]) is not None else raw[metric][0]
    # stall reasons: average warp cycles per issued instruction spent in each state
    stalls = {}
    for s in STALLS:
        for metric in (f"smsp__average_warp_latency_issue_stalled_{s}.ratio",
                       f"smsp__average_warps_issue_stalled_{s}_per_issue_active.ratio"):
            if metric in raw and number(raw[metric][0]) is not None:
                stalls[s] = number(raw[metric][0])
                break
    tot = sum(v for k, v in stalls.items() if k != "selected") or 1.0
    res["stall_cycles_per_issue"] = dict(sorted(stalls.items(), key=lambda kv: -kv[1]))
    res["stall_shares"] = {k: v / tot for k, v in sorted(stalls.items(), key=lambda kv: -kv[1]) if k != "selected"}
    # instruction mix from the per-opcode instances
    for metric in ("sass__inst_executed_per_opcode", "smsp__sass_inst_executed_per_opcode"):
        if metric in raw:
            fam = {}
            ops = {}
            for name, v in instances(raw[metric][0]):
                if name is None or v is None:
                    continue
                ops[name] = ops.get(name, 0.0) + v
                f = opcode_family(name)
                fam[f] = fam.get(f, 0.0) + v
            tot_ops = sum(ops.values()) or 1.0
            res["opcodes"] = dict(sorted(ops.items(), key=lambda kv: -kv[1]))
            res["mix_shares"] = {k: v / tot_ops for k, v in sorted(fam.items(), key=lambda kv: -kv[1])}
            break
    hs = source_hotspots(Path(out), kernel)
    if hs:
        res["source"] = hs
    tj = Path(out) / f"{kernel}_target.json"
    if tj.exists():
        res["target"] = json.loads(tj.read_text())
    return res


def print_summary(kernel: str, s: dict) -> None:
    def g(k, fmt="{:.1f}"):
        v = s.get(k)
        return fmt.format(v) if isinstance(v, (int, float)) else str(v)

    print(f"--- {kernel}: SM throughput {g('sm_throughput_pct')} %, issue slots busy {g('issue_slots_busy_pct')} %, "
          f"IPC {g('ipc_per_sm', '{:.2f}')}, warp cycles per issue {g('warp_cycles_per_issued', '{:.1f}')}")
    print(f"    occupancy: theoretical {g('theoretical_occupancy_pct')} %, achieved {g('achieved_occupancy_pct')} %; "
          f"{g('registers_per_thread', '{:.0f}')} registers/thread, block {g('block_size', '{:.0f}')}, block limits: "
          f"registers {g('blocks_limit_registers', '{:.0f}')}, shared {g('blocks_limit_shared', '{:.0f}')}, "
          f"warps {g('blocks_limit_warps', '{:.0f}')}, blocks {g('blocks_limit_blocks', '{:.0f}')}")
    print(f"    local (spill) loads {g('local_load_inst', '{:.3g}')}, stores {g('local_store_inst', '{:.3g}')}; "
          f"branch efficiency {g('branch_efficiency_pct')} %; L1 {g('l1_throughput_pct')} %, L2 {g('l2_throughput_pct')} %, "
          f"DRAM {g('dram_throughput_pct')} %")
    st = s.get("stall_shares", {})
    print("    stalls: " + ", ".join(f"{k} {v:.0%}" for k, v in list(st.items())[:6]))
    mix = s.get("mix_shares", {})
    if mix:
        print("    mix: " + ", ".join(f"{k} {v:.0%}" for k, v in list(mix.items())[:8]))
    src = s.get("source", {})
    for x in src.get("hot", [])[:8]:
        print(f"    {x['share']:6.1%}  {x['sass'][:48]:<48}  {x.get('leaf', x['line'])[:70]}")
    for key in ("leaf", "form"):
        agg = src.get(f"samples_by_{key}")
        if agg:
            print(f"    stall samples by {key}: " + ", ".join(f"{k} {v:.0%}" for k, v in list(agg.items())[:8]))


def summary(args) -> int:
    out = Path(args.dir)
    kernels = args.kernels or sorted({p.name.split("_")[0] for p in out.glob("*_raw*.csv")})
    res = {}
    for k in kernels:
        res[k] = summarize(out, k)
        print_summary(k, res[k])
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1))
    return 0


# ----------------------------------------------------------------------------------------- sassmap
def python_functions(path: str):
    """[(first line, last line, name)] of the functions (nested ones too) in a Python file."""
    import ast

    try:
        tree = ast.parse(Path(path).read_text())
    except (OSError, SyntaxError):
        return []
    return [(n.lineno, n.end_lineno, n.name) for n in ast.walk(tree)
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]


_FUNCS: dict = {}


def function_at(path: str, line: int) -> str:
    """'file.py:line name' of the innermost function around `line`; a path of another machine is looked
    up by its name under this repository's kernels/."""
    local = path if Path(path).exists() else str(HERE.parent / "kernels" / Path(path).name)
    if local not in _FUNCS:
        _FUNCS[local] = python_functions(local)
    inner = [f for f in _FUNCS[local] if f[0] <= line <= f[1]]
    name = min(inner, key=lambda f: f[1] - f[0])[2] if inner else "?"
    return f"{Path(path).name}:{line} {name}"


FORM_FILES = ("chunked.py", "walk.py", "tiled.py", "loop.py", "integrator.py")
LINE_RE = re.compile(r'//## File "([^"]+)", line (\d+)(?: inlined at "([^"]+)", line (\d+))?')
INST_RE = re.compile(r"\s+/\*([0-9a-f]+)\*/\s+((?:@!?U?P[T0-9]\s+)?)([A-Z0-9]+)((?:\.[A-Z0-9_]+)*)([^;]*);")


def parse_sass(text: str):
    """[(offset, opcode with modifiers, operands, [(file, line), ...] innermost first)] of nvdisasm -gi output."""
    insts, chain, pending, in_block = [], [], [], False
    for ln in text.splitlines():
        m = LINE_RE.search(ln)
        if m:
            if not in_block:
                pending = []
            in_block = True
            pending.append((m.group(1), int(m.group(2))))
            continue
        m = INST_RE.match(ln)
        if m:
            if in_block:
                chain = pending
            in_block = False
            insts.append((int(m.group(1), 16), m.group(3) + m.group(4), (m.group(2) + m.group(5)).strip(), chain))
    return insts


_LINES: dict = {}
CALL_RE = re.compile(r"([A-Za-z_]\w*)\s*\(")
NOT_CALLEES = {"wp", "F", "int", "float", "range", "type", "static", "Edge1", "Edge2", "VecK", "max", "min", "abs"}


def source_line(path: str, line: int) -> str:
    local = path if Path(path).exists() else str(HERE.parent / "kernels" / Path(path).name)
    if local not in _LINES:
        try:
            _LINES[local] = Path(local).read_text().splitlines()
        except OSError:
            _LINES[local] = []
    lines = _LINES[local]
    return lines[line - 1] if 0 < line <= len(lines) else ""


def frames_of(chain):
    """(the innermost Python frame 'file:line func', the kernel form's frame) of an instruction's chain.

    Warp 1.19 writes no ``#line`` directives into the generic (``Any``-typed) funcs, so their
    instructions inherit the last directive of the generated file, a line of another function. A
    frame is trusted only where its caller's line calls its function by name; below the first one
    that is not, the instruction is named by what the caller's line calls ('callee?')."""
    py = [(f, ln) for f, ln in chain if f.endswith(".py")]
    if not py:
        return "(Warp runtime)", "(Warp runtime)"
    outer = py[::-1]                       # outermost (the kernel) first
    leaf = function_at(*outer[0])
    for (cf, cl), (f, ln) in zip(outer, outer[1:]):
        name = function_at(f, ln).split(" ", 1)[1]
        text = source_line(cf, cl)
        if re.search(rf"\b{re.escape(name)}\s*\(", text):
            leaf = function_at(f, ln)
            continue
        callees = [c for c in CALL_RE.findall(text.split("#")[0]) if c not in NOT_CALLEES]
        leaf = f"{Path(cf).name}:{cl} {callees[0] if callees else '?'}?"
        break
    form = next((function_at(f, ln) for f, ln in py if Path(f).name in FORM_FILES), leaf)
    return leaf, form


def sassmap(args) -> int:
    import warp as wp

    wp.config.lineinfo = True
    sys.path.insert(0, str(HERE))
    from cuda_sass import find_nvdisasm

    from vibsand.sim.cuda_build import compile_variant

    nvdisasm = find_nvdisasm()
    if not nvdisasm:
        print("nvdisasm not found: pip install 'vibsand[sass]'", file=sys.stderr)
        return 2
    m, n = args.size
    from vibsand.sim.forms import FORMS

    form = FORMS[args.kernel] if FORMS[args.kernel].blocks else FORMS["tiled"]
    given = args.cells_per_lane if form.shape_option == "cells_per_lane" else args.block_dim
    job = dict(kernel=form.name, block_dim=given or form.default_shape(n))    # chunked: block_dim carries K
    rec = compile_variant(precision=args.precision, cells=n, max_registers=args.max_registers, fast_math=False,
                          time_order=2, arch=90, keep_cubin=True, **job)
    text = subprocess.run([nvdisasm, "-gi", "-c", rec["cubin"]], capture_output=True, text=True, check=True).stdout
    insts = parse_sass(text)
    per = {}
    rows = []
    for off, op, _operands, chain in insts:
        leaf, form = frames_of(chain)
        fam = opcode_family(op)
        d = per.setdefault(leaf, dict(instructions=0, families={}, spills=0, mufu={}))
        d["instructions"] += 1
        d["families"][fam] = d["families"].get(fam, 0) + 1
        if op.split(".")[0] in ("LDL", "STL"):
            d["spills"] += 1
        if op.startswith("MUFU"):
            d["mufu"][op] = d["mufu"].get(op, 0) + 1
        rows.append(dict(offset=off, op=op, leaf=leaf, form=form))
    phases = {}
    for r in rows:
        name = r["form"].split(" ", 1)[-1]
        if name == "advance" and r["leaf"].startswith("integrator.py") and r["leaf"].endswith("?"):
            name = r["leaf"].split(" ", 1)[-1]     # a generic form func (no #line): named by the integrator's call
        ph = phases.setdefault(name, dict(instructions=0, spills=0, mufu=0, families={}))
        ph["instructions"] += 1
        ph["spills"] += r["op"].split(".")[0] in ("LDL", "STL")
        ph["mufu"] += r["op"].startswith("MUFU")
        f = opcode_family(r["op"])
        ph["families"][f] = ph["families"].get(f, 0) + 1
    total = len(rows)
    fams = {}
    for r in rows:
        f = opcode_family(r["op"])
        fams[f] = fams.get(f, 0) + 1
    from vibsand.sim import machine

    res = dict(machine=machine.describe(argv=sys.argv[1:]), nvdisasm=nvdisasm, kernel=args.kernel, N=n, precision=args.precision, resources={k: rec.get(k) for k in (
        "registers", "frame_bytes", "shared_bytes", "blocks_per_sm", "warps_per_sm", "limited_by", "block_dim",
        "cells_per_lane", "max_registers")}, instructions=total,
        families=dict(sorted(fams.items(), key=lambda kv: -kv[1])),
        phases=dict(sorted(phases.items(), key=lambda kv: -kv[1]["instructions"])),
        functions=dict(sorted(per.items(), key=lambda kv: -kv[1]["instructions"])),
        note="static counts of the compiled code (each instruction once, however often it runs)")
    if args.rows:
        res["sass"] = rows
    print(f"{args.kernel}: {total} instructions, {rec.get('registers')} registers, {rec.get('frame_bytes')} B stack, "
          f"{rec.get('warps_per_sm')} warps/SM ({rec.get('limited_by')})")
    print("  mix: " + ", ".join(f"{k} {v}" for k, v in res["families"].items()))
    print("  phases (the form's funcs the integrator calls): " + ", ".join(
        f"{k} {v['instructions']} (spills {v['spills']}, mufu {v['mufu']})" for k, v in res["phases"].items()))
    for leaf, d in list(res["functions"].items())[:args.top]:
        print(f"  {d['instructions']:6d}  {leaf:<42} spills {d['spills']:3d}  mufu {d['mufu']}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=None, separators=(",", ":")))
    return 0


# -------------------------------------------------------------------------------------------- main
def main(argv=None) -> int:
    from vibsand.cli import argtypes

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)

    def common(p):
        p.add_argument("--device", type=argtypes.device(), default="cuda:0")
        p.add_argument("--size", type=argtypes.sizes(), default="16384x512", help="MxN (one size)")
        p.add_argument("--precision", choices=("float32", "float64"), default="float32")
        p.add_argument("--periods", type=argtypes.int_at_least(1), default=2,
                       help="drive periods of the profiled launch (short, so the profiler's replays fit)")
        p.add_argument("--warmup-periods", type=argtypes.int_at_least(1), default=1)
        p.add_argument("--cells-per-lane", type=argtypes.int_at_least(0), default=0, help="chunked K (0: the default)")
        p.add_argument("--max-registers", type=argtypes.int_at_least(0), default=0)
        p.add_argument("--block-dim", type=argtypes.int_at_least(0), default=0, help="tiled block size (0: the default)")
        p.add_argument("--no-lineinfo", dest="lineinfo", action="store_false",
                       help="build without line information (no source correlation)")
        p.add_argument("--cpu-blocks", action="store_true", help="CPU: Warp's cooperative blocks (the chunked kernel)")

    t = sub.add_parser("target", help="one warm-up launch, then the launch to profile")
    common(t)
    t.add_argument("--kernel", choices=("chunked", "tiled", "loop"), default="chunked")
    t.add_argument("--json", default=None)
    p = sub.add_parser("profile", help="ncu --set full on the target, one report per kernel, exported")
    common(p)
    p.add_argument("--kernels", type=argtypes.names_of("chunked", "tiled", "loop", empty=False), default="chunked,tiled")
    p.add_argument("--out", default=os.environ.get("OUT", "/tmp/out"))
    p.add_argument("--ncu", default="ncu", help="the Nsight Compute CLI (a name on PATH or a path)")
    p.add_argument("--launch-skip", type=argtypes.int_at_least(0), default=1,
                   help="launches of the advance kernel to skip (1: the warm-up)")
    p.add_argument("--clock-control", choices=("none", "base"), default="none",
                   help="ncu's clock control (none: the card's clocks as found)")
    p.add_argument("--timeout", type=argtypes.int_at_least(1), default=400, help="seconds per profiled kernel")
    sm = sub.add_parser("sassmap", help="machine instructions mapped to the Warp functions (no GPU)")
    common(sm)
    sm.add_argument("--kernel", choices=("chunked", "tiled"), default="chunked")
    sm.add_argument("--top", type=argtypes.int_at_least(1), default=25)
    sm.add_argument("--rows", action="store_true", help="keep every instruction (offset, opcode, frames) in the JSON, "
                    "which summary uses to name the profiled hot spots")
    sm.add_argument("--json", default=None)
    s = sub.add_parser("summary", help="the key numbers of exported reports")
    s.add_argument("dir")
    s.add_argument("--kernels", type=argtypes.names_of("chunked", "tiled", "loop"), default=None)
    s.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if args.cmd != "summary":
        args.size = args.size[0]
    if args.cmd in ("target", "profile"):
        args.device = argtypes.require_device(ap, args.device)
    return dict(target=target, profile=profile, summary=summary, sassmap=sassmap)[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
