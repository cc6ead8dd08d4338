"""Faults: SIGKILL at every step of a batch's commit and from outside mid-batch, a full disk (simulated and,
as root, a real size-limited tmpfs), unwritable paths and existing outputs.

Every killed file must still open, hold bit for bit the reference data of every member marked done (so no
member is done before its data is on disk), and resume to a file whose datasets equal an uninterrupted run
bit for bit. A full disk and an unwritable path end `vibsand run` with one line on stderr (exit 1 for the
disk, exit 2 for the path) and leave the file resumable. docs/reliability.md ("Faults") has the table.
"""
import errno
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest
from support import (
    FROZEN_LAST,
    assert_same,
    one_error_line,
    run_text,
    scene,
    scene_and_reference,
    sha,
    text,
    write_scene,
)

from vibsand.cli.main import main
from vibsand.io import writer as writer_mod
from vibsand.io.outpath import lock_path
from vibsand.io.store import read_datasets
from vibsand.io.store import runfile as store_mod  # the module whose _fsync, _free_bytes, label the Store calls
from vibsand.scan.scene import parse_scene, scene_text

pytestmark = pytest.mark.heavy  # compiles kernels or runs whole scripts/scenes: left out by -m "not heavy"

FAULTS = scene(name="faults", parameters__table=FROZEN_LAST, seeds={"repeats": 2})
SCENE = scene_text(FAULTS)
N = 8  # members; 4 batches of 2


# ---------------------------------------------------------------------------------------- helpers
def same_bits(x, y) -> bool:
    return x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()


def check_done_members(path, ref) -> np.ndarray:
    """The file opens, and every member marked done holds the reference data bit for bit."""
    with h5py.File(path, "r") as f:
        assert f.attrs["format"] == "vibsand-scan"
        done = f["members/done"][...].astype(bool)
    a, b = read_datasets(ref), read_datasets(path)
    per_member = [k for k in a if a[k].ndim >= 1 and a[k].shape[0] == N and k != "members/done"
                  and not k.startswith("members/params") and k not in ("members/seed", "members/point",
                                                                      "members/repeat", "members/round")]
    assert "obs" in per_member and "members/verdict" in per_member and "snapshots/h" in per_member
    for k in per_member:
        assert same_bits(a[k][done], b[k][done]), k
    return done


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    return write_scene(tmp_path_factory.mktemp("scene"), SCENE, "faults")


