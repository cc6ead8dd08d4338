"""One writer for every output (vibsand.io.writer): run, shoot, branch and any state file are created the same way.

The lock is taken before any compute and held until the file is in place; an existing file is replaced only
with --overwrite, never when it is the command's own input or a file another process is writing; an empty
or odd name is refused before any compute; the file is built in memory and put in place by temporary file,
fsync, rename and fsync of the folder, and nothing is left behind on a failure. docs/reliability.md ("One
writer for every output") has the table.
"""
import ast
import hashlib
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from support import HD, one_error_line, run_text, text

from vibsand.cli.main import main
from vibsand.errors import InputError
from vibsand.io.outpath import OutputLock
from vibsand.io.writer import Claim, check_name

pytestmark = pytest.mark.heavy  # runs scenes and shoots: left out by -m "not heavy"

ROOT = Path(__file__).resolve().parents[1]
TINY = text(name="tiny", periods=6, model={"geometry": "planar", "boundary": "wall", "cells": 16, "effects": HD,
                                            "drive": "delta"},
            parameters={"length": 10.0, "table": {"v0": [0.0, 0.5, 1.0, 1.5]}}, initial={"noise": 0.05},
            record={"final_state": True}, numerics={"threads": 1}, verdict__last=4)
SHOOT = ["--max-iter", "0", "--periods", "1", "-q"]
BRANCH = ["--param", "gamma", "--to", "3.2", "--max-points", "2", "--periods", "1", "-q"]


def sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """A finished 4-member run with final states: the input of the shoots below."""
    p = tmp_path_factory.mktemp("src") / "src.h5"
    run_text(TINY, p)
    return p


@pytest.fixture
def src(source, tmp_path):
    """A private copy of the source run (a test may try to destroy it)."""
    p = tmp_path / "src.h5"
    p.write_bytes(source.read_bytes())
    return p


@pytest.fixture
def no_compute(monkeypatch):
    """Fail the test if a shoot or a continuation starts computing."""
    import vibsand.orbit.branch
    import vibsand.orbit.shoot

    monkeypatch.setattr(vibsand.orbit.shoot, "newton", lambda *a, **k: pytest.fail("computed"))
    monkeypatch.setattr(vibsand.orbit.branch, "continue_branch", lambda *a, **k: pytest.fail("computed"))


def leftovers(folder) -> list:
    """Temporary files and lock files left in `folder`."""
    return sorted(p.name for p in Path(folder).iterdir() if ".tmp-" in p.name or p.name.endswith(".lock"))


# ------------------------------------------------------------------------ no other way to write a file
WRITE_MODES = {"w", "w-", "x", "a", "r+"}


def _file_calls(tree):
    """(line, mode) of every `*.File(...)` call (h5py.File, File) with a mode that creates or changes a file."""
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        fn = node.func
        name = fn.attr if isinstance(fn, ast.Attribute) else fn.id if isinstance(fn, ast.Name) else None
        if name != "File":
            continue
        mode = None
        if len(node.args) >= 2 and isinstance(node.args[1], ast.Constant):
            mode = node.args[1].value
        for kw in node.keywords:
            if kw.arg == "mode" and isinstance(kw.value, ast.Constant):
                mode = kw.value.value
        if mode in WRITE_MODES:
            yield node.lineno, mode


def test_no_command_can_create_a_file_except_through_the_one_writer():
    """Every h5py.File(..., "w") (and "w-", "x", "a") in the package is in vibsand/io/writer.py; the only other
    writable open is the run store's resume ("r+", under the run's lock). No CLI module renames files itself."""
    found = []
    for py in sorted((ROOT / "vibsand").rglob("*.py")):
        rel = py.relative_to(ROOT).as_posix()
        tree = ast.parse(py.read_text(encoding="utf-8"))
        for line, mode in _file_calls(tree):
            if rel == "vibsand/io/writer.py" or (rel == "vibsand/io/store/runfile.py" and mode == "r+"):
                continue
            found.append(f"{rel}:{line}: File(..., {mode!r})")
        if rel.startswith(("vibsand/cli/", "vibsand/io/store/")) or rel == "vibsand/io/orbit_io.py":
            for node in ast.walk(tree):
                if isinstance(node, ast.Attribute) and node.attr in ("replace", "rename") and \
                        isinstance(node.value, ast.Name) and node.value.id == "os":
                    found.append(f"{rel}:{node.lineno}: os.{node.attr}")
    assert found == []
    assert "driver=\"core\"" in (ROOT / "vibsand/io/writer.py").read_text()   # the file is built in memory


