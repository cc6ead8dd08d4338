"""The runnable examples in scripts/ work at tiny sizes (smoke tests; timings are not tested)."""
import glob
import json
import os
import subprocess
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.heavy  # compiles kernels or runs whole scripts/scenes: left out by -m "not heavy"

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_raw(name, *args, tmp_path):
    """scripts/NAME ARGS in tmp_path; the CompletedProcess, whatever it returned."""
    cmd = [sys.executable, os.path.join(ROOT, "scripts", name), *args]
    return subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600)


def load_json(path, device=None):
    """A script's --json file, after checking it names the machine it ran on (vibsand.sim.machine)."""
    from vibsand.sim.machine import describe

    doc = json.load(open(path))
    block = doc["machine"]
    assert set(block) >= set(describe()) and block["device"] == device and block["cpu_count"] >= 1, block
    assert block["versions"]["numpy"] == np.__version__
    return doc


def run_script(name, *args, tmp_path):
    res = run_raw(name, *args, tmp_path=tmp_path)
    assert res.returncode == 0, res.stderr[-2000:]
    return res.stdout


def test_bench_throughput_runs_warp_and_numpy_side_by_side(tmp_path):
    out = run_script("bench_throughput.py", "--device", "cpu", "--sizes", "4x32", "--precisions", "float32",
                     "--kernels", "loop,tiled", "--scalar-math", "--peers", "numpy", "--repeats", "2", "--json", "b.json",
                     tmp_path=tmp_path)
    recs = load_json(tmp_path / "b.json", "cpu")["records"]
    impls = {r["impl"] for r in recs}
    assert {"warp-loop", "warp-tiled", "warp-tiled-scalarmath", "numpy"} <= impls
    assert all(r.get("ok", False) and r["cell_updates_per_s"] > 0 for r in recs)
    assert all(len(r["repeat_walls_s"]) == 2 and r["wall_s"] in r["repeat_walls_s"] for r in recs)
    assert "cell-upd/s" in out
    # --report reads this file and one written before vibsand.sim.machine (versions kept as "meta" keys)
    import warp as wp

    old = os.path.join(ROOT, "docs", "bench_cpu.json")
    rep = run_script("bench_throughput.py", "--report", str(tmp_path / "b.json"), old, tmp_path=tmp_path)
    assert "| warp-loop |" in rep
    for path, warp_version in ((tmp_path / "b.json", wp.__version__), (old, json.load(open(old))["meta"]["warp"])):
        assert f"{path}: " in rep and f"(cpu), Warp {warp_version}," in rep, rep[-500:]   # each file's machine


def test_bench_throughput_report_refuses_a_file_it_did_not_write_with_exit_2(tmp_path):
    (tmp_path / "other.json").write_text('{"rows": []}')
    (tmp_path / "bad.json").write_text("{")
    for name, why in (("other.json", "not a bench_throughput.py --json file"), ("bad.json", "bad.json: "),
                      ("missing.json", "No such file")):
        res = run_raw("bench_throughput.py", "--report", name, tmp_path=tmp_path)
        assert res.returncode == 2 and "argument --report" in res.stderr and why in res.stderr, res.stderr
        assert "Traceback" not in res.stderr and res.stdout == ""


def test_bench_throughput_refuses_zero_repeats_with_exit_2(tmp_path):
    res = run_raw("bench_throughput.py", "--repeats", "0", tmp_path=tmp_path)
    assert res.returncode == 2 and "--repeats" in res.stderr and "Traceback" not in res.stderr


@pytest.mark.parametrize("flag, value", [("--sizes", "64y256"), ("--scaling-size", "2x256"), ("--peer-sizes", "0x64"),
                                         ("--memory-windows", "1"), ("--kernels", "foo"), ("--precisions", "float16"),
                                         ("--effect-sets", "bogus"), ("--peers", "numpyy"), ("--block-dims", "x"),
                                         ("--max-registers", "8"), ("--periods", "0")])
def test_bench_throughput_refuses_bad_sizes_with_exit_2_before_timing_anything(flag, value, tmp_path):
    res = run_raw("bench_throughput.py", "--scaling", flag, value, tmp_path=tmp_path)
    assert res.returncode == 2 and flag in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "bench_throughput.json").exists()     # refused before anything was timed


