"""The output path: one writer per output (the lock beside it), and never anything but a regular file.

FIFOs, device nodes and sockets are refused before anything opens them, with --overwrite too, and are
left exactly as they were; a second run on an output whose lock is held is refused with one line, exit 2.
docs/reliability.md ("The output path") has the table.
"""
import os
import socket
import stat
import subprocess
import sys

import pytest
from support import one_error_line, text

from vibsand.cli.main import main
from vibsand.io.outpath import OutputLock, lock_path

SCENE = text(name="outpath", periods=4, model__cells=16, parameters={"length": 10.0, "grid": {"v0": [0.2, 0.9]}},
             initial=None, record=None, numerics={"batch_size": 1, "periods_per_launch": 4, "threads": 1},
             verdict__last=4)


@pytest.fixture
def scene_file(scene_file):
    """This file's scene, written (conftest's scene_file factory)."""
    return scene_file(SCENE, stem="s")


def run_cli(*args, timeout=120):
    """`python -m vibsand ARGS` in a child with a deadline: a run that opens a FIFO would hang, not fail."""
    return subprocess.run([sys.executable, "-m", "vibsand", *args], capture_output=True, text=True, timeout=timeout)


def _node(path, kind):
    if kind == "fifo":
        os.mkfifo(path)
        return None
    if kind == "socket":
        s = socket.socket(socket.AF_UNIX)
        s.bind(str(path))
        return s
    if os.geteuid() != 0:
        pytest.skip("mknod needs root")
    os.mknod(path, 0o666 | (stat.S_IFCHR if kind == "char_device" else stat.S_IFBLK), os.makedev(1, 3))
    return None


@pytest.mark.parametrize("kind", ["fifo", "char_device", "block_device", "socket"])
@pytest.mark.parametrize("overwrite", [False, True])
def test_a_fifo_device_node_or_socket_is_refused_and_left_untouched(kind, overwrite, scene_file, tmp_path, capsys):
    out = tmp_path / "node"
    keep = _node(out, kind)
    try:
        before = os.lstat(out)
        args = ["run", str(scene_file), "-o", str(out), "--no-progress", *(["--overwrite"] if overwrite else [])]
        if kind == "fifo":      # in a child with a deadline: a run that opened the FIFO would hang, not fail
            r = run_cli(*args)
            rc, err = r.returncode, r.stderr
        else:
            rc, err = main(args), capsys.readouterr().err
        assert rc == 2
        line = one_error_line(err)
        assert line.startswith(f"vibsand: error: output = '{out}': is a") and "not a regular file" in line
        after = os.lstat(out)
        assert stat.S_IFMT(after.st_mode) == stat.S_IFMT(before.st_mode) and after.st_ino == before.st_ino
        assert after.st_rdev == before.st_rdev and after.st_mtime_ns == before.st_mtime_ns
        assert sorted(p.name for p in tmp_path.iterdir()) == ["node", "s.toml"]   # no lock, no journal, no temp
    finally:
        if keep is not None:
            keep.close()


