"""`vibsand verify`: damaged bytes are found and named by member; --repair (or a resume) reruns those
members and restores the uninterrupted run's bits."""
import shutil

import h5py
import numpy as np
import pytest

from support import assert_same, scene_and_reference, text
from vibsand.cli.main import main

SCENE = text(name="verify", parameters__grid={"v0": [0.2, 0.5, 0.9, 1.5, 1.8, 2.2]})


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return scene_and_reference(tmp_path_factory.mktemp("verify"), SCENE, "v")


def _chunk_offset(path, name, member):
    """File offset and size of the chunk that holds `member`'s first row of dataset `name`."""
    with h5py.File(path, "r") as f:
        ds = f[name]
        info = ds.id.get_chunk_info_by_coord((member,) + (0,) * (ds.ndim - 1))
        return info.byte_offset, info.size


def _smash(path, offset, n=2048, byte=0xFF):
    with open(path, "r+b") as fh:
        fh.seek(offset)
        fh.write(bytes([byte]) * n)


def test_verify_passes_an_intact_file(files, capsys):
    _, ref = files
    assert main(["verify", str(ref)]) == 0
    out = capsys.readouterr().out
    assert "6 members, 6 done" in out and "every done member passes" in out


def test_verify_names_the_member_whose_chunk_was_overwritten_and_repair_restores_the_bits(files, tmp_path, capsys):
    """2 KB of 0xFF over member 3's observables: Fletcher-32 fails on read; verify names member 3 only;
    --repair reruns it and the file equals the uninterrupted run again."""
    _, ref = files
    out = tmp_path / "bad.h5"
    shutil.copy(ref, out)
    off, size = _chunk_offset(out, "obs", 3)
    _smash(out, off, min(2048, size))
    with h5py.File(out, "r") as f, pytest.raises(OSError):
        f["obs"][3]                                 # HDF5 itself now refuses the damaged chunk
    assert main(["verify", str(out)]) == 1
    text = capsys.readouterr().out
    assert "member 3: obs: does not read" in text and "1 failing" in text
    assert "member 2" not in text and "member 4" not in text
    assert main(["verify", str(out), "--repair", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "1 member(s) failed their check and run again: 3" in text and "1 run now" in text
    assert_same(ref, out)
    with h5py.File(out, "r") as f:
        assert f.attrs["complete"] == 1


def test_verify_sees_a_changed_byte_in_an_unfiltered_array_by_its_digest(files, tmp_path, capsys):
    """members/steps is contiguous (no filter): one flipped value there is found by member 4's digest."""
    _, ref = files
    out = tmp_path / "flip.h5"
    shutil.copy(ref, out)
    with h5py.File(out, "r") as f:
        off = f["members/steps"].id.get_offset() + 4 * 8
    with open(out, "r+b") as fh:
        fh.seek(off)
        b = fh.read(1)
        fh.seek(off)
        fh.write(bytes([b[0] ^ 1]))
    assert main(["verify", str(out)]) == 1
    assert "member 4: members/digest: the member's data differs from its digest" in capsys.readouterr().out
    assert main(["verify", str(out), "--repair", "--no-progress"]) == 0
    capsys.readouterr()
    assert_same(ref, out)


def test_a_resume_reruns_a_damaged_member_of_a_partly_written_file(files, tmp_path, capsys):
    """The issue's case: 0xFF over a done member of an unfinished file, then resume. Before checksums the
    resume reported complete with obs[1] unreadable; now it reruns member 1 and equals the reference."""
    sf, ref = files
    out = tmp_path / "part.h5"
    assert main(["run", str(sf), "-o", str(out), "--no-progress", "--max-batches", "2"]) == 0
    off, size = _chunk_offset(out, "obs", 1)
    _smash(out, off, min(2048, size))
    assert main(["run", str(sf), "-o", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "1 member(s) failed their check and run again: 1" in text and "complete" in text
    assert_same(ref, out)


def test_verify_refuses_a_file_that_is_not_a_vibsand_output(tmp_path, capsys):
    p = tmp_path / "x.h5"
    with h5py.File(p, "w") as f:
        f["x"] = np.arange(3)
    assert main(["verify", str(p)]) == 2
    assert "is not a vibsand output" in capsys.readouterr().err
    assert main(["verify", str(tmp_path / "missing.h5")]) == 2


def test_verify_refuses_a_file_that_a_run_is_writing(files, tmp_path, capsys):
    from vibsand.io.outpath import OutputLock

    _, ref = files
    out = tmp_path / "live.h5"
    shutil.copy(ref, out)
    with OutputLock(out):
        assert main(["verify", str(out)]) == 2
        assert "is being written by a vibsand run" in capsys.readouterr().err
    assert main(["verify", str(out)]) == 0