@pytest.mark.parametrize("script, flag, value", [
    ("bench_throughput.py", "--device", "gpu"),
    ("bench_scaleout.py", "--workers", "1,two"), ("bench_scaleout.py", "--workers", "0"),
    ("bench_scaleout.py", "--cells", "4"), ("bench_scaleout.py", "--periods", "3"), ("bench_scaleout.py", "--max-foreign", "nan"),
    ("cuda_agreement.py", "--periods", "5,x"), ("cuda_agreement.py", "--periods", "50,5"),
    ("cuda_agreement.py", "--members", "0"),
    ("cuda_resources.py", "--cells", "256,big"), ("cuda_resources.py", "--precisions", "float16"),
    ("cuda_resources.py", "--max-registers", "300"), ("cuda_sass.py", "--k-pair", "8,4"),
    ("hard_cases.py", "--device", "cuda0"),
    ("oscillon_search.py", "--gamma-range", "3.6,1.8"), ("oscillon_search.py", "--geometry", "planar,sphere"),
    ("oscillon_search.py", "--length", "0"),
    ("radial_oscillon.py", "--gamma-scan", "2.9,3.9,0"), ("radial_oscillon.py", "--periods", "1"), ("radial_oscillon.py", "--gamma-scan", "2.9,3.9"),
    ("bench_ball.py", "--gamma-range", "3,9"), ("bench_ball.py", "--gammas", "0"), ("bench_ball.py", "--device", "cuda"),
    ("work_precision.py", "--ref-cells", "1000"), ("work_precision.py", "--periods", "-1"),
    ("fold_curves.py", "--max-points", "1"), ("fold_curves.py", "--safety", "0"), ("low_oscillon.py", "--periods", "0"),
    ("fold_curves.py", "--param", "beta"),
])
def test_every_script_refuses_a_bad_flag_with_exit_2_and_no_traceback(script, flag, value, tmp_path):
    res = run_raw(script, flag, value, tmp_path=tmp_path)
    assert res.returncode == 2, res.stderr
    assert f"argument {flag}" in res.stderr and "Traceback" not in res.stderr
    assert list(tmp_path.iterdir()) == []          # refused before anything was written


@pytest.mark.parametrize("script", ["bench_throughput.py", "cuda_agreement.py", "hard_cases.py", "oscillon_search.py",
                                    "work_precision.py", "radial_oscillon.py", "bench_scaleout.py", "fold_curves.py"])
def test_every_script_refuses_a_device_this_machine_lacks_with_exit_2(script, tmp_path):
    res = run_raw(script, "--device", "cuda:63", tmp_path=tmp_path)
    assert res.returncode == 2, res.stderr
    assert "argument --device: 'cuda:63': no such device here; available: cpu" in res.stderr
    assert "Traceback" not in res.stderr and list(tmp_path.iterdir()) == []


def test_bench_throughput_scaling_tracks_memory_over_the_long_run(tmp_path):
    run_script("bench_throughput.py", "--device", "cpu", "--sizes", "4x32", "--precisions", "float32",
               "--effect-sets", "oscillon", "--peers", "", "--repeats", "1", "--scaling", "--scaling-size", "8x32",
               "--memory-windows", "7", "--json", "s.json", tmp_path=tmp_path)
    recs = load_json(tmp_path / "s.json", "cpu")["records"]
    assert sorted(r["M"] for r in recs if r.get("scan") == "M") == [2, 4, 8, 16]
    assert sorted(r["N"] for r in recs if r.get("scan") == "N") == [16, 32, 64]
    mem = next(r for r in recs if r.get("scan") == "memory")
    assert mem["after_windows"] == list(range(8)) and len(mem["used_bytes"]) == 8
    assert mem["growth_bytes"] == mem["used_bytes"][-1] - mem["used_bytes"][3]   # from window 7 // 2
    fits = next(r for r in recs if r.get("scan") == "fits")["slopes"]
    assert set(fits) == {"M", "N", "periods"} and all(np.isfinite(v) for v in fits.values())


def test_bench_ball_times_every_range_and_writes_json(tmp_path):
    out = run_script("bench_ball.py", "--gammas", "50", "--repeats", "1", "--json", "b.json", tmp_path=tmp_path)
    rows = load_json(tmp_path / "b.json")["rows"]
    assert [r["function"] for r in rows] == ["attractor"] * 4 + ["impact_speed"]
    assert all(r["gammas"] == 50 and r["best_s"] > 0 for r in rows)
    assert "Gammas/s" in out


def test_bench_scaleout_one_worker_is_bit_equal_to_the_single_process_run(tmp_path):
    pytest.importorskip("distributed")
    run_script("bench_scaleout.py", "--device", "cpu", "--workers", "1", "--grid", "2", "--periods", "4",
               "--cells", "16", "--json", "s.json", tmp_path=tmp_path)
    doc = load_json(tmp_path / "s.json", "cpu")
    assert doc["scene"]["members"] == 4
    assert [r["workers"] for r in doc["runs"]] == [1] and doc["runs"][0]["bit_equal_to_single"] is True


def test_radial_oscillon_script_grows_and_scans_at_a_tiny_size(tmp_path):
    run_script("radial_oscillon.py", "--periods", "2", "--cells", "32", "--no-resolution-check", "--scan-periods",
               "1", "--gamma-scan", "2.9,3.0,0.1", "--out", ".", "--json", "r.json", tmp_path=tmp_path)
    doc = load_json(tmp_path / "r.json", "cpu")
    assert [r["gamma"] for r in doc["scan"]] == [2.9, 3.0]
    assert (tmp_path / "radial_oscillon.png").stat().st_size > 1000