# -------------------------------------------------------------------------------------- names
@pytest.mark.parametrize("name", ["", "   ", "sub/", ".", "..", "a\nb.h5", "tab\t.h5", " lead.h5", "o.h5.lock",
                                  "o.h5.journal", ".o.h5.tmp-123", "x" * 201 + ".h5"])
def test_an_empty_or_odd_output_name_is_refused_before_any_compute(name, src, tmp_path, monkeypatch, capsys,
                                                                   no_compute):
    monkeypatch.chdir(tmp_path)
    for cmd in (["shoot", str(src), *SHOOT, "-o", name], ["continue", str(src), *BRANCH, "-o", name]):
        before = sorted(os.listdir(tmp_path))
        assert main(cmd) == 2
        line = one_error_line(capsys.readouterr().err)
        assert line.startswith("vibsand: error: -o = "), line
        assert sorted(os.listdir(tmp_path)) == before
    with pytest.raises(InputError):
        check_name(name)


def test_shoot_with_an_empty_output_name_does_not_compute_and_write_nothing(src, capsys, no_compute):
    """Before: `shoot -o ''` computed, exited 0 and wrote nothing; `continue -o ''` computed the whole branch
    and then died in a ValueError traceback."""
    assert main(["shoot", str(src), *SHOOT, "-o", ""]) == 2
    assert one_error_line(capsys.readouterr().err) == "vibsand: error: -o = '': must be a file name (it is empty)"
    assert main(["continue", str(src), *BRANCH, "-o", ""]) == 2
    assert one_error_line(capsys.readouterr().err) == "vibsand: error: -o = '': must be a file name (it is empty)"


# -------------------------------------------------------------------------- existing files, sources
def test_shoot_onto_its_own_source_is_refused_with_and_without_overwrite(src, capsys, no_compute):
    """Before: `vibsand shoot src.h5 --member 0 -o src.h5` replaced the 4-member run with a 1-member states
    file, exit 0."""
    before = sha(src)
    for extra in ([], ["--overwrite"]):
        for cmd in ("shoot", "continue"):
            args = SHOOT if cmd == "shoot" else BRANCH
            assert main([cmd, str(src), "--member", "0", *args, "-o", str(src), *extra]) == 2
            line = one_error_line(capsys.readouterr().err)
            assert f"is the input {src} itself" in line, line
    assert sha(src) == before
    alias = src.with_name("alias.h5")       # the same file under another name (a hard link)
    os.link(src, alias)
    assert main(["shoot", str(src), *SHOOT, "-o", str(alias), "--overwrite"]) == 2
    assert "itself" in one_error_line(capsys.readouterr().err)
    assert sha(src) == before and leftovers(src.parent) == []


def test_an_existing_file_is_replaced_only_with_overwrite(src, tmp_path, capsys):
    out = tmp_path / "notes.h5"
    out.write_text("precious notes\n")
    assert main(["shoot", str(src), "--member", "2", *SHOOT, "-o", str(out)]) == 2
    assert "exists; pass --overwrite" in one_error_line(capsys.readouterr().err)
    assert out.read_text() == "precious notes\n"
    assert main(["shoot", str(src), "--member", "2", *SHOOT, "-o", str(out), "--overwrite"]) in (0, 1)
    capsys.readouterr()
    with h5py.File(out, "r") as f:
        assert f.attrs["format"] == "vibsand-states" and int(f.attrs["n_members"]) == 1
    assert leftovers(tmp_path) == []


def test_a_held_output_is_refused_before_any_compute(src, tmp_path, capsys, no_compute):
    """The lock of the output is held (as by a `vibsand continue` or a run on it): a second shoot or continue
    to that output is refused at once, with --overwrite too, before any compute."""
    out = tmp_path / "b.h5"
    with OutputLock(out):
        for cmd, args in (("continue", BRANCH), ("shoot", SHOOT)):
            for extra in ([], ["--overwrite"]):
                assert main([cmd, str(src), *args, "-o", str(out), *extra]) == 2
                line = one_error_line(capsys.readouterr().err)
                assert f"is being written by another vibsand run (pid {os.getpid()})" in line
        assert not out.exists()


