"""Scans on a Dask cluster: chunking, device assignment (fake GPUs), a worker killed mid-scan,
resume, the command line; every result bit for bit equal to a single-process run."""
import os
import signal
import sys
import threading

import h5py
import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from support import HD_BASE, assert_same, text, write_scene  # noqa: E402

from vibsand.cli.main import main  # noqa: E402
from vibsand.errors import InputError  # noqa: E402
from vibsand.scan.distributed import (  # noqa: E402
    DaskBackend,
    claim_slot,
    dask_backend,
    default_workers,
    device_for_slot,
    guided_chunks,
    make_chunks,
    plan_local_devices,
    run_scene_distributed,
)
from vibsand.scan.runner import plan_batches, run_scene  # noqa: E402
from vibsand.scan.scene import parse_scene

pytestmark = pytest.mark.heavy  # compiles kernels or runs whole scripts/scenes: left out by -m "not heavy"

# the third row's time step collapses at once: frozen, invalid
SCAN = text(HD_BASE, name="dist-scan", periods=40, seeds={"repeats": 2}, verdict__last=10, record__snapshot_every=4,
            parameters__table={"v0": [0.5, 1.5, 1.5, 2.0], "B0": [0.1, 0.1, 1e14, 0.2]},
            parameters__grid={"cells": [32, 40]}, numerics={"batch_size": 5, "periods_per_launch": 10, "threads": 1})


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "ref.h5"
    s = run_scene(parse_scene(SCAN, name="dist-scan"), out, progress=False)
    assert s.complete and s.n_run == 16
    return out


@pytest.fixture(scope="module")
def cluster():
    import logging

    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}, silence_logs=logging.ERROR) as c:
        yield c