def test_hard_cases_script_runs_one_case_and_writes_its_outcomes(tmp_path):
    run_script("hard_cases.py", "--only", "thin-hole", "--json", "h.json", tmp_path=tmp_path)
    outs = json.load(open(tmp_path / "h.json"))
    assert outs and all(o["case"].startswith("thin-hole") for o in outs)
    assert all(o["status"] == o["expected"] for o in outs)


def test_cuda_resources_script_compiles_one_variant_for_sm90(tmp_path):
    res = run_raw("cuda_resources.py", "--cells", "64", "--precisions", "float32", "--max-registers", "0",
                  "--json", "c.json", tmp_path=tmp_path)
    if res.returncode == 2 and "cannot compile CUDA for sm_90" in res.stderr:
        pytest.skip("this Warp build cannot compile CUDA for sm_90 (no NVRTC)")
    assert res.returncode == 0, res.stderr[-2000:]
    out = res.stdout
    recs = load_json(tmp_path / "c.json")["records"]
    assert len(recs) == 1 and recs[0]["cells"] == 64 and recs[0]["registers"] > 0, out


def test_cuda_sass_counts_the_instructions_one_cell_adds_and_the_bound_they_set(tmp_path):
    """The chunked kernel compiled at K = 2 and 4 for sm_90 and disassembled: fast math takes
    fewer instructions per cell and stage than IEEE math, and the bound is the card's issue
    slots over two stages of them."""
    res = run_raw("cuda_sass.py", "--cells", "64", "--k-pair", "2,4", "--precisions", "float32", "--json", "s.json",
                  tmp_path=tmp_path)
    if res.returncode == 2 and ("cannot compile for sm_90" in res.stderr or "nvdisasm not found" in res.stderr):
        pytest.skip(res.stderr.strip())
    assert res.returncode == 0, res.stderr[-2000:]
    doc = load_json(tmp_path / "s.json")
    ieee, fast = sorted(doc["rows"], key=lambda r: r["fast_math"])
    assert 30 < fast["float_per_cell_stage"] < ieee["float_per_cell_stage"] < 1000
    card = doc["card"]
    slots = card["sms"] * card["schedulers"] * card["lanes"] * card["clock_hz"]
    assert ieee["issue_bound_cell_updates_per_s"] == pytest.approx(slots / (2 * ieee["instructions_per_cell_stage"]))
    assert ieee["float_issue_bound_cell_updates_per_s"] == pytest.approx(slots / (2 * ieee["float_per_cell_stage"]))
    assert ieee["by_opcode"]["MUFU"] > 0          # the exponentials and square roots are there


def test_work_precision_quick_writes_table_json_and_plot(tmp_path):
    run_script("work_precision.py", "--quick", "--json", "w.json", "--out", "w.png", tmp_path=tmp_path)
    rows = load_json(tmp_path / "w.json", "cpu")["rows"]
    assert {r["measure"] for r in rows} == {"floquet", "oscillon"}
    fl = sorted((r["cells"], r["error"]) for r in rows if r["measure"] == "floquet")
    assert fl[1][1] < fl[0][1]            # refining the grid reduces the error
    assert (tmp_path / "w.png").stat().st_size > 1000


def test_oscillon_search_classifies_every_member(tmp_path):
    run_script("oscillon_search.py", "--members", "4", "--periods", "4", "--cells", "32", "--json", "s.json",
               "--npz", "s.npz", tmp_path=tmp_path)
    summary = load_json(tmp_path / "s.json", "cpu")
    for geo in ("planar", "radial"):
        assert sum(summary["groups"][geo]["counts"].values()) == 4


@pytest.mark.parametrize("script", ["bench_throughput.py", "work_precision.py", "oscillon_search.py", "cuda_agreement.py",
                                    "bench_ball.py", "bench_scaleout.py", "hard_cases.py", "radial_oscillon.py"])
def test_scripts_take_a_device_flag(script, tmp_path):
    out = run_script(script, "--help", tmp_path=tmp_path)
    assert "--device" in out


def test_cuda_agreement_script_on_the_cpu_gives_0_for_loop_and_a_few_ulp_for_tiled(tmp_path):
    """The comparison machinery itself: the CPU loop kernel against itself differs by exactly 0,
    the CPU tiled kernel (vector exp/pow) by a few ulp at most."""
    out = run_script("cuda_agreement.py", "--device", "cpu", "--members", "2", "--cells", "32", "--periods", "1,2",
                     "--json", "a.json", tmp_path=tmp_path)
    rows = load_json(tmp_path / "a.json", "cpu")["rows"]
    assert {(r["geometry"], r["precision"], r["kernel"]) for r in rows} == {
        (g, p, k) for g in ("planar", "radial") for p in ("float64", "float32") for k in ("tiled", "loop")}
    assert all(r["h_scale"] > 0.5 for r in rows)
    for r in rows:
        eps = np.finfo(r["precision"]).eps
        if r["kernel"] == "loop":
            assert r["max_abs_h"] == 0.0 and r["max_rel_mass"] == 0.0, r
        else:
            assert r["max_abs_h"] <= 8 * eps * r["h_scale"] and r["max_rel_mass"] <= 8 * eps, r
    assert "max|dh|" in out


