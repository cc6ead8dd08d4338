"""vibsand.sim.warp_setup: Warp starts quietly, and a CPU run does not print a missing-driver warning."""
import os
import subprocess
import sys

import pytest

from vibsand.sim import warp_setup
from vibsand.errors import InputError
from vibsand.scan.runner import check_device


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
