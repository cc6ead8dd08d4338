"""The journal: every committed batch in its own immutable file before the HDF5 file sees it, so that a
finished member survives an HDF5 file that dies inside a write (EFBIG, ENOSPC, EIO, a crash in a flush).

Each case ends with a resume whose file equals the uninterrupted run bit for bit.
"""
import errno
import os
import resource
import signal
import subprocess
import sys
import textwrap

import h5py
import pytest
from support import FROZEN_LAST, assert_same, one_error_line, run_text, scene, scene_and_reference

from vibsand.cli.main import main
from vibsand.io.journal import Journal, journal_path
from vibsand.scan.scene import parse_scene, scene_text

# every batch's snapshots and samples of 100 periods: a journal entry of some size
JOURNAL = scene(name="journal", periods=200, parameters__table=FROZEN_LAST, seeds={"repeats": 2},
                record__snapshot_every=1, numerics__periods_per_launch=100, verdict__last=20)
SCENE = scene_text(JOURNAL)
N = 8


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return scene_and_reference(tmp_path_factory.mktemp("journal"), SCENE, "j")


def resume(sf, out):
    return run_text(SCENE, out, origin=sf)


def test_the_journal_holds_each_committed_batch_and_is_removed_when_the_file_is_complete(files, tmp_path):
    sf, ref = files
    out = tmp_path / "o.h5"
    assert main(["run", str(sf), "-o", str(out), "--no-progress", "--max-batches", "2"]) == 0
    j = Journal(out, SCENE, "cpu")
    assert [(a, b) for a, b, _ in j.entries()] == [(0, 2), (2, 4)]
    idx, res = j.load(parse_scene(SCENE, name="journal", origin=str(sf)), j.entries()[1][2])
    with h5py.File(ref, "r") as f:          # the journal holds the reference's bits
        assert idx.tolist() == [2, 3]
        assert res.obs.tobytes() == f["obs"][2:4].tobytes()
        assert res.verdict.tobytes() == f["members/verdict"][2:4].tobytes()
    s = resume(sf, out)
    assert s.complete and not journal_path(out).exists()
    assert_same(ref, out)


