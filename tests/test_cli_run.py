"""`vibsand run`: the default scene works out of the box, bad input exits 2 with one line and
no traceback before any compute, an existing output is kept without --overwrite."""
import re
import subprocess
import sys

import h5py
import numpy as np
import pytest
from support import scene

from vibsand.cli.main import main
from vibsand.scan.scene import scene_text

CLI = scene(name="cli", periods=10, parameters={"v0": 0.3, "D1": 0.3, "D2": 0.3, "grid": {"omega": [1.5, 2.0]}},
            initial=None, record=None, numerics={"periods_per_launch": 5}, verdict__last=5)
GOOD = scene_text(CLI)


def vibsand(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "vibsand", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


@pytest.mark.heavy
def test_run_without_a_scene_runs_the_default_scene(tmp_path):
    r = vibsand("run", "-o", "def.h5", "--no-progress", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "complete" in r.stdout
    with h5py.File(tmp_path / "def.h5", "r") as f:
        assert f.attrs["scene_name"] == "default" and f.attrs["scene_origin"] == "builtin:default"
        assert f["members/done"][...].all() and f.attrs["complete"] == 1
        assert "snapshots" in f and np.isfinite(f["snapshots/h"][...]).all()
        # the first run shows the point: the seeded initial condition grows the radial oscillon, the flat start
        # beside it stays flat
        assert list(f["members/verdict"][...]) == [2, 1]
        assert [x.decode() for x in f["members/ic_kind"][...]] == ["oscillon", "flat"]


@pytest.mark.heavy
def test_run_scene_file_then_rerun_recomputes_nothing(scene_file, tmp_path, capsys):
    sf = scene_file(GOOD, stem="s")
    assert main(["run", str(sf), "-o", str(tmp_path / "o.h5"), "--no-progress"]) == 0
    assert "2 run now" in capsys.readouterr().out
    with h5py.File(tmp_path / "o.h5", "r") as f:
        obs = f["obs"][...]
    assert main(["run", str(sf), "-o", str(tmp_path / "o.h5"), "--no-progress"]) == 0
    assert "0 run now" in capsys.readouterr().out
    with h5py.File(tmp_path / "o.h5", "r") as f:
        assert f["members/done"][...].all()
        np.testing.assert_array_equal(f["obs"][...], obs)
        sessions = __import__("json").loads(f.attrs["sessions"])
    assert len(sessions) == 2
    from vibsand.sim.machine import cpu_model

    assert all(s["device"] == "cpu" and s["device_name"] == cpu_model() and s["host"] for s in sessions)


def test_default_output_name_is_the_scene_name(scene_file, tmp_path, monkeypatch):
    sf = scene_file(GOOD, stem="s")
    monkeypatch.chdir(tmp_path)
    assert main(["run", str(sf), "--no-progress"]) == 0
    assert (tmp_path / "cli.h5").exists()


@pytest.mark.parametrize("text,field", [
    (scene_text(scene(CLI, parameters__grid__omega=[1.5, 2.0, 0.0])), "parameters.grid.omega[2]"),
    (scene_text(scene(CLI, model__cells=3)), "model.cells"),
    (scene_text(scene(CLI, period=3)), "period"),
    (GOOD + "\n[[broken\n", "scene"),
])
def test_bad_scene_exits_2_with_one_line_naming_the_field(scene_file, tmp_path, text, field):
    sf = scene_file(text, stem="bad")
    r = vibsand("run", str(sf), "-o", str(tmp_path / "o.h5"), "--no-progress")
    assert r.returncode == 2
    lines = [x for x in r.stderr.splitlines() if x.startswith("vibsand:")]
    assert len(lines) == 1 and lines[0].startswith(f"vibsand: error: {field}")
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "o.h5").exists()   # nothing created: refused before any compute


def test_bad_scene_is_refused_before_any_compute(scene_file, tmp_path, monkeypatch):
    import vibsand.sim.solver

    def boom(*a, **k):
        raise AssertionError("an ensemble was built for a bad scene")

    monkeypatch.setattr(vibsand.sim.solver.Ensemble, "__init__", boom)
    sf = scene_file(scene_text(scene(CLI, model__effects=["contact", "saturation", "advection"])),
                    stem="bad")  # delta drive + contact
    assert main(["run", str(sf), "-o", str(tmp_path / "o.h5")]) == 2


@pytest.mark.parametrize("args,field", [
    (["--batch-size", "0"], "--batch-size"),
    (["--threads", "0"], "--threads"),
    (["--max-batches", "-1"], "--max-batches"),
    (["--device", "cuda:7"], "--device"),
])
def test_bad_options_exit_2(scene_file, tmp_path, capsys, args, field):
    sf = scene_file(GOOD, stem="s")
    assert main(["run", str(sf), "-o", str(tmp_path / "o.h5"), "--no-progress", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"vibsand: error: {field}") and err.count("\n") == 1
    assert not (tmp_path / "o.h5").exists()


def test_unknown_builtin_name_exits_2(capsys):
    assert main(["run", "no-such-scene"]) == 2
    assert "built-in" in capsys.readouterr().err


def test_existing_output_is_kept_without_overwrite(scene_file, tmp_path, capsys):
    sf = scene_file(GOOD, stem="s")
    out = tmp_path / "o.h5"
    out.write_bytes(b"important")
    assert main(["run", str(sf), "-o", str(out), "--no-progress"]) == 2
    assert out.read_bytes() == b"important"
    assert main(["run", str(sf), "-o", str(out), "--no-progress", "--overwrite"]) == 0
    with h5py.File(out, "r") as f:
        assert f.attrs["complete"] == 1


def test_list_shows_every_builtin_scene_with_its_whole_description(capsys):
    from vibsand.scan.scene import builtin_names, builtin_path, parse_scene

    assert main(["run", "--list"]) == 0
    out = capsys.readouterr().out
    assert max(len(line) for line in out.splitlines()) <= 100
    flat = " ".join(out.split())
    for name in ("default", "oscillon-map", "hysteresis", "basin", "paper-fig5", "onset-refine"):
        assert name in builtin_names()
        sc = parse_scene(builtin_path(name).read_text(encoding="utf-8"), name=name)
        assert f"{name} {sc.size} members x {sc.periods} periods {' '.join(sc.description.split())}" in flat


def test_a_closed_stdout_ends_quietly_with_the_sigpipe_code():
    import os
    import subprocess
    import sys

    r, w = os.pipe()
    os.close(r)                                   # nobody reads: the first write fails with EPIPE
    try:
        res = subprocess.run([sys.executable, "-m", "vibsand", "run", "--list"], stdout=w, stderr=subprocess.PIPE,
                             timeout=300)
    finally:
        os.close(w)
    assert res.returncode == 141 and res.stderr == b"", res.stderr


def test_check_states_the_member_counts_without_running(capsys):
    assert main(["run", "oscillon-map", "--check"]) == 0
    assert "81 members" in capsys.readouterr().out
    assert main(["run", "onset-refine", "--check"]) == 0
    out = capsys.readouterr().out
    assert "49 members" in out and "uniform grid at that spacing would have 18721 members" in out



def test_check_refuses_a_device_that_does_not_exist_before_anything_runs(tmp_path, capsys):
    assert main(["run", "--check", "--device", "cuda:99"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vibsand: error: --device = 'cuda:99': no such device here") and err.count("\n") == 1
    assert main(["run", "--check", "--device", "cpu"]) == 0
    assert "device cpu" in capsys.readouterr().out


@pytest.mark.heavy
def test_first_run_announces_kernel_compilation_and_the_bar_counts_whole_members(scene_file, tmp_path):
    """With an empty Warp kernel cache the run says what it compiles and where the cache is; the
    bar counts finished members as whole numbers; a second run (cache full) and a --no-progress
    run say nothing of compiling, and --no-progress writes nothing to stderr at all."""
    import os

    sf = scene_file(scene_text(scene(CLI, numerics__batch_size=1)), stem="s")
    cache = tmp_path / "cache"
    env = dict(os.environ, WARP_CACHE_PATH=str(cache))

    def run(*extra):
        return subprocess.run([sys.executable, "-m", "vibsand", "run", str(sf), "-o", str(tmp_path / "o.h5"),
                               "--overwrite", *extra], capture_output=True, text=True, env=env, timeout=600)

    first = run()
    assert first.returncode == 0, first.stderr
    notes = [ln for ln in first.stderr.replace("\r", "\n").splitlines() if "compiling Warp kernels" in ln]
    assert notes and all("first run only" in n and str(cache) in n for n in notes), first.stderr
    assert "compiled in" in first.stderr
    counts = re.findall(r"\| (\S+)/2 members done", first.stderr)
    assert counts and all(c in ("0", "1", "2") for c in counts), first.stderr
    assert counts[-1] == "2"
    again = run()
    assert again.returncode == 0 and "compiling" not in again.stderr, again.stderr
    quiet = run("--no-progress")
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr


def test_a_scene_may_ask_for_every_kernel_form_the_solver_accepts(scene_file, tmp_path, capsys):
    """numerics.kernel takes "chunked" as the solver does (the scene's list once lacked it); on a CPU without
    Warp's CPU blocks the run is refused with the solver's one line naming numerics.kernel, before any file."""
    from vibsand.scan.scene import scene_from_dict
    from vibsand.vocabulary import KERNEL_CHOICES

    for form in ("auto", "loop", "tiled", "chunked"):
        assert form in KERNEL_CHOICES and scene_from_dict(scene(CLI, numerics__kernel=form)).numerics.kernel == form
    sf = scene_file(scene_text(scene(CLI, numerics__kernel="chunked")), stem="chunked")
    assert main(["run", str(sf), "-o", str(tmp_path / "o.h5"), "--no-progress", "--device", "cpu"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("vibsand: error: numerics.kernel") and "runs on CUDA" in err and err.count("\n") == 1
    assert not (tmp_path / "o.h5").exists()   # refused before the output is opened
