"""`vibsand verify`: damaged bytes are found and named by member; --repair (or a resume) reruns those
members and restores the uninterrupted run's bits."""
import shutil
import textwrap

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


# ------------------------------------------------------------------ damage outside the members' rows
def _xor(path, offset, n=8):
    with open(path, "r+b") as fh:
        fh.seek(offset)
        b = fh.read(n)
        fh.seek(offset)
        fh.write(bytes(x ^ 0x5A for x in b))


def _attr_offsets(path, text: bytes) -> list:
    """Every offset of `text` in the file (an attribute rewritten at the end of the run leaves its old bytes)."""
    data = open(path, "rb").read()
    out, i = [], data.find(text)
    while i >= 0:
        out.append(i)
        i = data.find(text, i + 1)
    assert out, text
    return out


@pytest.mark.parametrize("where", ["x", "x_face", "periods", "snapshots/period", "period", "scene_text",
                                   "units of x", "member header"])
def test_damage_outside_the_members_is_found_and_repair_keeps_every_member(where, files, tmp_path, capsys,
                                                                          monkeypatch):
    """Before: flipped bytes in the coordinates /x, /periods, /snapshots/period, in a dimension scale's
    attributes or in the /member object header all passed `vibsand verify` ("every done member passes"),
    and --repair left them damaged. Now verify names the layout (exit 1) and --repair rebuilds the file from
    its scene, keeps every sound member without recomputing it, and every dataset equals the reference. The
    scene text itself damaged: before, the file could not be rebuilt (exit 1 or 2); now its rescue block
    (vibsand.io.rescue) holds the scene, and it is rebuilt like the others."""
    import vibsand.scan.batch

    _, ref = files
    out = tmp_path / "d.h5"
    shutil.copy(ref, out)
    with h5py.File(out, "r") as f:
        if where == "scene_text":
            offs = _attr_offsets(out, b"[parameters.grid]")
        elif where == "units of x":
            name = f["x"].attrs["long_name"]
            offs = _attr_offsets(out, name.encode() if isinstance(name, str) else name)
        elif where == "member header":
            offs = [f.userblock_size + h5py.h5o.get_info(f["member"].id).addr + 40]   # addresses: past the block
        else:
            offs = [f[where].id.get_offset() + 8]
    for off in offs:
        _xor(out, off)
    assert main(["verify", str(out)]) == 1
    text = capsys.readouterr().out
    assert "layout" in text or "cannot be read" in text, text
    monkeypatch.setattr(vibsand.scan.batch, "compute_batch", lambda *a, **k: pytest.fail("a member was recomputed"))
    assert main(["verify", str(out), "--repair", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "rebuilt" in text and "6 done member(s) kept as they were" in text and "every done member passes" in text
    assert_same(ref, out)
    assert not list(tmp_path.glob(".*"))


# ------------------------------------------------------------------ a file whose HDF5 metadata does not parse
def _superblock(path) -> int:
    with h5py.File(path, "r") as f:
        return f.userblock_size


def test_a_partly_written_file_whose_superblock_is_damaged_is_rebuilt_from_its_rescue_block_and_journal(
        files, tmp_path, capsys, monkeypatch):
    """64 bytes of the superblock flipped in a partly written file: HDF5 no longer opens it. Before: verify
    exit 2 ("is not a readable HDF5 file") and --repair said to rerun `vibsand run` (whose resume would need
    --overwrite without a readable scene). Now --repair rebuilds it from the scene in its rescue block, takes the
    journalled members from the journal without computing them, runs only the others, and the file equals the
    uninterrupted run."""
    import vibsand.scan.batch as bt
    from vibsand.io.journal import journal_path

    sf, ref = files
    out = tmp_path / "part.h5"
    assert main(["run", str(sf), "-o", str(out), "--no-progress", "--max-batches", "2"]) == 0
    with h5py.File(out, "r") as f:
        journalled = int(f["members/done"][...].sum())
    assert 0 < journalled < 6 and journal_path(out).is_dir()
    _xor(out, _superblock(out), 64)
    with pytest.raises(OSError):
        h5py.File(out, "r")
    capsys.readouterr()
    assert main(["verify", str(out)]) == 1
    assert "does not open" in capsys.readouterr().out
    computed = []
    orig = bt.compute_batch
    monkeypatch.setattr(bt, "compute_batch", lambda sc, idx, *a, **k: computed.extend(map(int, idx)) or
                        orig(sc, idx, *a, **k))
    assert main(["verify", str(out), "--repair", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert f"{journalled} member(s) from its journal, the other {6 - journalled} to run again" in text, text
    assert len(computed) == 6 - journalled and len(set(computed)) == len(computed)
    assert_same(ref, out)
    assert not journal_path(out).exists() and not list(tmp_path.glob(".*"))


def test_a_damaged_rescue_block_is_found_and_written_again_to_the_original_bytes(files, tmp_path, capsys):
    """The rescue block itself damaged (its first line, or its compressed scene): verify names it (exit 1) and
    --repair writes it again in place from the file's sound attributes: the whole file equals the original
    byte for byte, nothing recomputed."""
    from support import sha

    _, ref = files
    for off in (0, 200):
        out = tmp_path / f"r{off}.h5"
        shutil.copy(ref, out)
        _xor(out, off, 64)
        assert main(["verify", str(out)]) == 1
        assert "rescue block:" in capsys.readouterr().out
        assert main(["verify", str(out), "--repair", "--no-progress"]) == 0
        assert "wrote the rescue block of" in capsys.readouterr().out
        assert sha(out) == sha(ref)


# ---------------------------------------------------------------------------- the corruption campaign
# 64 bytes XOR 0xFF at N offsets spread evenly over a finished file (superblock, object headers, B-trees,
# heaps, chunks, free space). For each: `vibsand verify` must exit non-zero, or the file must read back
# equal to the original (every dataset); then `vibsand verify --repair` must give a file whose every dataset
# equals the original. A child process does the offsets (HDF5 may crash on damaged metadata: the parent
# records that offset and goes on in a fresh child).
CAMPAIGN = textwrap.dedent(r'''
    import contextlib, io, json, shutil, sys
    from vibsand.cli.main import main
    from vibsand.io.store import differing_datasets

    ref, work, offsets = sys.argv[1], sys.argv[2], [int(x) for x in sys.argv[3].split(",")]

    def cli(*argv):
        o, e = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(o), contextlib.redirect_stderr(e):
            try:
                rc = main(list(argv))
            except SystemExit as x:
                rc = x.code
            except Exception as x:          # a traceback: the test fails on it
                rc = "traceback: " + type(x).__name__ + ": " + str(x)[:200]
        return rc, o.getvalue() + e.getvalue()

    def same():
        try:
            return differing_datasets(ref, work) == []
        except Exception:
            return False

    for off in offsets:
        print(json.dumps({"offset": off, "started": True}), flush=True)
        shutil.copy(ref, work)
        with open(work, "r+b") as fh:
            fh.seek(off)
            b = fh.read(64)
            fh.seek(off)
            fh.write(bytes(x ^ 0xFF for x in b))
        rc, text = cli("verify", work)
        intact = same()
        rc2, text2 = cli("verify", work, "--repair", "--no-progress")
        print(json.dumps({"offset": off, "verify": rc, "intact": intact, "repair": rc2, "repaired": same(),
                          "line": (text.strip().splitlines() or [""])[-1][:160],
                          "repair_line": (text2.strip().splitlines() or [""])[-1][:160]}), flush=True)
''')


def campaign(ref, work, offsets, hang_s: float = 180.0) -> list:
    """One row per offset: {offset, verify, intact, repair, repaired, line, repair_line}; verify is "crash RC" where
    the child died at that offset, "hang" where it made no progress for `hang_s` seconds (it is killed)."""
    import json
    import selectors
    import subprocess
    import sys
    import time

    rows, todo = [], list(offsets)
    while todo:
        p = subprocess.Popen([sys.executable, "-c", CAMPAIGN, str(ref), str(work), ",".join(map(str, todo))],
                             stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        sel = selectors.DefaultSelector()
        sel.register(p.stdout, selectors.EVENT_READ)
        started, last, hung = None, time.time(), False
        while True:
            if not sel.select(timeout=1.0):
                if time.time() - last > hang_s:
                    p.kill()
                    hung = True
                    break
                continue
            line = p.stdout.readline()
            if not line:
                break
            last = time.time()
            r = json.loads(line)
            if r.get("started"):
                started = r["offset"]
            else:
                rows.append(r)
                started = None
        rc = p.wait()
        if started is not None:   # the child died, or hung, at the offset it had started
            rows.append({"offset": started, "verify": "hang" if hung else f"crash {rc}", "intact": False,
                         "repair": None, "repaired": False, "line": "", "repair_line": ""})
        finished = {r["offset"] for r in rows}
        todo = [o for o in todo if o not in finished]
    return rows


def _metadata_offsets(path) -> list:
    """File offsets of the rescue block, the superblock (right after the user block) and the root group's object
    header: where damage leaves a file HDF5 no longer opens (the campaign covers them whatever its spacing)."""
    with h5py.File(path, "r") as f:
        ub = f.userblock_size
        return [0, ub, ub + h5py.h5o.get_info(f.id).addr]


@pytest.mark.heavy
def test_the_corruption_campaign_accepts_no_changed_data_and_repairs_every_case(files, tmp_path):
    """Before: of 200 offsets, 5 (the superblock, the root group's metadata) left a file HDF5 does not open;
    `verify --repair` said "is not a readable HDF5 file" (exit 2) and left it so. Now every offset ends in
    a file whose every dataset equals the original's, the unopenable ones rebuilt from the rescue block's scene."""
    import os

    _, ref = files
    n = int(os.environ.get("VIBSAND_CORRUPTION_OFFSETS", "24"))
    size = ref.stat().st_size
    offsets = sorted({int(x) for x in np.linspace(0, size - 64, n)} | set(_metadata_offsets(ref)))
    rows = campaign(ref, tmp_path / "c.h5", offsets)
    silent = [r for r in rows if r["verify"] == 0 and not r["intact"]]
    tracebacks = [r for r in rows if "traceback" in str(r["verify"]) or "traceback" in str(r["repair"])]
    crashes = [r for r in rows if "crash" in str(r["verify"])]
    hangs = [r["offset"] for r in rows if r["verify"] == "hang"]
    unrepaired = [r for r in rows if not r["repaired"]]
    kinds = {}
    for r in rows:
        k = "accepted, intact" if r["verify"] == 0 else f"verify exit {r['verify']}"
        kinds[k] = kinds.get(k, 0) + 1
    unopened = sum("does not open" in r["line"] for r in rows)
    print(f"{len(rows)} offsets over {size} bytes: {kinds}; {unopened} did not open; repaired "
          f"{len(rows) - len(unrepaired)}; hangs at offsets {hangs}")
    for r in unrepaired:
        print("not repaired:", r)
    assert silent == [] and tracebacks == [] and crashes == []
    # every case back to the original, the file HDF5 no longer opens included (vibsand.io.rescue); a damaged global
    # heap that made HDF5 loop for ever (H5HG__cache_heap_deserialize, HDF5 2.0.0) would show here as a hang
    assert unrepaired == [], unrepaired
    assert all(r["repair"] == 0 for r in rows if r["verify"] != 0), [r for r in rows if r["repair"] != 0]


def test_metadata_on_which_hdf5_loops_is_damage_that_verify_names_and_repair_rebuilds(tmp_path):
    """tests/data/heap_loop.h5: a finished run file of this module's scene with 64 bytes flipped at offset 4989 (the
    corruption campaign's damage), on which HDF5 loops for ever reading the root group's first attribute. Before:
    `vibsand verify` never returned (the campaign's one hang). Now: exit 1 within the deadline, one line; --repair
    rebuilds it from its rescue block equal to a fresh run of its scene."""
    import subprocess
    import sys
    from pathlib import Path

    from vibsand.io.rescue import read as read_rescue
    from vibsand.io.store import differing_datasets
    from vibsand.scan.runner import run_scene
    from vibsand.scan.scene import parse_scene

    data = Path(__file__).parent / "data" / "heap_loop.h5"
    work = tmp_path / "w.h5"
    shutil.copy(data, work)
    child = ("import sys; import vibsand.io.verify as vv; vv.LAYOUT_TIMEOUT_S = 5; from vibsand.cli.main import main; "
             "raise SystemExit(main(sys.argv[1:]))")

    def bounded(argv, limit=150.0):   # a loop inside HDF5 holds the GIL: only another process can fail the test
        try:
            res = subprocess.run([sys.executable, "-c", child, *argv], capture_output=True, text=True, timeout=limit)
        except subprocess.TimeoutExpired:
            pytest.fail(f"vibsand {' '.join(argv)} did not return within {limit} s")
        assert "Traceback" not in res.stderr, res.stderr[-2000:]
        return res.returncode, res.stdout

    rc, out = bounded(["verify", str(work)])
    assert rc == 1 and out.strip().splitlines() == [f"{work}: does not open (its metadata does not read within 5 s: "
                                                    "HDF5 loops on it); its rescue block holds its scene: --repair "
                                                    "rebuilds it from that scene (no journal: its members run "
                                                    "again)"], out
    rc, out = bounded(["verify", str(work), "--repair", "--no-progress"])
    assert rc == 0 and out.strip().splitlines()[-1].endswith("every done member passes"), out
    state, info = read_rescue(data)
    assert state == "ok"
    run_scene(parse_scene(info["scene_text"], name=info["scene_name"], origin=info["scene_origin"]),
              tmp_path / "ref.h5", progress=False)
    assert differing_datasets(tmp_path / "ref.h5", work) == []