def test_write_states_is_the_one_entry_point_and_keeps_the_rules(tmp_path):
    """A new kind of state file (a fold curve, format "vibsand-fold") written through write_states inherits the
    rules: an existing file only with overwrite, never while another writer holds it; nothing left behind."""
    from vibsand.io.orbit_io import write_states
    from vibsand.io.states import load_state
    from vibsand.orbit.shoot import Orbit

    st = load_state("radial-oscillon")
    orb = Orbit(st.params, st.effects, st.cells, periods=2, drive=st.drive)
    u = orb.pack(st.h, st.v)[None]
    kw = dict(fmt="vibsand-fold", orbits=[orb], U=u, t=1.0, verdicts=["oscillon"])
    out = tmp_path / "fold.h5"
    write_states(out, **kw)
    first = sha(out)
    with pytest.raises(InputError, match="exists; pass --overwrite"):
        write_states(out, **kw)
    with OutputLock(out):
        with pytest.raises(InputError, match="another vibsand run"):
            write_states(out, overwrite=True, **kw)
    assert sha(out) == first
    write_states(out, overwrite=True, **kw)
    with h5py.File(out, "r") as f:
        assert f.attrs["format"] == "vibsand-fold"
        assert np.array_equal(f["final/h"][0, : st.cells], st.h)
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("fault", [MemoryError, KeyboardInterrupt, "EFBIG", "ENOSPC", "EDQUOT"])
def test_a_failure_while_the_file_is_written_leaves_nothing_and_keeps_the_old_file(fault, tmp_path, monkeypatch):
    import errno

    import vibsand.io.writer as writer
    from vibsand.io.store import StoreError

    out = tmp_path / "o.h5"
    out.write_text("old\n")
    claim = Claim(out, overwrite=True).acquire()
    real = writer._write_all

    def write_all(fd, data):
        real(fd, data[: len(data) // 2])
        if isinstance(fault, str):
            raise OSError(getattr(errno, fault), os.strerror(getattr(errno, fault)))
        raise fault()

    monkeypatch.setattr(writer, "_write_all", write_all)
    try:
        with pytest.raises(KeyboardInterrupt if fault is KeyboardInterrupt else StoreError) as e:
            claim.write(lambda f: f.create_dataset("x", data=np.arange(1000)))
    finally:
        claim.release()
    if fault is not KeyboardInterrupt:
        assert str(e.value).startswith(f"creating {out} failed: ")
    assert out.read_text() == "old\n" and leftovers(tmp_path) == []


# ------------------------------------------------------------------------------ other processes
LIVE = textwrap.dedent(r'''
    import os, sys, time
    import vibsand.scan.batch as bt
    from vibsand.cli.main import main

    marker, go = sys.argv[1], sys.argv[2]
    orig = bt.compute_batch
    n = {"c": 0}
    def compute_batch(*a, **kw):
        n["c"] += 1
        r = orig(*a, **kw)
        if n["c"] == 2:                  # a live run: the file open, one batch done, the second in flight
            open(marker, "w").close()
            t0 = time.time()
            while not os.path.exists(go) and time.time() - t0 < 120:
                time.sleep(0.05)
        return r
    bt.compute_batch = compute_batch
    sys.exit(main(sys.argv[3:]))
''')


def test_shoot_and_continue_onto_a_live_run_s_output_are_refused_and_the_run_completes(src, tmp_path, capsys,
                                                                                       no_compute):
    """Before: a shoot onto a live run's output replaced the file and deleted its journal; every member was
    gone and the run still printed "complete". Now both are refused (with --overwrite too, and through a hard
    link to the file), and the run ends with all its members."""
    sf = tmp_path / "live.toml"
    sf.write_text(TINY.replace("threads = 1", "threads = 1\nbatch_size = 1"))
    out, marker, go = tmp_path / "live.h5", tmp_path / "marker", tmp_path / "go"
    child = subprocess.Popen([sys.executable, "-c", LIVE, str(marker), str(go), "run", str(sf), "-o", str(out),
                              "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        t0 = time.time()
        while not marker.exists() and child.poll() is None and time.time() - t0 < 120:
            time.sleep(0.05)
        assert marker.exists(), child.communicate()
        before = sha(out)
        for cmd, args in (("shoot", SHOOT), ("continue", BRANCH)):
            for extra in ([], ["--overwrite"]):
                assert main([cmd, str(src), *args, "-o", str(out), *extra]) == 2
                line = one_error_line(capsys.readouterr().err)
                assert f"is being written by another vibsand run (pid {child.pid})" in line, line
        if os.environ.get("HDF5_USE_FILE_LOCKING", "").upper() != "FALSE":   # the run's inode, under another name
            alias = tmp_path / "alias.h5"
            os.link(out, alias)
            assert main(["shoot", str(src), *SHOOT, "-o", str(alias), "--overwrite"]) == 2
            assert "is open for writing in another process" in one_error_line(capsys.readouterr().err)
            assert os.path.samefile(alias, out)
        assert sha(out) == before and (tmp_path / "live.h5.journal").is_dir()
    finally:
        go.touch()
        so, se = child.communicate(timeout=300)
    assert child.returncode == 0, se
    assert "complete" in so
    with h5py.File(out, "r") as f:
        assert f.attrs["format"] == "vibsand-scan" and f.attrs["complete"] == 1
        assert f["members/done"][...].all() and int(f.attrs["n_members"]) == 4


def test_two_writers_through_two_hard_links_with_hdf5_file_locking_off_never_both_run(src, tmp_path):
    """HDF5_USE_FILE_LOCKING=FALSE, one file under two names (a hard link). Before: OUT.lock is per name and HDF5
    took no lock, so a second `vibsand run` through the other name resumed the same file while the first wrote
    it (both exit 0). Now the run holds a write lock on the inode itself (vibsand.io.writer.hold_for_writing):
    the second run, with --overwrite too, and a shoot onto the other name are refused with one line, and the
    first run completes."""
    env = dict(os.environ, HDF5_USE_FILE_LOCKING="FALSE")
    sf = tmp_path / "live.toml"
    sf.write_text(TINY.replace("threads = 1", "threads = 1\nbatch_size = 1"))
    out, alias, marker, go = tmp_path / "a.h5", tmp_path / "b.h5", tmp_path / "marker", tmp_path / "go"
    assert main(["run", str(sf), "-o", str(out), "--no-progress", "--max-batches", "1"]) == 0
    os.link(out, alias)
    child = subprocess.Popen([sys.executable, "-c", LIVE, str(marker), str(go), "run", str(sf), "-o", str(out),
                              "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        t0 = time.time()
        while not marker.exists() and child.poll() is None and time.time() - t0 < 120:
            time.sleep(0.05)
        assert marker.exists(), child.communicate()
        for args in (["run", str(sf), "-o", str(alias), "--no-progress"],
                     ["run", str(sf), "-o", str(alias), "--no-progress", "--overwrite"],
                     ["shoot", str(src), *SHOOT, "-o", str(alias), "--overwrite"]):
            r = subprocess.run([sys.executable, "-m", "vibsand", *args], capture_output=True, text=True, env=env,
                               timeout=300)
            assert r.returncode == 2, (args, r.stdout, r.stderr)
            assert "open" in one_error_line(r.stderr) and "another process" in one_error_line(r.stderr), r.stderr
        assert os.path.samefile(alias, out)
    finally:
        go.touch()
        so, se = child.communicate(timeout=300)
    assert child.returncode == 0, se
    with h5py.File(out, "r") as f:
        assert f.attrs["complete"] == 1 and f["members/done"][...].all()


def _cli(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "vibsand", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **kw)


def test_two_continues_to_one_output_at_once_one_wins_the_other_is_refused_before_computing(src, tmp_path):
    """Before: both exited 0 and the file held only the second branch. Now exactly one runs; the other ends at
    once with one line (exit 2), and the file is the winner's branch."""
    out = tmp_path / "b.h5"
    ps = [_cli("continue", "radial-oscillon", *BRANCH, "-o", str(out), "--json") for _ in range(2)]
    res = [(p.wait(timeout=600), *p.communicate()) for p in ps]
    rcs = sorted(r[0] for r in res)
    assert rcs == [0, 2], res
    win = next(r for r in res if r[0] == 0)
    lose = next(r for r in res if r[0] == 2)
    line = one_error_line(lose[2])
    assert "is being written by another vibsand run" in line or "exists; pass --overwrite" in line, line
    import json

    from vibsand.io.orbit_io import read_branch

    assert np.array_equal(read_branch(out)["values"], json.loads(win[1])["values"])
    assert leftovers(tmp_path) == []