def test_a_symlink_to_a_device_node_is_replaced_with_overwrite_and_the_node_is_untouched(scene_file, tmp_path):
    if os.geteuid() != 0:
        pytest.skip("mknod needs root")
    node = tmp_path / "null"
    os.mknod(node, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    out = tmp_path / "o.h5"
    out.symlink_to(node)
    r = run_cli("run", str(scene_file), "-o", str(out), "--no-progress")
    assert r.returncode == 2 and "is a symbolic link" in one_error_line(r.stderr)
    r = run_cli("run", str(scene_file), "-o", str(out), "--no-progress", "--overwrite")
    assert r.returncode == 0, r.stderr
    assert out.is_file() and not out.is_symlink()                         # the link was replaced ...
    assert stat.S_ISCHR(os.lstat(node).st_mode) and os.lstat(node).st_rdev == os.makedev(1, 3)   # ... not its target


def test_a_second_writer_is_refused_with_one_line_while_the_lock_is_held(scene_file, tmp_path, capsys):
    out = tmp_path / "o.h5"
    with OutputLock(out):
        assert lock_path(out).exists()
        assert main(["run", str(scene_file), "-o", str(out), "--no-progress"]) == 2
        line = one_error_line(capsys.readouterr().err)
        assert f"is being written by another vibsand run (pid {os.getpid()})" in line
        assert main(["run", str(scene_file), "-o", str(out), "--no-progress", "--overwrite"]) == 2
        assert "another vibsand run" in one_error_line(capsys.readouterr().err)
        assert not out.exists()
    assert not lock_path(out).exists()                                   # released and removed
    assert main(["run", str(scene_file), "-o", str(out), "--no-progress"]) == 0
    assert out.is_file() and not lock_path(out).exists()


def test_a_lock_file_left_by_a_killed_run_does_not_block(scene_file, tmp_path, capsys):
    out = tmp_path / "o.h5"
    lock_path(out).write_text("12345\n")   # no process holds it: flock locks die with their process
    assert main(["run", str(scene_file), "-o", str(out), "--no-progress"]) == 0
    assert not lock_path(out).exists()


def test_the_lock_is_taken_again_when_its_file_was_replaced_between_open_and_lock(tmp_path, monkeypatch):
    """A holder that ends removes the lock file; a run that had opened the old file must not count it."""
    import fcntl

    out = tmp_path / "o.h5"
    calls = {"n": 0}
    real = fcntl.flock

    def flock(fd, op):
        calls["n"] += 1
        if calls["n"] == 1:               # the first holder ends right now: its lock file is removed
            os.unlink(lock_path(out))
        return real(fd, op)

    monkeypatch.setattr(fcntl, "flock", flock)
    lk = OutputLock(out).acquire()
    try:
        assert calls["n"] == 2                                   # it noticed and locked the new file
        st, now = os.fstat(lk.fd), os.stat(lock_path(out))
        assert (st.st_dev, st.st_ino) == (now.st_dev, now.st_ino)
    finally:
        lk.release()


def test_a_lock_path_that_is_a_fifo_or_a_link_is_refused(scene_file, tmp_path, capsys):
    out = tmp_path / "o.h5"
    os.mkfifo(lock_path(out))
    assert main(["run", str(scene_file), "-o", str(out), "--no-progress"]) == 2
    assert "lock file" in one_error_line(capsys.readouterr().err)
    os.unlink(lock_path(out))
    lock_path(out).symlink_to(tmp_path / "elsewhere")
    assert main(["run", str(scene_file), "-o", str(out), "--no-progress"]) == 2
    assert "symbolic link" in one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "elsewhere").exists() and not out.exists()


@pytest.mark.parametrize("kind", ["file", "fifo", "symlink"])
def test_a_journal_path_that_is_not_a_folder_is_refused_before_any_compute(kind, scene_file, tmp_path, capsys,
                                                                           monkeypatch):
    """Before: OUT.h5.journal as a plain file or a FIFO made every run fail after its first batch ("File
    exists"), and as a symlink the journal was written through it, into the folder it points to."""
    import vibsand.sim.solver

    out = tmp_path / "o.h5"
    jp = tmp_path / "o.h5.journal"
    if kind == "file":
        jp.write_text("x\n")
    elif kind == "fifo":
        os.mkfifo(jp)
    else:
        (tmp_path / "elsewhere").mkdir()
        jp.symlink_to(tmp_path / "elsewhere")
    monkeypatch.setattr(vibsand.sim.solver.Ensemble, "__init__", lambda *a, **k: pytest.fail("computed"))
    assert main(["run", str(scene_file), "-o", str(out), "--no-progress"]) == 2
    line = one_error_line(capsys.readouterr().err)
    what = {"file": "a regular file", "fifo": "a FIFO (named pipe)", "symlink": "a symbolic link"}[kind]
    assert f"its journal {jp} is {what}, not a folder" in line, line
    assert not out.exists() and not lock_path(out).exists()
    if kind == "symlink":
        assert os.listdir(tmp_path / "elsewhere") == []


def test_a_non_ascii_scene_name_with_an_ascii_terminal_is_written_escaped(tmp_path):
    """Before: with PYTHONIOENCODING=ascii the run wrote écoulement.h5, then died in a UnicodeEncodeError
    printing its summary (exit 1)."""
    sf = tmp_path / "s.toml"
    sf.write_text(SCENE.replace('name = "outpath"', 'name = "écoulement"'), encoding="utf-8")
    r = subprocess.run([sys.executable, "-m", "vibsand", "run", str(sf), "--no-progress"], capture_output=True,
                       text=True, timeout=300, cwd=tmp_path, env=dict(os.environ, PYTHONIOENCODING="ascii"))
    assert r.returncode == 0, r.stderr
    assert "\\xe9coulement.h5" in r.stdout and (tmp_path / "écoulement.h5").is_file()