# --------------------------------------------------------------------------- pure planning
def test_chunks_split_batches_but_never_cross_them():
    todo = np.r_[0:3, 5:23]                    # a resumed file: 3, 4 done
    batches = plan_batches(todo, 8)
    chunks = make_chunks(batches, 8)
    assert len(chunks) >= 8
    assert np.array_equal(np.concatenate(chunks), todo)        # every member once, in order
    for c in chunks:
        assert len({int(i) // 8 for i in c}) == 1                # inside one aligned block
        assert any(set(c.tolist()) <= set(b.tolist()) for b in batches)
    assert len(make_chunks(batches, 2)) == len(batches)         # enough batches: kept whole
    assert make_chunks([], 4) == []


def test_guided_chunks_shrink_to_one_member_and_never_cross_batches():
    todo = np.r_[0:3, 5:100]
    batches = plan_batches(todo, 32)
    chunks = guided_chunks(batches, 2)
    assert np.array_equal(np.concatenate(chunks), todo)
    for c in chunks:
        assert any(set(c.tolist()) <= set(b.tolist()) for b in batches)
    sizes = [c.size for c in chunks]
    assert sizes[0] == 25 and sizes[-4:] == [1, 1, 1, 1]         # ceil(98 / 4) first, single members last
    assert len(chunks) < 30                                     # O(workers log members), not one per member
    assert guided_chunks([], 2) == []


def test_device_assignment_with_a_fake_device_list():
    gpus = ["cuda:0", "cuda:1", "cuda:2"]
    assert default_workers("cuda:0", 16, gpus) == 3            # one worker per GPU
    assert default_workers("cpu", 16, gpus) == 16              # one per core on the CPU
    assert plan_local_devices("cuda", 3, gpus) == gpus
    assert plan_local_devices("cuda:0", 5, gpus) == gpus + gpus[:2]   # more workers than GPUs: round robin
    assert plan_local_devices("cpu", 2, gpus) == ["cpu", "cpu"]
    # one GPU: the one-worker-per-GPU path gives one worker on it
    assert default_workers("cuda", 2, ["cuda:0"]) == 1
    assert plan_local_devices("cuda", 1, ["cuda:0"]) == ["cuda:0"]
    assert device_for_slot("cuda", 7, ["cuda:0"]) == "cuda:0"
    with pytest.raises(InputError):
        default_workers("cuda", 2, [])
    with pytest.raises(InputError):
        device_for_slot("cuda", 0, [])


def test_slots_are_exclusive_while_held_and_free_when_released(tmp_path):
    a, fa = claim_slot(str(tmp_path))
    b, fb = claim_slot(str(tmp_path))
    assert (a, b) == (0, 1)
    os.close(fa)                                                # the holder died
    c, fc = claim_slot(str(tmp_path))
    assert c == 0
    os.close(fb)
    os.close(fc)


def test_workers_claim_their_own_gpu_slot_and_kernel_cache(cluster, tmp_path):
    from distributed import Client

    with Client(cluster) as client:
        b = DaskBackend(client, cuda_devices=["cuda:0", "cuda:1"], cache_root=str(tmp_path))
        assert b.check_device("cuda") == "cuda:0"               # the name the file records
        info = list(b.workers.values())
        assert sorted(i["device"] for i in info) == ["cuda:0", "cuda:1"]   # one worker per GPU
        assert len({i["cache_dir"] for i in info}) == 2          # each its own kernel cache
        assert all(i["cache_dir"].startswith(str(tmp_path)) for i in info)
        # one GPU, two workers: both on it, still their own caches
        b1 = DaskBackend(client, cuda_devices=["cuda:0"], cache_root=str(tmp_path))
        b1.check_device("cuda")
        assert sorted(i["device"] for i in b1.workers.values()) == ["cuda:0", "cuda:0"]
        assert [i["cache_dir"] for i in b1.workers.values()] == [i["cache_dir"] for i in b.workers.values()]


def test_one_gpu_host_starts_one_worker_on_it():
    with dask_backend("cuda", cuda_devices=["cuda:0"], cache_root=None) as b:
        assert len(b.client.nthreads()) == 1
        # a fake GPU list is trusted: the worker is planned on cuda:0 without touching CUDA
        assert b.check_device("cuda") == "cuda:0"
        assert [i["device"] for i in b.workers.values()] == ["cuda:0"]


# --------------------------------------------------------------------------- a worker dies
class KillOnSecondChunk(distributed.WorkerPlugin):
    """SIGKILLs its worker shortly after the worker's 2nd chunk starts, once per test."""

    name = "kill-on-second-chunk"

    def __init__(self, marker: str):
        self.marker = marker
        self.started = 0

    def transition(self, key, start, finish, **kw):
        if finish != "executing" or not str(key).startswith("vibsand-chunk"):
            return
        self.started += 1
        if self.started != 2:
            return
        try:
            fd = os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return                                              # someone died already
        os.write(fd, f"{os.getpid()} {key}\n".encode())
        os.close(fd)
        threading.Timer(0.02, os.kill, (os.getpid(), signal.SIGKILL)).start()


def test_worker_killed_mid_scan_after_resume_still_gives_the_single_process_result(cluster, reference, tmp_path):
    import cloudpickle
    from distributed import Client

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    scene = parse_scene(SCAN, name="dist-scan")
    out = tmp_path / "dist.h5"
    s0 = run_scene(scene, out, progress=False, max_batches=1)   # a partial single-process run
    assert s0.n_run == 5 and not s0.complete
    marker = tmp_path / "killed"
    with Client(cluster) as client:   # one client at a time: the run's own comes next
        pids0 = set(client.run(os.getpid).values())
        client.register_plugin(KillOnSecondChunk(str(marker)))
    summary, stats = run_scene_distributed(scene, out, scheduler=cluster.scheduler_address,
                                           progress=True, chunks_per_worker=4)
    assert marker.exists(), "no worker was killed"
    dead_pid = int(marker.read_text().split()[0])
    assert dead_pid in pids0
    with Client(cluster) as client:
        client.wait_for_workers(2, timeout=30)                  # the nanny restarted it
        assert dead_pid not in set(client.run(os.getpid).values())
        client.unregister_worker_plugin("kill-on-second-chunk")
    assert summary.complete and summary.resumed and summary.n_done_before == 5 and summary.n_run == 11
    n_chunks = len(make_chunks(plan_batches(np.arange(5, 16), 5), 8))
    assert stats["chunks"] == n_chunks                          # each chunk written exactly once
    assert sum(w["members"] for w in stats["per_worker"].values()) == 11
    with h5py.File(out, "r") as f:
        assert f["members/done"][...].all() and f.attrs["complete"] == 1
    assert_same(reference, out)


# --------------------------------------------------------------------------- command line
def test_cli_workers_gives_the_single_process_file(reference, tmp_path, capsys):
    scene = write_scene(tmp_path, SCAN, "dist-scan")
    out = tmp_path / "cli.h5"
    rc = main(["run", str(scene), "-o", str(out), "--workers", "2", "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "complete" in text and "dask: 2 workers (cpu)" in text
    assert_same(reference, out)
    import json

    with h5py.File(out, "r") as f:
        sess = json.loads(f.attrs["sessions"])[-1]
        assert sess["backend"] == "dask" and len(sess["workers"]) == 2
    from vibsand.sim.machine import cpu_model

    assert all(w["device"] == "cpu" and w["device_name"] == cpu_model() for w in sess["workers"])


def test_cli_scheduler_partial_run_resumes_single_process_to_the_same_file(cluster, reference, tmp_path, capsys):
    scene = write_scene(tmp_path, SCAN, "dist-scan")
    out = tmp_path / "sched.h5"
    rc = main(["run", str(scene), "-o", str(out), "--scheduler", cluster.scheduler_address, "--max-batches", "2",
               "--no-progress"])
    assert rc == 0 and "incomplete" in capsys.readouterr().out
    with h5py.File(out, "r") as f:
        assert f["members/done"][...].sum() == 10 and f.attrs["complete"] == 0
    assert main(["run", str(scene), "-o", str(out), "--no-progress"]) == 0     # resumed in one process
    assert_same(reference, out)


def test_a_chunk_whose_workers_all_die_is_resubmitted(reference, tmp_path):
    """allowed-failures = 0: the scheduler gives up on the first death (KilledWorker); the client resubmits."""
    import logging

    import cloudpickle
    import dask
    from distributed import Client, LocalCluster

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    marker = tmp_path / "killed"
    out = tmp_path / "resubmitted.h5"
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                          scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}, silence_logs=logging.CRITICAL) as c:
            with Client(c) as client:
                client.register_plugin(KillOnSecondChunk(str(marker)))
            summary, stats = run_scene_distributed(parse_scene(SCAN, name="dist-scan"), out,
                                                   scheduler=c.scheduler_address, progress=False)
    assert marker.exists() and stats["resubmitted"] >= 1
    assert summary.complete and summary.n_run == 16
    assert_same(reference, out)


@pytest.mark.parametrize("argv, field", [
    (["--workers", "0"], "--workers"),
    (["--workers", "two"], "--workers"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers"),
    (["--workers", "2", "--threads", "2"], "--threads"),
])
def test_cli_bad_distributed_options_exit_2(argv, field, tmp_path, capsys):
    rc = main(["run", "default", "-o", str(tmp_path / "x.h5")] + argv)
    assert rc == 2
    err = capsys.readouterr().err
    assert err.startswith(f"vibsand: error: {field}") and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.h5").exists()


def test_cli_workers_without_dask_is_a_clean_exit_2(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)       # import distributed -> ImportError
    rc = main(["run", "default", "-o", str(tmp_path / "x.h5"), "--workers", "2"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "needs dask.distributed" in err and "vibsand[dist]" in err
    assert not (tmp_path / "x.h5").exists()


def test_a_new_worker_cache_is_seeded_with_finished_modules_only(tmp_path):
    from vibsand.scan.distributed import seed_cache

    src, dst = tmp_path / "main", tmp_path / "slot"
    (src / "wp_mod_abc").mkdir(parents=True)
    (src / "wp_mod_abc" / "mod.o").write_bytes(b"\x7fELF")
    (src / "wp_mod_abc" / "mod.meta").write_text("{}")
    (src / "wp_mod_def_p123_t456").mkdir()                    # a build in progress elsewhere
    (src / "notwarp").mkdir()
    (dst / "wp_mine").mkdir(parents=True)
    (src / "wp_mine").mkdir()
    (src / "wp_mine" / "other.o").write_bytes(b"x")          # dst already has it: untouched
    assert seed_cache(str(dst), str(src)) == 1
    assert sorted(os.listdir(dst)) == ["wp_mine", "wp_mod_abc"]
    assert (dst / "wp_mod_abc" / "mod.o").read_bytes() == b"\x7fELF"
    assert not (dst / "wp_mine" / "other.o").exists()
    assert seed_cache(str(dst), str(src)) == 0                # idempotent
    assert seed_cache(str(dst), None) == 0


def test_vibsand_device_pins_a_worker_in_cuda_runs_only(monkeypatch, tmp_path):
    import warp as wp

    from vibsand.scan.distributed import VibsandWorker

    monkeypatch.setattr(wp.config, "kernel_cache_dir", wp.config.kernel_cache_dir)  # restored after
    monkeypatch.delenv("WARP_CACHE_PATH", raising=False)
    monkeypatch.setenv("VIBSAND_DEVICE", "cuda:1")
    cpu = VibsandWorker("cpu", cuda_devices=["cuda:0", "cuda:1"], cache_root=str(tmp_path))
    cpu.setup()
    assert cpu.error is None and cpu.device == "cpu"            # a CPU run ignores the pin
    gpu = VibsandWorker("cuda", cuda_devices=["cuda:0", "cuda:1"], cache_root=str(tmp_path))
    gpu.setup()
    if wp.get_cuda_device_count() >= 2:
        assert gpu.error is None and gpu.device == "cuda:1"
    else:                                                        # the pin is checked against real devices
        assert gpu.device is None and "cuda:1" in gpu.error
    assert cpu.cache_dir.startswith(str(tmp_path))


def test_bench_scaleout_with_a_running_cluster_times_that_cluster_once_per_round(cluster, tmp_path):
    """--scheduler: one row per round for the cluster as it is (not one per local core count), and
    the client needs no device of its own with --no-single."""
    import json
    import subprocess
    import sys

    script = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "scripts", "bench_scaleout.py")
    base = [sys.executable, script, "--scheduler", cluster.scheduler_address, "--no-single", "--grid", "2",
            "--periods", "4", "--cells", "16"]
    res = subprocess.run(base + ["--json", "s.json"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    runs = json.load(open(tmp_path / "s.json"))["runs"]
    assert len(runs) == 1 and runs[0]["workers"] == 2      # the cluster's 2 workers, timed once
    assert runs[0]["requested"] == 0
    res = subprocess.run(base + ["--workers", "1"], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert res.returncode == 2 and "argument --workers: not with --scheduler" in res.stderr