#: the script calls `python3`: the interpreter running these tests, also from a venv not activated
_PATH = os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", "")

def test_gpu_session_first_and_tune_modes_run_every_stage_at_a_tiny_size_on_the_cpu(tmp_path):
    """The device call's script with every flag it passes, so none is found broken on the GPU machine
    (the CUDA-test stage is left out here: it is the suite itself)."""
    env = dict(os.environ, PATH=_PATH, DEV="cpu", SIZE="4x32", SWEEP="4x32", NO_INSTALL="1", OUT=str(tmp_path), T1="0",
               AGREE_FLAGS="--fast-math --periods 2,5")   # the agreement's own test is test_cuda_agreement_script_...
    res = subprocess.run(["bash", os.path.join(ROOT, "scripts", "gpu_session.sh"), "first"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-2000:]
    stages = dict(line.split()[1:3] for line in res.stdout.splitlines() if line.startswith("== ") and " rc=" in line)
    assert stages == {"bench_first": "rc=0", "agreement": "rc=0", "bench_variants": "rc=0", "bench_sweep": "rc=0"}, \
        res.stdout[-3000:]
    for name in ("bench_first", "agreement", "bench_variants", "bench_sweep"):
        load_json(tmp_path / f"{name}.json", "cpu")
    impls = {r["impl"] for r in load_json(tmp_path / "bench_variants.json", "cpu")["records"]}
    assert {"warp-tiled", "warp-tiled-elemsync", "warp-tiled-euler", "warp-tiled-fastmath", "warp-tiled-regs128"} <= impls
    env["TUNE_SIZES"] = "4x32"
    res = subprocess.run(["bash", os.path.join(ROOT, "scripts", "gpu_session.sh"), "tune"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0 and "== bench_tune rc=0" in res.stdout, res.stdout[-3000:]
    recs = load_json(tmp_path / "bench_tune.json", "cpu")["records"]
    assert {r["precision"] for r in recs} == {"float32", "float64"}
    assert {"warp-tiled-regs64", "warp-tiled-regs96", "warp-tiled-regs128"} <= {r["impl"] for r in recs}


def test_gpu_session_chunk_mode_runs_the_chunked_kernel_in_every_stage_on_the_cpu(tmp_path):
    """The chunk mode's flags, with Warp's cooperative CPU blocks standing in for CUDA."""
    env = dict(os.environ, PATH=_PATH, DEV="cpu", SIZE="4x32", NO_INSTALL="1", OUT=str(tmp_path), T1="0", KS="2,4", CAPS="96",
               CHUNK_F64="1", KS64="4", CAPS64="128", CHUNK_SIZES="4x32", KSZ="4")
    res = subprocess.run(["bash", os.path.join(ROOT, "scripts", "gpu_session.sh"), "chunk"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-2000:]
    for stage in ("bench_chunk", "bench_chunk_f64", "bench_chunk_sizes"):
        assert f"== {stage} rc=0" in res.stdout, res.stdout[-3000:]
    recs = load_json(tmp_path / "bench_chunk.json", "cpu")["records"]
    impls = {r["impl"] for r in recs if r.get("ok")}
    assert {"warp-chunked-k2", "warp-chunked-k4", "warp-chunked-k4-regs96", "warp-chunked-k4-fastmath",
            "warp-tiled"} <= impls, impls
    assert {r["block_dim"] for r in recs if r["impl"] == "warp-chunked-k2"} == {16}
    f64 = load_json(tmp_path / "bench_chunk_f64.json", "cpu")["records"]
    assert {"warp-chunked-k4", "warp-chunked-k4-regs128"} <= {r["impl"] for r in f64 if r.get("ok")}


def test_gpu_session_region_mode_runs_the_seeded_map_end_to_end_with_its_time_split_on_the_cpu(tmp_path):
    """The region mode's map stage at 3 x 3 members (its fold-curve stages skipped), seeded from the stable state
    just inside one point of the built-in fold curve: the scene it derives from radial-region starts from that
    seed file, runs, prints its kernel / host / HDF5 split, and the boundary check against the dense curve and
    the plots follow."""
    env = dict(os.environ, PATH=_PATH, DEV="cpu", GRID="3", T1="0", T3="0", NO_INSTALL="1", OUT=str(tmp_path),
               WORK=str(tmp_path / "work"), SEED_FOLDS="radial-oscillon-folds", SEED_MEMBERS="5",
               CHECK_FOLDS=os.path.join(ROOT, "docs", "data", "radial_oscillon_folds_dense.h5"))
    res = subprocess.run(["bash", os.path.join(ROOT, "scripts", "gpu_session.sh"), "region"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "== region_e2e rc=0" in res.stdout and "== region_check rc=0" in res.stdout, res.stdout[-3000:]
    log = (tmp_path / "region_e2e.log").read_text()
    assert "9 members, 9 run now" in log and "time: kernel " in log, log[:2000]
    seeds = json.loads((tmp_path / "inside_seeds.json").read_text())
    assert seeds["stable_above"] == 1 and f'file = "{tmp_path / "inside-seeds.h5"}"' in res.stdout
    check = json.loads((tmp_path / "region_check_gpu.json").read_text())
    assert check["param2"] == "B1" and check["folds"].endswith("radial_oscillon_folds_dense.h5")
    import tarfile

    with tarfile.open(tmp_path / "region-plots.tgz") as tf:
        assert "region-plots/map.png" in tf.getnames()


def test_gpu_session_profile_mode_runs_its_launches_and_benchmark_on_the_cpu_without_ncu(tmp_path):
    """The profile mode's flags: without Nsight Compute (the CPU) each kernel's target runs alone and says
    so, its archive comes back, and the benchmark beside it runs the chunked and tiled kernels."""
    import tarfile

    env = dict(os.environ, PATH=_PATH, DEV="cpu", SIZE="4x32", NO_INSTALL="1", OUT=str(tmp_path), BENCH_CAPS="96")
    res = subprocess.run(["bash", os.path.join(ROOT, "scripts", "gpu_session.sh"), "profile"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "== profile rc=0" in res.stdout and "== bench_profile rc=0" in res.stdout, res.stdout[-3000:]
    assert res.stdout.count("no Nsight Compute profile") == 2, res.stdout[-3000:]
    for kernel in ("chunked", "tiled"):
        with tarfile.open(tmp_path / f"profile_{kernel}.tgz") as tf:
            rec = json.load(tf.extractfile(f"{kernel}_target.json"))
        assert rec["kernel"] == kernel and rec["ok"] and rec["lineinfo"] and rec["periods"] == 2, rec
    impls = {r["impl"] for r in load_json(tmp_path / "bench_profile.json", "cpu")["records"] if r.get("ok")}
    assert {"warp-chunked-k16", "warp-chunked-k16-regs96", "warp-tiled"} <= impls, impls


def test_make_states_remakes_the_shipped_radial_oscillon_bit_for_bit(tmp_path):
    import h5py

    from vibsand.io.states import builtin_state_path

    out = run_script("make_states.py", "--out", str(tmp_path), tmp_path=tmp_path)
    assert "verdict oscillon" in out
    with h5py.File(tmp_path / "radial-oscillon.h5", "r") as a, h5py.File(builtin_state_path("radial-oscillon"), "r") as b:
        for name in ("final/h", "final/v", "final/t", "obs"):
            assert a[name][...].tobytes() == b[name][...].tobytes(), name
        assert a.attrs["scene_text"] == b.attrs["scene_text"]


def test_race_harness_two_runs_on_one_output_never_mix(tmp_path):
    """Two runs of different scenes on one output at the same instant, 2 trials: one wins, the other is
    refused with one line, and the file equals the winner's uninterrupted run (scripts/race_harness.py)."""
    res = run_raw("race_harness.py", "--trials", "2", "--time-limit", "300", "--workdir", str(tmp_path / "w"),
                  "--json", "race.json", tmp_path=tmp_path)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    doc = load_json(tmp_path / "race.json", "cpu")
    assert doc["trials"] == 2 and doc["counts"] == {"ok": 2}
    for rec in doc["records"]:
        assert rec["winner"] in ("a", "b") and sorted(rec["rc"].values()) == [0, 2]


@pytest.mark.heavy
def test_bench_shoot_times_the_one_launch_jacobian_beside_separate_launches_and_numpy(tmp_path):
    out = run_script("bench_shoot.py", "--repeats", "1", "--sample", "1", "--json", "s.json", tmp_path=tmp_path)
    doc = load_json(tmp_path / "s.json", "cpu")
    assert [r["form"] for r in doc["rows"]] == ["launch", "separate", "numpy"] and doc["unknowns"] == 255
    assert all(r["seconds"] > 0 for r in doc["rows"]) and "launch" in out


@pytest.mark.heavy
def test_oscillon_branch_script_at_a_tiny_size(tmp_path):
    run_script("oscillon_branch.py", "--grow", "25", "--long", "25", "--down-points", "2", "--skip-up",
               "--out", str(tmp_path), "--json", "o.json", tmp_path=tmp_path)
    doc = load_json(tmp_path / "o.json", "cpu")
    assert doc["newton"]["converged"] and doc["newton"]["residuals"][-1] <= 1e-10
    assert doc["branch_down"]["points"] == 2 and doc["stable_check"]["rel_error"] < 1e-3
    assert (tmp_path / "oscillon_branch_down.h5").exists()


@pytest.mark.heavy
def test_planar_question_script_lays_the_radial_oscillon_out_as_a_planar_layer(tmp_path):
    run_script("planar_question.py", "--periods", "50", "--json", "p.json", tmp_path=tmp_path)
    doc = load_json(tmp_path / "p.json", "cpu")
    assert doc["state"] == "radial-oscillon-as-planar" and doc["time_stepping"]["periods"] == 50
    assert doc["time_stepping"]["amp_last"] < doc["time_stepping"]["amp_first"]   # it decays


def _profile_kernel_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("profile_kernel", os.path.join(ROOT, "scripts", "profile_kernel.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_profile_summary_reads_the_exported_pages_and_names_hot_spots_by_warp_function(tmp_path):
    """profile_kernel.py summary on pages in ncu's CSV layout (header, units, one row per kernel; the source
    page one row per instruction), with a sassmap of the same build naming the hot instructions."""
    pk = _profile_kernel_module()
    metrics = {"sm__throughput.avg.pct_of_peak_sustained_elapsed": "30.5", "launch__registers_per_thread": "255",
               "sm__warps_active.avg.pct_of_peak_sustained_active": "11.9",
               "smsp__average_warp_latency_issue_stalled_wait.ratio": "3",
               "smsp__average_warp_latency_issue_stalled_short_scoreboard.ratio": "1",
               "smsp__average_warp_latency_issue_stalled_selected.ratio": "1",
               "sass__inst_executed_per_opcode": "FFMA: 600; MUFU.EX2: 100; BAR.SYNC: 100; IADD3: 200"}
    head = ["ID", "Kernel Name", *metrics]
    rows = [head, ["", "", *["" for _ in metrics]], ["0", "advance_chunked_x_cuda_kernel_forward", *metrics.values()]]
    (tmp_path / "chunked_raw.csv").write_text("==PROF== note\n" + "\n".join(
        ",".join(f'"{c}"' for c in r) for r in rows) + "\n")
    src = [["Address", "Source", "Warp Stall Sampling (All Samples)", "Warp Stall Sampling (Not-issued Samples)"],
           ["0x7f0000000000", "FFMA R1, R2, R3, R4 ;", "10", "5"],
           ["0x7f0000000010", "MUFU.EX2 R5, R6 ;", "70", "60"],
           ["0x7f0000000020", "@P0 BRA 0x40 ;", "20", "20"]]
    (tmp_path / "chunked_source_sass.csv").write_text("\n".join(",".join(f'"{c}"' for c in r) for r in src) + "\n")
    sass = [dict(offset=0, op="FFMA", leaf="step.py:207 face", form="chunked.py:158 faces"),
            dict(offset=16, op="MUFU.EX2", leaf="step.py:206 repose_friction?", form="chunked.py:158 faces"),
            dict(offset=32, op="BRA", leaf="integrator.py:204 advance", form="integrator.py:204 advance")]
    (tmp_path / "chunked_sassmap.json").write_text(json.dumps(dict(sass=sass)))
    s = pk.summarize(tmp_path, "chunked")
    assert s["sm_throughput_pct"] == 30.5 and s["registers_per_thread"] == 255
    assert s["stall_shares"] == {"wait": 0.75, "short_scoreboard": 0.25}   # 'selected' is no stall
    assert s["mix_shares"]["fp32"] == 0.6 and s["mix_shares"]["mufu (special functions)"] == 0.1
    assert s["mix_shares"]["block barrier"] == 0.1 and s["mix_shares"]["integer"] == 0.2
    src = s["source"]
    assert src["sassmap_matched"] == 1.0 and src["hot"][0]["leaf"] == "step.py:206 repose_friction?"
    assert abs(src["hot"][0]["share"] - 0.7) < 1e-12 and abs(src["samples_by_form"]["chunked.py:158 faces"] - 0.8) < 1e-12


def test_sassmap_names_an_instruction_by_its_python_frames_and_distrusts_a_frame_its_caller_does_not_call():
    """nvdisasm -gi chains: a trusted chain names the innermost wp.func; a generic func's instructions (no
    #line of their own) carry a line of another function, and are named by what the caller's line calls."""
    pk = _profile_kernel_module()
    k = os.path.join(ROOT, "kernels")
    step_lines = open(os.path.join(k, "step.py")).read().splitlines()
    face_call = next(i for i, ln in enumerate(step_lines, 1) if "slope = saturated_slope(hx)" in ln)
    outflow = next(i for i, ln in enumerate(step_lines, 1) if "avail = vol * wp.max" in ln)
    ch = open(os.path.join(k, "chunked.py")).read().splitlines()
    call_face = next(i for i, ln in enumerate(ch, 1) if "fk, tk, rk = face(" in ln)
    text = "\n".join([
        f'\t//## File "{k}/step.py", line {outflow} inlined at "{k}/step.py", line {face_call}',
        f'\t//## File "{k}/step.py", line {face_call} inlined at "{k}/chunked.py", line {call_face}',
        f'\t//## File "{k}/chunked.py", line {call_face}',
        "        /*0010*/                   MUFU.RSQ R5, R6 ;",
        "        /*0020*/                   FMUL R5, R5, R7 ;",
    ])
    insts = pk.parse_sass(text)
    assert [(o, op) for o, op, _, _ in insts] == [(16, "MUFU.RSQ"), (32, "FMUL")]
    leaf, form = pk.frames_of(insts[0][3])
    assert leaf == f"step.py:{face_call} saturated_slope?", leaf     # not outflow_fraction's line
    assert form.startswith(f"chunked.py:{call_face} faces"), form


@pytest.mark.parametrize("argv,what", [(("--param", "alpha", "--check", "1"), "--check"),
                                       (("--param", "alpha", "--planes", "B1,alpha"), "--planes")])
def test_fold_curves_in_alpha_refuses_what_only_gamma_curves_do_before_any_compute(argv, what, tmp_path):
    res = run_raw("fold_curves.py", *argv, tmp_path=tmp_path)
    assert res.returncode == 2 and what in res.stderr and "Traceback" not in res.stderr
    assert list(tmp_path.iterdir()) == []


def test_fold_curves_script_locates_the_fold_follows_a_plane_checks_it_and_writes_its_fold_file(tmp_path):
    """Started from member 7 of the built-in fold curve, the fold at the default B1 (the continuation down to it
    from the built-in oscillon is the same library call, ``vibsand.orbit.fold.start``, that tests/test_fold.py's
    fixture runs and checks against 3.03631)."""
    out = run_script("fold_curves.py", "--state", "radial-oscillon-folds", "--member", "7", "--planes", "B1", "--max-points", "2", "--check", "1", "--check-periods", "8",
                     "--fold-file", "B1=f.h5", "--json", "f.json", "--out", "img", tmp_path=tmp_path)
    doc = load_json(tmp_path / "f.json", device="cpu")
    assert abs(doc["fold"] - 3.03631) < 1e-4 and "fold at gamma" in out
    branches = doc["planes"]["B1"]["branches"]
    assert len(branches) == 2 and all(len(b["curve"]) == 2 for b in branches)
    assert branches[0]["curve"][1][1] < 13.668741 < branches[1]["curve"][1][1]      # both ways from the fold
    assert len(doc["checks"]) == 1 and set(doc["checks"][0]) == {"fold", "below", "above"}
    assert (tmp_path / "img" / "fold_curves.png").is_file()
    from vibsand.io.orbit_io import read_fold

    f = read_fold(tmp_path / "f.h5")
    assert f["param2"] == "B1" and f["values"].size == 3


def test_fold_curves_script_with_no_planes_locates_the_fold_alone_and_writes_it(tmp_path):
    """--planes "" (the grid-convergence runs): the fold, no curve, and the JSON that says so. Started from a
    state at a fold (point 0 of the built-in fold curve) it is located again where the curve has it, without the
    continuation down to it that the test above runs."""
    from vibsand.io.orbit_io import read_fold
    from vibsand.io.states import builtin_state_path

    run_script("fold_curves.py", "--state", "radial-oscillon-folds", "--planes", "", "--json", "f.json",
               tmp_path=tmp_path)
    doc = load_json(tmp_path / "f.json", device="cpu")
    want = float(read_fold(builtin_state_path("radial-oscillon-folds"))["values"][0])
    assert abs(doc["fold"] - want) < 1e-6 and doc["planes"] == {} and doc["cells"] == 128


def test_oscillon_region_script_draws_the_shipped_curves_with_their_checked_verdicts(tmp_path):
    """docs/img/oscillon_region.png's command on its shipped data; a fold file in another plane is refused."""
    docs = os.path.join(ROOT, "docs")
    run_script("oscillon_region.py", os.path.join(docs, "gpu", "h100_low_omega_folds_256.h5"), "--checks",
               os.path.join(docs, "low_omega_checks.json"), "--curves", os.path.join(docs, "fold_curves.json"),
               "--out", "r.png", tmp_path=tmp_path)
    assert (tmp_path / "r.png").stat().st_size > 10_000
    from vibsand.io.states import builtin_state_path

    res = run_raw("oscillon_region.py", str(builtin_state_path("radial-oscillon-folds")), "--out", "x.png",
                  tmp_path=tmp_path)
    assert res.returncode == 2 and "not in (gamma, omega)" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "x.png").exists()


def test_inside_seeds_script_keeps_a_stable_state_above_a_fold_and_refuses_bad_members(tmp_path):
    """Point 5 of the built-in fold curve (Gamma 2.9018, B1 13.357): its branch continued up gives a stable
    state above the fold, written as a states file whose one state a scene can start from."""
    run_script("inside_seeds.py", "radial-oscillon-folds", "-o", "s.h5", "--members", "5", "--json", "s.json",
               tmp_path=tmp_path)
    doc = json.loads((tmp_path / "s.json").read_text())
    (row,) = doc["points"]
    assert doc["seeds"] == 1 and row["seed"] > row["fold"][0] + doc["offset"] / 3
    from vibsand.io.states import load_states

    st = load_states(str(tmp_path / "s.h5"))
    assert len(st.states) == 1 and st.states[0].params["gamma"] == pytest.approx(row["seed"])
    res = run_raw("inside_seeds.py", "radial-oscillon-folds", "-o", "x.h5", "--members", "99", tmp_path=tmp_path)
    assert res.returncode == 2 and "--members" in res.stderr and not (tmp_path / "x.h5").exists()


def test_low_oscillon_script_converges_the_state_above_the_lowest_fold(tmp_path):
    run_script("low_oscillon.py", "radial-oscillon-folds", "--periods", "40", "--phases", "2", "--up", "0.02",
               "--max-points", "3", "--state", "s.h5", "--json", "low.json", tmp_path=tmp_path)
    doc = load_json(tmp_path / "low.json", device="cpu")
    assert doc["converged"] and doc["gamma"] == pytest.approx(doc["gamma_fold"] + 0.03)
    assert set(doc["shape"]) == {"peak", "crater"} and doc["branch_down"]["points"] >= 2
    from vibsand.io.states import load_state

    assert load_state(str(tmp_path / "s.h5")).params["gamma"] == pytest.approx(doc["gamma"])


def test_fold_grid_script_tabulates_the_shipped_grid_study_and_fits_its_limit(tmp_path):
    """docs/img/fold_grid.png's command on its shipped files: the radial oscillon's folds at 8 cell counts,
    the extrapolation fitted over N >= 256 below the finest fold; a file that is not a fold file: exit 2."""
    import glob

    files = sorted(glob.glob(os.path.join(ROOT, "docs", "gpu", "fold_grid", "*.json")))
    run_script("fold_grid.py", *files, "--json", "g.json", "--figure", "g.png", tmp_path=tmp_path)
    doc = json.loads((tmp_path / "g.json").read_text())
    (osc,) = [s for s in doc["series"] if s["state"] == "radial-oscillon"]
    cells = [p["cells"] for p in osc["points"]]
    assert cells == sorted(cells) and len(cells) == 8 and osc["fit"]["points"] == 5
    finest = osc["points"][-1]["fold"]
    assert 0 < finest - osc["fit"]["F_inf"] < 0.005 and osc["fit"]["p"] > 0.5
    assert (tmp_path / "g.png").stat().st_size > 10_000
    (tmp_path / "bad.json").write_text("{}")
    res = run_raw("fold_grid.py", str(tmp_path / "bad.json"), tmp_path=tmp_path)
    assert res.returncode == 2 and "not a fold file" in res.stderr and "Traceback" not in res.stderr


def test_capture_bits_script_writes_a_case_s_arrays_and_its_compare_finds_one_changed_byte(tmp_path):
    """The seam's byte capture at one case (the loop kernel, float32, planar periodic, Heun): two captures are
    byte-identical (exit 0); a copy with one byte of one array flipped, or one array gone, is not (exit 1, named)."""
    one = ("--forms", "loop", "--precisions", "float32", "--geometries", "planar-periodic", "--schemes", "2",
           "--periods", "1", "--cells", "16")
    for name in ("a.npz", "b.npz"):
        assert "4 arrays from 1 cases" in run_script("capture_bits.py", "capture", name, *one, tmp_path=tmp_path)
    run_script("capture_bits.py", "compare", "a.npz", "b.npz", tmp_path=tmp_path)
    with np.load(tmp_path / "a.npz") as f:
        arrays = dict(f)
    key = "loop-float32-planar-periodic-rk2/h"
    h = arrays[key].copy()
    h.view(np.uint8).flat[0] ^= 1
    np.savez(tmp_path / "c.npz", **{**arrays, key: h})
    np.savez(tmp_path / "d.npz", **{k: v for k, v in arrays.items() if not k.endswith("/steps")})
    for other, name in (("c.npz", key), ("d.npz", "loop-float32-planar-periodic-rk2/steps")):
        res = run_raw("capture_bits.py", "compare", "a.npz", other, tmp_path=tmp_path)
        assert res.returncode == 1 and name in res.stdout, res.stdout
    res = run_raw("capture_bits.py", "capture", "x.npz", "--forms", "strided", tmp_path=tmp_path)
    assert res.returncode == 2 and "not a case: strided" in res.stderr and "Traceback" not in res.stderr


def test_a_script_refusing_its_input_after_the_flags_ends_in_one_line_not_a_traceback(tmp_path):
    """An InputError found after the flags are read (here: fold_curves' --member beyond the states file's members)
    is one `SCRIPT: error:` line and exit 2, as at the command line (argtypes.run_script); before, a traceback."""
    res = run_raw("fold_curves.py", "--state", "radial-oscillon-folds", "--member", "999", "--planes", "",
                  tmp_path=tmp_path)
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr[-2000:]
    line = res.stderr.strip().splitlines()[-1]
    assert line.startswith("fold_curves.py: error: ") and "999" in line, line


def test_every_script_ends_through_run_script():
    """Each script's `__main__` goes through argtypes.run_script (but race_harness and profile_kernel, which import
    no vibsand module at their top: the one runs vibsand in its children, the other under a profiler)."""
    import ast

    bare = []
    for p in sorted(glob.glob(os.path.join(ROOT, "scripts", "*.py"))):
        tree = ast.parse(open(p, encoding="utf-8").read())
        mains = [n for n in tree.body if isinstance(n, ast.If) and "__main__" in ast.unparse(n.test)]
        if mains and "run_script(main)" not in ast.unparse(mains[0]):
            bare.append(os.path.basename(p))
    assert bare == ["profile_kernel.py", "race_harness.py"], bare