@pytest.fixture(scope="module")
def reference(scene_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref") / "ref.h5"
    s = run_text(SCENE, out, origin=scene_file)
    assert s.complete and s.n_run == N
    return out


def resume(scene_file, out):
    return run_text(SCENE, out, origin=scene_file)


# ------------------------------------------------------------------------- SIGKILL at a chosen point
# The child runs `vibsand run` with one Store/runner step wrapped so that the process SIGKILLs itself at
# the k-th call: the same as a kill from outside at that instant, but deterministic.
CHILD = textwrap.dedent(r'''
    import os, signal, sys, time
    import numpy as np
    import vibsand.scan.batch as bt
    import vibsand.io.store.runfile as st   # where the Store's put_pad and _rows live
    from vibsand.cli.main import main

    point, k, marker = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    n = {}

    def die():
        os.kill(os.getpid(), signal.SIGKILL)

    def at(name, orig, after=False):
        def f(*a, **kw):
            n[name] = n.get(name, 0) + 1
            if n[name] == k and not after:
                die()
            r = orig(*a, **kw)
            if n[name] == k and after:
                die()
            return r
        return f

    if point == "create":            # the temporary file is complete, the rename not done
        orig_replace = os.replace
        def replace(src, dst, *a, **kw):
            if ".tmp-" in str(src):
                die()
            return orig_replace(src, dst, *a, **kw)
        os.replace = replace
    elif point == "mid_write":       # call k of put_pad (4 per batch: snapshots h, v, final h, v): k = 5 is
                                     # batch 2 with its observables in HDF5's cache, nothing else written
        st.put_pad = at("put_pad", st.put_pad)
    elif point == "data_synced":     # batch k's data flushed and fsync'ed, no verdicts, not done
        st.Store.write_results = at("write_results", st.Store.write_results)
    elif point == "before_done":     # data and verdicts durable, the done flags not written
        st.Store.mark_done = at("mark_done", st.Store.mark_done)
    elif point == "done_unflushed":  # the done flags set in HDF5's memory, not flushed
        orig = st.Store.mark_done
        def mark_done(self, idx):
            n["m"] = n.get("m", 0) + 1
            if n["m"] == k:
                sl = st._rows(np.asarray(idx, dtype=np.int64))
                from vibsand.io.verify import digests
                self.f["members/digest"][sl] = digests(self.f, sl)   # as mark_done: digests, then flags
                self.f["members/done"][sl] = 1
                die()
            return orig(self, idx)
        st.Store.mark_done = mark_done
    elif point == "after_done":      # batch k completely committed
        st.Store.mark_done = at("mark_done", st.Store.mark_done, after=True)
    elif point == "session":         # a resume, right after it recorded its session (nothing flushed)
        st.Store.add_session = at("add_session", st.Store.add_session, after=True)
    elif point == "outside":         # signal the parent in the middle of batch k's compute, then wait
        orig = bt.compute_batch
        def compute_batch(*a, **kw):
            n["c"] = n.get("c", 0) + 1
            r = orig(*a, **kw)
            if n["c"] == k:
                open(marker, "w").close()
                time.sleep(120)      # the parent's SIGKILL lands here
            return r
        bt.compute_batch = compute_batch
    sys.exit(main(sys.argv[4:]))
''')


def run_child(point, k, scene_file, out, marker=None, wait_marker=False):
    marker = str(marker or out) + ".marker"
    cmd = [sys.executable, "-c", CHILD, point, str(k), marker, "run", str(scene_file), "-o", str(out),
           "--no-progress"]
    env = dict(os.environ, HDF5_USE_FILE_LOCKING="FALSE")
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    if wait_marker:
        t0 = time.time()
        while not os.path.exists(marker) and p.poll() is None and time.time() - t0 < 120:
            time.sleep(0.02)
        assert os.path.exists(marker), p.communicate()
        p.send_signal(signal.SIGKILL)
    _, err = p.communicate(timeout=180)
    assert p.returncode == -signal.SIGKILL, (p.returncode, err)
    return err


@pytest.mark.parametrize("point,k,done_after", [
    ("mid_write", 5, {2}),
    ("data_synced", 2, {2}),
    ("before_done", 2, {2}),
    ("done_unflushed", 2, {2, 4}),   # the in-place flag may or may not have reached the OS: both are safe
    ("after_done", 3, {6}),
])
def test_sigkill_inside_a_commit_keeps_the_file_and_resumes_bit_for_bit(point, k, done_after, scene_file, reference,
                                                                         tmp_path):
    out = tmp_path / "killed.h5"
    run_child(point, k, scene_file, out)
    done = check_done_members(out, reference)           # opens; done members hold their data
    assert int(done.sum()) in done_after, done
    s = resume(scene_file, out)
    assert s.complete and s.resumed and s.n_done_before == int(done.sum())
    assert_same(reference, out)


def test_sigkill_from_outside_in_the_middle_of_a_batch(scene_file, reference, tmp_path):
    out = tmp_path / "killed.h5"
    run_child("outside", 3, scene_file, out, wait_marker=True)   # batches 1, 2 committed; 3 computed, not written
    done = check_done_members(out, reference)
    assert int(done.sum()) == 4
    s = resume(scene_file, out)
    assert s.complete and s.n_done_before == 4
    assert_same(reference, out)


def test_sigkill_while_creating_leaves_no_output_and_a_rerun_starts_afresh(scene_file, reference, tmp_path):
    out = tmp_path / "created.h5"
    run_child("create", 1, scene_file, out)
    assert not out.exists()                              # the output path never holds a partial file
    left = list(tmp_path.glob(".created.h5.tmp-*"))
    assert len(left) == 1                                # the killed temporary file stays (a hidden name)
    s = resume(scene_file, out)
    assert s.complete and not s.resumed
    assert_same(reference, out)


def test_sigkill_at_the_start_of_a_resume(scene_file, reference, tmp_path):
    out = tmp_path / "partial.h5"
    assert main(["run", str(scene_file), "-o", str(out), "--no-progress", "--max-batches", "1"]) == 0
    run_child("session", 1, scene_file, out)
    done = check_done_members(out, reference)
    assert int(done.sum()) == 2
    s = resume(scene_file, out)
    assert s.complete and s.n_done_before == 2
    assert_same(reference, out)


@pytest.mark.slow
def test_many_random_sigkills_never_leave_an_unreadable_file(scene_file, reference, tmp_path):
    """SIGKILL from outside at uniformly random instants (runs of 1-member batches, so that a good share
    of the kills land in a write or a flush); every file opens, resumes, equals the reference."""
    rng = np.random.default_rng(7)
    text = scene_text(scene(FAULTS, numerics__batch_size=1))
    sf = write_scene(tmp_path, text, "b1")
    ref = tmp_path / "b1-ref.h5"
    run_text(text, ref, origin=sf)
    env = dict(os.environ, HDF5_USE_FILE_LOCKING="FALSE")

    def start(out):
        p = subprocess.Popen([sys.executable, "-m", "vibsand", "run", str(sf), "-o", str(out), "--no-progress"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
        t0 = time.time()
        while not out.exists() and p.poll() is None and time.time() - t0 < 60:
            time.sleep(0.001)
        return p, time.time()

    p, t0 = start(tmp_path / "calibrate.h5")   # how long the run lasts once its file exists
    p.wait()
    span = time.time() - t0
    counts = []
    for trial in range(40):
        out = tmp_path / f"k{trial}.h5"
        p, _ = start(out)
        time.sleep(rng.uniform(0.0, span))
        p.send_signal(signal.SIGKILL)
        p.wait()
        with h5py.File(out, "r") as f:
            counts.append(int(f["members/done"][...].sum()))
        s = run_text(text, out, origin=sf)
        assert s.complete
        assert_same(ref, out)
    print(f"run {span:.2f} s after its file appears; members done at the {len(counts)} kills: {sorted(counts)}")
    assert min(counts) < N  # some kills landed mid-run


# ----------------------------------------------------------------------- the order of a commit
def test_no_member_is_marked_done_before_its_data_and_verdicts_are_flushed_and_fsynced(scene_file, tmp_path,
                                                                                      monkeypatch):
    """Record every write, flush and fsync of a run: for each batch, write -> flush -> fsync -> verdicts ->
    flush -> fsync -> done flag -> flush -> fsync, and `members/done` is written nowhere else."""
    log = []
    S = store_mod.Store

    def spy(name, orig):
        def f(self, *a, **kw):
            log.append((name, tuple(np.asarray(a[0]).tolist()) if a and name != "sync" else None))
            return orig(self, *a, **kw)
        return f

    for name in ("write_batch", "write_results", "mark_done", "sync"):
        monkeypatch.setattr(S, name, spy(name, getattr(S, name)))
    orig_fsync = store_mod._fsync
    monkeypatch.setattr(store_mod, "_fsync", lambda p: (log.append(("fsync", None)), orig_fsync(p))[1])
    orig_flush = h5py.File.flush
    monkeypatch.setattr(h5py.File, "flush", lambda self: (log.append(("flush", None)), orig_flush(self))[1])
    done_writes = []
    orig_setitem = h5py.Dataset.__setitem__

    def setitem(self, key, val):
        if self.name == "/members/done":
            done_writes.append(log[-1][0] if log else None)
        return orig_setitem(self, key, val)

    monkeypatch.setattr(h5py.Dataset, "__setitem__", setitem)
    s = run_text(SCENE, tmp_path / "order.h5")
    assert s.complete
    batches = [m for n, m in log if n == "write_batch"]
    assert batches == [(0, 1), (2, 3), (4, 5), (6, 7)]
    for b in batches:
        i = log.index(("write_batch", b))
        seq = [n for n, _ in log[i:i + 10]]
        assert seq == ["write_batch", "sync", "flush", "fsync", "write_results", "sync", "flush", "fsync",
                       "mark_done", "sync"], seq
        assert log[i + 8] == ("mark_done", b) and log[i + 4] == ("write_results", b)
        assert log[i + 10:i + 12] == [("flush", None), ("fsync", None)]
    assert done_writes == ["mark_done"] * len(batches)   # the flag is set inside mark_done only


# ------------------------------------------------------------------------------------ a full disk
def stops_then_resumes(scene_file, reference, out, capsys, undo, *says, done):
    """`vibsand run` ends with exit 1 and one error line that says each of `says`, the file holds its `done`
    members bit for bit, and once `undo()` lifts the fault a rerun resumes it to the uninterrupted run."""
    assert main(["run", str(scene_file), "-o", str(out), "--no-progress"]) == 1
    line = one_error_line(capsys.readouterr().err)
    assert all(x in line for x in says), line
    assert int(check_done_members(out, reference).sum()) == done
    undo()
    assert main(["run", str(scene_file), "-o", str(out), "--no-progress"]) == 0
    assert_same(reference, out)


def _enospc(*a, **kw):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_disk_full_at_a_flush_is_one_line_exit_1_and_the_file_resumes(scene_file, reference, tmp_path, monkeypatch,
                                                                      capsys):
    """fsync fails with ENOSPC in the second batch (as the store's write would on a full disk)."""
    out = tmp_path / "full.h5"
    calls = {"n": 0}
    orig = store_mod._fsync

    def fsync(path):
        calls["n"] += 1
        if calls["n"] == 4:       # 1-3: batch 1 (data, verdicts, done); 4: batch 2's data (the created file is
                                  # fsync'ed by vibsand.io.writer, before the store opens it)
            _enospc()
        return orig(path)

    monkeypatch.setattr(store_mod, "_fsync", fsync)
    stops_then_resumes(scene_file, reference, out, capsys, lambda: monkeypatch.setattr(store_mod, "_fsync", orig),
                       "No space left on device", "rerun to resume", done=2)


def test_too_little_free_space_stops_before_writing(scene_file, reference, tmp_path, monkeypatch, capsys):
    """The store checks the free space before each write: with 1 MB left it stops before batch 3."""
    out = tmp_path / "low.h5"
    calls = {"n": 0}

    def free(path):
        calls["n"] += 1     # 1: session; then per batch: data, verdicts
        return 10**12 if calls["n"] <= 5 else 10**6

    monkeypatch.setattr(store_mod, "_free_bytes", free)
    stops_then_resumes(scene_file, reference, out, capsys, monkeypatch.undo, "stopped before the disk is full",
                       "MB are free", done=4)


def test_disk_full_while_creating_is_exit_1_and_keeps_an_existing_file(scene_file, tmp_path, monkeypatch, capsys):
    out = tmp_path / "old.h5"
    out.write_bytes(b"an older result")
    monkeypatch.setattr(writer_mod, "_fsync_fd", _enospc)  # the temporary file cannot be made durable
    assert main(["run", str(scene_file), "-o", str(out), "--no-progress", "--overwrite"]) == 1
    line = one_error_line(capsys.readouterr().err)
    assert line.startswith(f"vibsand: error: creating {out} failed: No space left on device")
    assert out.read_bytes() == b"an older result"        # --overwrite replaces only a complete new file
    assert not list(tmp_path.glob(".old.h5.tmp-*"))


def test_a_memory_error_while_creating_is_one_line_exit_1_and_leaves_nothing(scene_file, reference, tmp_path,
                                                                             monkeypatch, capsys):
    """Before: a MemoryError at creation left the temporary file .NAME.tmp-PID behind."""
    out = tmp_path / "m.h5"
    real = store_mod.label

    def label(f):
        raise MemoryError("Unable to allocate 3.1 GiB for an array with shape (400000000,)")

    monkeypatch.setattr(store_mod, "label", label)
    assert main(["run", str(scene_file), "-o", str(out), "--no-progress"]) == 1
    line = one_error_line(capsys.readouterr().err)
    assert line.startswith(f"vibsand: error: creating {out} failed: out of memory (Unable to allocate"), line
    assert sorted(os.listdir(tmp_path)) == []                  # no file, no temporary file, no lock, no journal
    monkeypatch.setattr(store_mod, "label", real)
    assert main(["run", str(scene_file), "-o", str(out), "--no-progress"]) == 0
    assert_same(reference, out)


def _root_mount(where, opts):
    if os.geteuid() != 0 or not shutil.which("mount"):
        pytest.skip("needs root and mount(8) for a size-limited tmpfs")
    where.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(where)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")


def _umount(where):
    subprocess.run(["umount", "-l", str(where)], capture_output=True)


BIG = scene_text(scene(FAULTS, periods=400, record__snapshot_every=1, numerics__periods_per_launch=100,
                       verdict__last=20))


def test_a_real_full_disk_is_one_line_exit_1_and_the_file_resumes_when_space_is_back(tmp_path, capsys):
    """A tmpfs of 1.5 MB (root only): the run stops before the disk is full; the file opens, holds the done
    members, and resumes bit for bit once the tmpfs is grown. (Before the free-space check, HDF5 hit
    ENOSPC mid-flush: a segfault at exit and a file that no longer opened, docs/reliability.md.)"""
    mnt = tmp_path / "mnt"
    _root_mount(mnt, "size=1500k")
    try:
        sf, ref = scene_and_reference(tmp_path, BIG, "big")
        out = mnt / "big.h5"
        assert main(["run", str(sf), "-o", str(out), "--no-progress"]) == 1
        line = one_error_line(capsys.readouterr().err)
        assert "stopped before the disk is full" in line and "rerun to resume" in line
        with h5py.File(out, "r") as f:
            n_done = int(f["members/done"][...].sum())
            assert 0 < n_done < N and f.attrs["complete"] == 0
        subprocess.run(["mount", "-o", "remount,size=64m", str(mnt)], check=True)
        assert main(["run", str(sf), "-o", str(out), "--no-progress"]) == 0
        assert f"resumed: {n_done} members were already done" in capsys.readouterr().out
        assert_same(ref, out)
    finally:
        _umount(mnt)


def test_a_real_full_disk_at_creation_leaves_nothing(tmp_path, capsys, scene_file):
    mnt = tmp_path / "mnt"
    _root_mount(mnt, "size=64k")
    try:
        out = mnt / "x.h5"
        assert main(["run", str(scene_file), "-o", str(out), "--no-progress"]) == 1
        assert "No space left on device" in one_error_line(capsys.readouterr().err)
        assert os.listdir(mnt) == []
    finally:
        _umount(mnt)


def _fill_to(mnt, free):
    """Fill the filesystem at `mnt` until about `free` bytes are left; returns the bytes left."""
    st = os.statvfs(mnt)
    with open(mnt / "filler", "wb") as f:
        f.write(b"\0" * max(0, st.f_bavail * st.f_frsize - free))
    st = os.statvfs(mnt)
    return st.f_bavail * st.f_frsize


@pytest.mark.parametrize("free_kb", [10, 30])
def test_a_nearly_full_disk_at_creation_is_one_line_exit_1_and_the_rerun_equals_the_reference(
        free_kb, tmp_path, scene_file, reference):
    """A tmpfs with 10 or 30 KB free (root only; the new file needs about 100 KB). Before: exit 139 (SIGSEGV)
    with no message, a temporary file left."""
    mnt = tmp_path / "mnt"
    _root_mount(mnt, "size=8m")
    try:
        left = _fill_to(mnt, free_kb << 10)
        out = mnt / "x.h5"
        r = subprocess.run([sys.executable, "-m", "vibsand", "run", str(scene_file), "-o", str(out), "--no-progress"],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 1, r.stderr[-2000:]
        line = one_error_line(r.stderr)
        assert line == f"vibsand: error: creating {out} failed: No space left on device", line
        assert os.listdir(mnt) == ["filler"]                   # no file, no temporary file, no lock
        print(f"{left} bytes free: {line}")
        os.unlink(mnt / "filler")
        assert main(["run", str(scene_file), "-o", str(out), "--no-progress"]) == 0
        assert_same(reference, out)
    finally:
        _umount(mnt)


# ------------------------------------------------------------------------------- unwritable paths
@pytest.mark.parametrize("where", ["missing_dir", "through_a_file", "is_a_dir", "read_only_fs"])
def test_an_unwritable_output_path_is_exit_2_with_one_line_before_any_compute(where, scene_file, tmp_path, capsys,
                                                                             monkeypatch):
    import vibsand.sim.solver

    (tmp_path / "afile").write_text("x")
    if where == "read_only_fs":
        _root_mount(tmp_path / "ro", "size=64k,ro")
    path = {"missing_dir": tmp_path / "no" / "such" / "o.h5", "through_a_file": tmp_path / "afile" / "o.h5",
            "is_a_dir": tmp_path, "read_only_fs": tmp_path / "ro" / "o.h5"}[where]
    monkeypatch.setattr(vibsand.sim.solver.Ensemble, "__init__", lambda *a, **k: pytest.fail("computed"))
    try:
        assert main(["run", str(scene_file), "-o", str(path), "--no-progress"]) == 2
        line = one_error_line(capsys.readouterr().err)
        assert line.startswith(f"vibsand: error: output = '{path}'")
        assert not list(tmp_path.rglob(".*.tmp-*"))
    finally:
        if where == "read_only_fs":
            _umount(tmp_path / "ro")


def test_resuming_on_a_read_only_filesystem_is_exit_2_and_the_file_is_untouched(scene_file, tmp_path, capsys):
    mnt = tmp_path / "mnt"
    _root_mount(mnt, "size=2m")
    try:
        out = mnt / "o.h5"
        assert main(["run", str(scene_file), "-o", str(out), "--no-progress", "--max-batches", "1"]) == 0
        before = sha(out)
        subprocess.run(["mount", "-o", "remount,ro", str(mnt)], check=True)
        assert main(["run", str(scene_file), "-o", str(out), "--no-progress"]) == 2
        line = one_error_line(capsys.readouterr().err)
        assert "Read-only file system" in line
        assert sha(out) == before
    finally:
        _umount(mnt)


# ----------------------------------------------------------------------------- existing outputs
def _other_scene_file(reference, tmp_path):
    p = tmp_path / "other.h5"
    shutil.copy(reference, p)
    with h5py.File(p, "r+") as f:
        f.attrs["scene_text"] = scene_text(scene(FAULTS, parameters__table__v0=[0.3, 0.9, 1.5, 1.5]))
    return p


@pytest.mark.parametrize("kind", ["text", "empty", "truncated_vibsand", "foreign_hdf5", "other_scene", "other_device",
                                  "symlink_to_text"])
def test_an_existing_output_is_never_overwritten_without_overwrite(kind, scene_file, reference, tmp_path, capsys):
    out = tmp_path / "o.h5"
    if kind == "text":
        out.write_text("precious notes\n")
    elif kind == "empty":
        out.write_bytes(b"")
    elif kind == "truncated_vibsand":
        out.write_bytes(reference.read_bytes()[: reference.stat().st_size // 2])
    elif kind == "foreign_hdf5":
        with h5py.File(out, "w") as f:
            f["x"] = np.arange(3)
    elif kind == "other_scene":
        shutil.move(_other_scene_file(reference, tmp_path), out)
    elif kind == "other_device":
        shutil.copy(reference, out)
        with h5py.File(out, "r+") as f:
            f.attrs["device"] = "cuda:0"
    elif kind == "symlink_to_text":
        (tmp_path / "notes.txt").write_text("precious notes\n")
        out.symlink_to(tmp_path / "notes.txt")
    target = out.resolve()
    before, mtime = sha(target), target.stat().st_mtime_ns
    assert main(["run", str(scene_file), "-o", str(out), "--no-progress"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "--overwrite" in line
    assert sha(target) == before and target.stat().st_mtime_ns == mtime
    # --overwrite replaces it with a complete new run (a symlink itself is replaced, not its target)
    assert main(["run", str(scene_file), "-o", str(out), "--no-progress", "--overwrite"]) == 0
    capsys.readouterr()
    assert_same(reference, out)
    if kind == "symlink_to_text":
        assert not out.is_symlink() and (tmp_path / "notes.txt").read_text() == "precious notes\n"


def test_a_file_another_process_is_writing_is_never_resumed_or_replaced(scene_file, tmp_path, capsys):
    """A second `vibsand run` (even with --overwrite) or a `vibsand plot` on an output that a live process
    holds open for writing (HDF5's file lock) is refused: replacing it would silently orphan that run."""
    if os.environ.get("HDF5_USE_FILE_LOCKING", "").upper() == "FALSE":
        pytest.skip("HDF5 file locking is switched off here")
    out = tmp_path / "live.h5"
    assert main(["run", str(scene_file), "-o", str(out), "--no-progress", "--max-batches", "1"]) == 0
    capsys.readouterr()
    holder = subprocess.Popen([sys.executable, "-c", "import h5py, sys, time; f = h5py.File(sys.argv[1], 'r+'); "
                               "print('open', flush=True); time.sleep(120)", str(out)], stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "open"
        before = sha(out)
        for extra in ([], ["--overwrite"]):
            assert main(["run", str(scene_file), "-o", str(out), "--no-progress", *extra]) == 2
            line = one_error_line(capsys.readouterr().err)
            assert "is open in another process" in line
        assert main(["plot", str(out), "-o", str(tmp_path / "plots")]) == 2
        assert "is open for writing in another process" in one_error_line(capsys.readouterr().err)
        assert sha(out) == before and not (tmp_path / "plots").exists()
    finally:
        holder.kill()
        holder.wait()
    assert main(["run", str(scene_file), "-o", str(out), "--no-progress"]) == 0   # once it is closed: resumes


# --------------------------------------------------------------- a file-size limit (ulimit -f)
FSIZE_SCENE = scene_text(scene(FAULTS, periods=100, record__snapshot_every=1, seeds__repeats=6,
                               numerics__periods_per_launch=50, verdict__last=20))
N_FSIZE = 24


@pytest.fixture(scope="module")
def fsize_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("fsize")
    return scene_and_reference(d, FSIZE_SCENE, "fsize")


def _run_limited(sf, out, limit):
    import resource

    def pre():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)   # so that write() returns EFBIG (Python ignores it too)

    return subprocess.run([sys.executable, "-m", "vibsand", "run", str(sf), "-o", str(out), "--no-progress"],
                          preexec_fn=pre, capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, HDF5_USE_FILE_LOCKING="FALSE"))


@pytest.mark.parametrize("fraction", [0.1, 0.3, 0.6, 0.9])
def test_a_file_size_limit_at_creation_or_later_is_one_line_leaves_no_temp_file_and_resumes(fraction, fsize_files,
                                                                                              tmp_path):
    """`ulimit -f` at 10, 30, 60 and 90 % of the finished file (the new file alone is about a quarter of it). Before:
    at 10 % (and 30 % of other scenes) HDF5 met EFBIG while the file was created: 264 lines of "Exception
    ignored", exit 139 (SIGSEGV), the temporary file and the lock file left behind."""
    sf, ref = fsize_files
    out = tmp_path / "f.h5"
    r = _run_limited(sf, out, int(fraction * ref.stat().st_size))
    assert r.returncode == 1, r.stderr[-2000:]
    line = one_error_line(r.stderr)
    assert "File too large" in line, line
    assert not list(tmp_path.glob(".*.tmp-*")) and not lock_path(out).exists()
    if line.startswith(f"vibsand: error: creating {out} failed"):
        assert not out.exists()
    else:
        assert "rerun to resume" in line
    s = run_text(FSIZE_SCENE, out, origin=sf)
    assert s.complete
    assert_same(ref, out)
    print(f"limit {fraction:.0%} of {ref.stat().st_size} bytes: {line}")


@pytest.mark.parametrize("fraction", [0.65, 0.72, 0.8, 0.87, 0.95])
def test_a_file_size_limit_is_one_line_exit_1_and_the_file_opens_and_resumes_bit_for_bit(fraction, fsize_files,
                                                                                          tmp_path):
    """`ulimit -f` at five points of the run: each stops before HDF5 meets EFBIG ("stopped before the
    file-size limit", reported like a full disk), the file opens with the members done so far, and the
    resume without the limit equals the uninterrupted run."""
    sf, ref = fsize_files
    out = tmp_path / "f.h5"
    r = _run_limited(sf, out, int(fraction * ref.stat().st_size))
    assert r.returncode == 1, r.stderr[-2000:]
    line = one_error_line(r.stderr)
    assert "stopped before the file-size limit" in line and "File too large" in line and "rerun to resume" in line
    with h5py.File(out, "r") as f:
        n_done = int(f["members/done"][...].sum())
        assert f.attrs["complete"] == 0
    assert 0 < n_done < N_FSIZE
    s = run_text(FSIZE_SCENE, out, origin=sf)
    assert s.complete and s.n_done_before == n_done
    assert_same(ref, out)
    print(f"limit {fraction:.0%} of {ref.stat().st_size} bytes: {n_done} of {N_FSIZE} done; {s.notes}")


@pytest.mark.parametrize("fraction", [1.1, 1.2])
def test_a_file_size_limit_a_little_above_the_finished_size_lets_the_run_finish(fraction, fsize_files, tmp_path):
    """`ulimit -f` at 110 and 120 % of the finished file. Before: refused ("the next write needs up to 0.139 MB,
    the limit leaves 0.124 MB" at 120 %: twice the measured growth plus 64 KiB). Now, where the room is tight, the
    batch is compressed as HDF5 will store it (Store._reserve): the run completes, bit for bit."""
    sf, ref = fsize_files
    out = tmp_path / "f.h5"
    r = _run_limited(sf, out, int(fraction * ref.stat().st_size))
    assert r.returncode == 0, r.stderr[-2000:]
    assert_same(ref, out)


# ------------------------------------------------------------------------ a tiny stack (ulimit -s)
@pytest.mark.parametrize("kib", [256, 128])
def test_a_tiny_stack_limit_neither_segfaults_nor_changes_a_bit(kib, scene_file, reference, tmp_path):
    """`ulimit -s 256`: before, the tiled CPU kernel overflowed the main thread's stack, SIGSEGV (exit 139) with no
    message (a 16-cell run needs about 300 KiB; it passed at 384 KiB). Now the command runs on a thread with an
    8 MiB stack of its own (vibsand.cli.main.MIN_STACK): exit 0 and the file equals the unlimited run bit for bit
    (or, where no such thread can be made, one line naming the limit)."""
    out = tmp_path / "s.h5"
    r = subprocess.run(["bash", "-c", f'ulimit -s {kib} && exec "$0" -m vibsand run "$1" -o "$2" --no-progress',
                        sys.executable, str(scene_file), str(out)], capture_output=True, text=True, timeout=600)
    assert r.returncode in (0, 1, 2), (r.returncode, r.stderr[-2000:])   # -11 / 139: the SIGSEGV
    if r.returncode:
        assert "ulimit -s" in one_error_line(r.stderr)
        return
    assert r.stderr.strip() == "", r.stderr[-2000:]
    assert_same(reference, out)


# ------------------------------------------------------------------------ memory limits, Warp
def _run_as_limited(args, kib):
    import resource

    def pre():
        resource.setrlimit(resource.RLIMIT_AS, (kib * 1024, kib * 1024))

    return subprocess.run([sys.executable, "-m", "vibsand", *args], preexec_fn=pre, capture_output=True, text=True,
                          timeout=300)


LONG = text(name="long", periods=2000000, model__cells=16, parameters={"length": 10.0}, initial=None, record=None,
            numerics={"threads": 1}, verdict=None)


@pytest.mark.parametrize("kib", [200_000, 300_000, 600_000, 900_000])
def test_an_address_space_limit_ends_in_one_line_without_a_traceback(kib, tmp_path):
    """`ulimit -v` from too little for Warp to load to enough for Warp but not for 2e6 periods of observables:
    one `vibsand: error:` line naming the cause (Warp's start, the memory check naming ulimit -v, or, where the
    import of Warp itself runs out of memory, the command line's out-of-memory line naming the limit)."""
    sf = tmp_path / "long.toml"
    sf.write_text(LONG)
    r = _run_as_limited(["run", str(sf), "-o", str(tmp_path / "l.h5"), "--no-progress"], kib)
    assert r.returncode in (1, 2), r.stderr[-2000:]
    line = one_error_line(r.stderr)
    assert ("Warp could not be" in line and "ulimit -v" in line) or \
        (line.startswith("vibsand: error: out of memory (process limit ulimit -v = ") and kib == 200_000) or \
        (line.startswith("vibsand: error: periods = 2000000:") and "address-space limit (ulimit -v)" in line), line
    assert not (tmp_path / "l.h5").exists()


def test_the_memory_check_counts_the_address_space_limit(monkeypatch):
    import resource

    from vibsand.errors import InputError
    from vibsand.scan import runner

    sc = parse_scene(LONG)
    runner.check_memory(sc)                            # fits this machine's memory
    used = runner._proc_status_bytes("VmSize")
    real = resource.getrlimit

    def getrlimit(which):
        if which == resource.RLIMIT_AS:
            return (used + (200 << 20), resource.RLIM_INFINITY)
        return real(which)

    monkeypatch.setattr(resource, "getrlimit", getrlimit)
    with pytest.raises(InputError) as e:
        runner.check_memory(sc)
    assert e.value.field == "periods" and "ulimit -v" in str(e.value)


def test_a_memory_error_during_the_run_is_one_line(scene_file, tmp_path, monkeypatch, capsys):
    from vibsand.scan import batch

    def oom(*a, **kw):
        raise MemoryError("Unable to allocate 1.2 GiB for an array with shape (1000, 2000000, 11)")

    monkeypatch.setattr(batch, "compute_batch", oom)
    assert main(["run", str(scene_file), "-o", str(tmp_path / "m.h5"), "--no-progress"]) == 1
    line = one_error_line(capsys.readouterr().err)
    assert line.startswith("vibsand: error: out of memory: Unable to allocate") and "rerun to resume" in line


KERNEL_CHILD = textwrap.dedent(r'''
    import sys, tempfile
    import warp as wp
    wp.config.kernel_cache_dir = tempfile.mkdtemp()    # nothing cached: every kernel must be built
    import warp._src.build as b
    def fail(*a, **kw):
        raise Exception("CPU kernel build failed with error code 1")
    b.build_cpu = fail
    from vibsand.cli.main import main
    sys.exit(main(sys.argv[1:]))
''')


def test_a_kernel_that_fails_to_build_is_one_line(scene_file, tmp_path):
    r = subprocess.run([sys.executable, "-c", KERNEL_CHILD, "run", str(scene_file), "-o", str(tmp_path / "k.h5"),
                        "--no-progress"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 1, r.stderr[-3000:]
    line = one_error_line(r.stderr)
    assert "building or running the Warp kernels on cpu failed" in line and "build failed" in line, line
