"""vibsand.sim.warp_setup: Warp starts quietly, and a CPU run does not print a missing-driver warning."""
import os
import subprocess
import sys

import pytest

from vibsand.errors import InputError
from vibsand.scan.runner import check_device
from vibsand.sim import warp_setup


class FakeWarp:
    """Writes what a native start-up writes, straight to file descriptor 2."""

    def __init__(self, *lines):
        self.lines = lines
        self.calls = 0

    def init(self):
        self.calls += 1
        for ln in self.lines:
            os.write(2, ln)


def test_the_no_driver_line_is_dropped_and_every_other_line_passes_through(capfd):
    other = b"Warp CUDA error: something else went wrong\n"
    fake = FakeWarp(b"before\n", warp_setup.NO_DRIVER_LINE + b". GPU execution will not be available.\n", other)
    warp_setup._init_without_the_no_driver_line(fake)
    err = capfd.readouterr().err
    assert fake.calls == 1
    assert err == "before\n" + other.decode()


def test_fd_2_is_restored_after_a_failing_start(capfd):
    class Broken(FakeWarp):
        def init(self):
            super().init()
            raise RuntimeError("native start failed")

    with pytest.raises(RuntimeError, match="native start failed"):
        warp_setup._init_without_the_no_driver_line(Broken(b"said before failing\n"))
    os.write(2, b"after\n")
    assert capfd.readouterr().err == "said before failing\nafter\n"


def test_starting_vibsand_prints_nothing_about_a_missing_driver():
    code = "from vibsand.sim.warp_setup import warp; wp = warp(); wp.get_device('cpu')"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert warp_setup.NO_DRIVER_LINE not in res.stderr and res.stderr.strip() == b"", res.stderr


def test_a_cuda_device_without_a_driver_is_refused_with_the_reason():
    wp = warp_setup.warp()
    with pytest.raises(InputError) as e:
        check_device("cuda:63")
    msg = str(e.value)
    assert "--device" in msg and "no such device here; available: cpu" in msg
    assert ("Warp found no CUDA driver" in msg) == (not wp.get_cuda_driver_version())


def test_a_machine_with_a_driver_starts_warp_without_catching_fd_2(monkeypatch, capfd):
    monkeypatch.setattr(warp_setup, "_cuda_driver_loadable", lambda: True)
    line = warp_setup.NO_DRIVER_LINE + b" (as if a later check printed it)\n"
    fake = FakeWarp(line)
    warp_setup._start(fake)
    assert fake.calls == 1 and capfd.readouterr().err == line.decode()
    monkeypatch.setattr(warp_setup, "_cuda_driver_loadable", lambda: False)
    warp_setup._start(fake)
    assert fake.calls == 2 and capfd.readouterr().err == ""


def test_the_driver_probe_agrees_with_warp_on_this_machine():
    wp = warp_setup.warp()
    assert warp_setup._cuda_driver_loadable() == bool(wp.get_cuda_driver_version())


# ------------------------------------------------------------------ a cold kernel cache: Warp's noise stays off
NOISY = r'''
import sys
import vibsand.sim.warp_setup as ws
orig = ws.warp
def warp():                      # the control: Warp's own chatter switched back on after vibsand's start
    wp = orig()
    wp.config.quiet = False
    if hasattr(wp, "LOG_INFO") and hasattr(wp.config, "log_level"):
        wp.config.log_level = wp.LOG_INFO
    return wp
ws.warp = warp
from vibsand.cli.main import main
sys.exit(main(sys.argv[1:]))
'''

#: the cold run: every CPU build Warp makes appended to the file named by VIBSAND_BUILDS (its module's folder)
COUNTED = r'''
import os, sys
import warp._src.build as build
orig = build.build_cpu
def counted(obj_path, *a, **kw):
    with open(os.environ["VIBSAND_BUILDS"], "a") as fh:
        fh.write(os.path.basename(os.path.dirname(obj_path)).split("_p")[0] + "\n")
    return orig(obj_path, *a, **kw)
build.build_cpu = counted
from vibsand.cli.main import main
sys.exit(main(sys.argv[1:]))
'''

WARP_NOISE = ("Module ", " load on device ", "Warp 1.", " initialized:", "Kernel cache:")


def _noise(text: str) -> list:
    return [ln for ln in text.splitlines() if any(w in ln for w in WARP_NOISE)]


@pytest.mark.heavy
def test_a_cold_kernel_cache_prints_none_of_warp_s_compile_noise(tmp_path):
    """`vibsand run` and `vibsand shoot` with an empty WARP_CACHE_PATH (every kernel compiled): neither stdout nor
    stderr holds Warp's "Module ... load on device ... took ..." lines or its init banner (warp_setup sets
    wp.config.quiet and a warning log level before Warp starts; vibsand's own "compiling Warp kernels" note goes with the progress bar).
    The run's two members advance on two threads, and each kernel module is built once (before, both threads
    built the tiled kernel: the first thread's launch and the second's replica each compiled it).
    The control, the same run with Warp's quiet switched off (in the cache the first run filled: Warp names cached
    loads too), prints them: the check sees them where they are."""
    from support import HD, text

    sf = tmp_path / "cold.toml"
    sf.write_text(text(name="cold", periods=6, model={"geometry": "planar", "boundary": "wall", "cells": 16,
                                                     "effects": HD, "drive": "delta"},
                       parameters={"length": 10.0, "table": {"v0": [0.0, 0.5]}}, initial={"noise": 0.05},
                       record={"final_state": True}, numerics={"threads": 2}, verdict__last=4))

    builds = tmp_path / "builds.txt"

    def cli(cache, *args, code=None, ok=(0,)):
        env = dict(os.environ, WARP_CACHE_PATH=str(tmp_path / cache), VIBSAND_BUILDS=str(builds))
        cmd = [sys.executable, "-c", code, *args] if code else [sys.executable, "-m", "vibsand", *args]
        r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
        assert r.returncode in ok, r.stderr[-2000:]
        return r

    r = cli("cache", "run", str(sf), "-o", str(tmp_path / "r.h5"), "--no-progress", code=COUNTED)
    assert _noise(r.stdout + r.stderr) == [], r.stdout + r.stderr
    built = builds.read_text().split()
    assert any("advance_tiled" in b for b in built) and len(built) == len(set(built)), built
    r = cli("cache", "shoot", str(tmp_path / "r.h5"), "--max-iter", "0", "--periods", "1", "-o",
            str(tmp_path / "s.h5"), ok=(0, 1))   # 1: not converged in 0 iterations; the file is written
    assert _noise(r.stdout + r.stderr) == [], r.stdout + r.stderr
    # the control in the same (now warm) cache: Warp's chatter names cached loads too, and no third build is paid
    r = cli("cache", "run", str(sf), "-o", str(tmp_path / "c.h5"), "--no-progress", code=NOISY)
    assert any("Module " in ln for ln in _noise(r.stdout + r.stderr)), r.stdout + r.stderr