def test_an_output_that_no_longer_opens_is_rebuilt_from_its_journal(files, tmp_path, capsys):
    sf, ref = files
    out = tmp_path / "o.h5"
    assert main(["run", str(sf), "-o", str(out), "--no-progress", "--max-batches", "3"]) == 0
    data = out.read_bytes()
    out.write_bytes(data[: len(data) // 2])          # as HDF5 leaves a file that died inside a flush
    with pytest.raises(OSError):
        h5py.File(out, "r")
    capsys.readouterr()
    assert main(["run", str(sf), "-o", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert f"rebuilt {out} from its journal" in text and "6 member(s) taken from the journal" in text
    assert "2 run now" in text                        # only the members no batch file held were computed
    assert_same(ref, out)


def test_a_journal_batch_of_another_scene_is_ignored_and_removed(files, tmp_path):
    sf, ref = files
    out = tmp_path / "o.h5"
    other = scene_text(scene(JOURNAL, parameters__table__v0=[0.3, 0.9, 1.5, 1.5]))
    osf = tmp_path / "other.toml"
    osf.write_text(other)
    assert main(["run", str(osf), "-o", str(out), "--no-progress", "--max-batches", "1"]) == 0
    os.unlink(out)                                    # the other scene's journal stays behind
    assert len(Journal(out, other, "cpu").entries()) == 1
    s = resume(sf, out)
    assert s.complete and s.n_run == N and not s.notes
    assert_same(ref, out)


def test_a_full_disk_while_writing_the_journal_is_one_line_and_resumes(files, tmp_path, monkeypatch, capsys):
    sf, ref = files
    out = tmp_path / "o.h5"
    import vibsand.io.journal as jm

    calls = {"n": 0}
    real = jm.os.fsync

    def fsync(fd):
        calls["n"] += 1
        if calls["n"] == 3:                          # the third batch's journal file
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd)

    monkeypatch.setattr(jm, "_fsync_fd", fsync)
    assert main(["run", str(sf), "-o", str(out), "--no-progress"]) == 1
    line = one_error_line(capsys.readouterr().err)
    assert "writing the journal" in line and "No space left on device" in line and "rerun to resume" in line
    assert not [p for p in journal_path(out).iterdir() if p.name.startswith(".tmp-")]   # no half batch file
    with h5py.File(out, "r") as f:
        assert f["members/done"][...].tolist() == [1, 1, 1, 1, 0, 0, 0, 0]
    monkeypatch.undo()
    assert main(["run", str(sf), "-o", str(out), "--no-progress"]) == 0
    assert_same(ref, out)


# An HDF5 file that meets EFBIG inside a flush: the store's size check is switched off in the child, so the
# write reaches HDF5 and fails there (as a disk that another program fills, or an EIO, would).
CHILD = textwrap.dedent('''
    import sys
    import vibsand.io.store.runfile as st   # the Store's own size check
    st._fsize_room = lambda path: None
    from vibsand.cli.main import main
    sys.exit(main())
''')


@pytest.mark.parametrize("fraction", [0.45, 0.8])
def test_efbig_inside_an_hdf5_flush_loses_no_finished_member(fraction, files, tmp_path):
    sf, ref = files
    out = tmp_path / "o.h5"
    limit = int(fraction * ref.stat().st_size)

    def pre():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    r = subprocess.run([sys.executable, "-c", CHILD, "run", str(sf), "-o", str(out), "--no-progress"],
                       preexec_fn=pre, capture_output=True, text=True, timeout=300,
                       env=dict(os.environ, HDF5_USE_FILE_LOCKING="FALSE"))
    assert r.returncode == 1, r.stderr[-2000:]
    line = one_error_line(r.stderr)
    assert "File too large" in line and "rerun to resume" in line
    n_journal = sum(b - a for a, b, _ in Journal(out, SCENE, "cpu").entries())
    assert 0 < n_journal < N
    s = resume(sf, out)
    assert s.complete and s.n_run == N - n_journal     # every member the journal held was kept
    assert_same(ref, out)


NOSPACE_CHILD = textwrap.dedent('''
    import os, sys
    import vibsand.io.journal as jn
    import vibsand.io.store.runfile as st
    st._free_bytes = lambda path: None     # no free-space check: ENOSPC reaches HDF5
    k = int(sys.argv.pop(1))
    n = {"w": 0}
    orig = jn.Journal.write
    def write(self, *a, **kw):             # another program fills the disk right after batch k's journal file
        r = orig(self, *a, **kw)
        n["w"] += 1
        if n["w"] == k:
            fd = os.open(os.path.join(os.path.dirname(str(self.dir)), "filler"), os.O_WRONLY | os.O_CREAT)
            try:
                while os.write(fd, b"x" * 512):
                    pass
            except OSError:
                pass
            os.close(fd)
        return r
    jn.Journal.write = write
    from vibsand.cli.main import main
    sys.exit(main())
''')


@pytest.mark.parametrize("k", [1, 3])
def test_a_disk_filled_by_another_program_inside_an_hdf5_write_loses_no_finished_member(k, files, tmp_path):
    """A tmpfs (root only) that another program fills right after batch k's journal file: HDF5 meets ENOSPC
    in that batch's write or flush. The run ends with one line, exit 1; once there is space again, the
    resume keeps every member the journal held and equals the uninterrupted run."""
    import shutil as sh

    if os.geteuid() != 0 or not sh.which("mount"):
        pytest.skip("needs root and mount(8) for a size-limited tmpfs")
    sf, ref = files
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=8m", "tmpfs", str(mnt)], capture_output=True)
    if r.returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        out = mnt / "o.h5"
        r = subprocess.run([sys.executable, "-c", NOSPACE_CHILD, str(k), "run", str(sf), "-o", str(out),
                            "--no-progress"], capture_output=True, text=True, timeout=300,
                           env=dict(os.environ, HDF5_USE_FILE_LOCKING="FALSE"))
        assert r.returncode == 1, r.stderr[-2000:]
        line = one_error_line(r.stderr)
        assert f"writing {out} failed: No space left on device" in line and "rerun to resume" in line
        n_journal = sum(b - a for a, b, _ in Journal(out, SCENE, "cpu").entries())
        assert n_journal == 2 * k
        os.unlink(mnt / "filler")
        s = resume(sf, out)
        assert s.complete and s.n_run == N - n_journal
        assert_same(ref, out)
        print(f"filled after batch {k}: {n_journal} members in the journal; {line}; resume notes {s.notes}")
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)
