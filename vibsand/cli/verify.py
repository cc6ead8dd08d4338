"""`vibsand verify FILE [--repair]`: read every member of a run's file and list the ones that fail.

Exit 0: every member marked done reads and matches its digest. Exit 1: some fail (one line each);
with ``--repair`` they are marked not done and run again (a resume of the file's own scene on its
own device), and the file is checked once more. Exit 2: FILE is not a vibsand file.
"""
from __future__ import annotations

import os
from pathlib import Path

from vibsand.cli.libs import io_verify, journal, outpath, rescue, runner, scene_mod, store
from vibsand.errors import InputError

__all__ = ["register"]


def register(sub) -> None:
    """Add the `verify` command's parser to the subparsers `sub`."""
    p = sub.add_parser(
        "verify",
        help="check every member of a run's HDF5 file (checksums, digests); --repair reruns the failures",
        description="Read every member's data in a vibsand file, check the Fletcher-32 checksums and the "
                    "per-member digests, and list the members that fail. With --repair, mark them not done and "
                    "run them again (the file's own scene, on its own device).",
    )
    p.add_argument("file", help="a vibsand output file (from `vibsand run`)")
    p.add_argument("--repair", action="store_true", help="rerun the members that fail (the file stays where it is)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar while repairing")
    p.set_defaults(func=_cmd)


def _report(path) -> tuple:
    """(lines, n_failed, scene info or None) of a check of `path`; InputError if it is not a vibsand file.

    info: the scene to rebuild from ({scene_text, scene_name, scene_origin, device}, the rescue block's where it
    checks out, else the file's attributes) and what failed: file_wide (the layout, the flags or the rescue
    block), unopened (HDF5 does not open the file: its scene comes from the rescue block), rescue_only (only the
    rescue block failed: it is written again in place)."""
    import h5py

    if os.path.lexists(path) and not os.path.islink(path):
        outpath.check_input(path, "file")   # a FIFO or a device: refused in the words of an input
    st = outpath.check_kind(path, overwrite=False, field="file")
    if st is None:
        raise InputError("file", str(path), "does not exist")
    pid = outpath.held_by(path)
    if pid is not None:
        raise InputError("file", str(path), "is being written by a vibsand run" + (f" (pid {pid})" if pid else "")
                         + ": verify it when the run has ended")
    try:
        f = h5py.File(path, "r")
        if io_verify.metadata_hangs(f):   # HDF5 would loop for ever on its first attribute: a file not opening
            f.close()
            raise OSError(f"its metadata does not read within {io_verify.LAYOUT_TIMEOUT_S} s: HDF5 loops on it")
    except (OSError, ValueError) as e:
        state, rescued = rescue.read(path)
        if state == "ok":   # the metadata no longer parses, the scene survives in the rescue block
            jp = journal.journal_path(path)
            return [f"{path}: does not open ({store.reason(e)}); its rescue block holds its scene: --repair "
                    "rebuilds it " + (f"from that scene and its journal {jp}" if jp.is_dir() else
                                      "from that scene (no journal: its members run again)")], -1, \
                dict(rescued, file_wide=True, unopened=True)
        if not journal.journal_path(path).is_dir():
            raise InputError("file", str(path), f"is not a readable HDF5 file ({store.reason(e)})") from None
        return [f"{path}: does not open ({store.reason(e)}); its journal {journal.journal_path(path)} holds the "
                "finished batches"], -1, None
    info, layout, rescued = None, False, None
    try:
        with f:
            if store.file_format(f) != store.FORMAT:
                state, rescued = rescue.read(path)
                if state != "ok":
                    raise InputError("file", str(path), "is not a vibsand output")
                return [f"{path}: its format attribute is damaged; its rescue block holds its scene"], -1, \
                    dict(rescued, file_wide=True)
            sf = store.ScanFile(f)
            info = {"scene_text": sf.scene_text, "scene_name": sf.scene_name, "scene_origin": sf.scene_origin,
                    "device": sf.device}
            _, rescued = io_verify.check_rescue(path, f, compare=False)
            if rescued is not None:   # checksummed: trusted over attributes that may be the damaged part
                info = dict(rescued)
            miss = store.missing_objects(f)
            if miss:   # --repair rebuilds the file from its scene text
                info["file_wide"] = True
                return [f"{path}: not a complete vibsand file: missing {', '.join(miss)}"], -1, info
            m, done, fails, has = io_verify.check_file(f, layout=True)
            if not fails:   # the attributes are sound: the rescue block must agree with them
                fails = io_verify.check_rescue(path, f)[0]
            layout = store.LAYOUT in f.attrs
    except InputError:
        raise
    except (OSError, RuntimeError, KeyError, ValueError, TypeError, UnicodeError, AttributeError) as e:
        # damaged metadata that HDF5 itself cannot read: a file-wide failure (exit 1), never a traceback
        if info is None and rescued is None:
            state, got = rescue.read(path)
            rescued = got if state == "ok" else None
        if rescued is not None:
            info = dict(rescued)
        if info is not None:
            info["file_wide"] = True
        return [f"{path}: cannot be read ({store.reason(e)})"], -1, info
    what = ("Fletcher-32 checksums, per-member digests" + (" and the layout digest" if layout else
                                                            " (a file without a layout digest)")) if has else \
        "readability only (a file without per-member digests)"
    lines = [f"{path}: {m} members, {done} done; checked: {what}; "
             + (f"{len({x[0] for x in fails})} failing" if fails else "every done member passes")]
    lines += ["  " + x.line() for x in fails]
    info["file_wide"] = any(x[0] is None for x in fails)
    info["rescue_only"] = bool(fails) and all(x[1] == io_verify.RESCUE for x in fails)
    return lines, len(fails), info


def _rewrite_rescue(path, info) -> None:
    """Write the rescue block of `path` again, in place, from the file's own sound attributes (`info`)."""
    import h5py

    with outpath.OutputLock(path, field="file"):
        with h5py.File(path, "r") as f:
            ub = int(f.userblock_size)
        block = rescue.record(info["scene_text"], info["scene_name"], info["scene_origin"], info["device"])
        rescue.rewrite(path, block, ub)
    print(f"wrote the rescue block of {path} again from the file's scene text and device")


def _cmd(args) -> int:
    """`vibsand verify`: the check of the file printed; with --repair the failing members run again."""
    path = Path(args.file)
    lines, n_bad, info = _report(path)
    for line in lines:
        print(line)
    if not args.repair or n_bad == 0:
        return 0 if n_bad == 0 else 1
    if info is None and journal.journal_path(path).is_dir():
        raise InputError("file", str(path), "does not open: rerun its `vibsand run` command, which rebuilds it from "
                         f"its journal {journal.journal_path(path)}")
    if info is None:
        raise InputError("file", str(path), "its scene text does not read, so it cannot be rebuilt in place: rerun "
                         "its `vibsand run` with --overwrite")
    if info.get("rescue_only"):
        _rewrite_rescue(path, info)
        return _again(path)
    scene = scene_mod.parse_scene(str(info["scene_text"]), name=str(info["scene_name"]),
                                  origin=str(info["scene_origin"]))
    if not info.get("file_wide") and scene.refine is None:   # rows a rerun would not rewrite: rebuild them too
        import h5py

        try:
            with h5py.File(path, "r") as f:
                info["file_wide"] = bool(store.scene_rows_differ(f, scene))
        except (OSError, RuntimeError, ValueError, KeyError):
            info["file_wide"] = True
    if info.get("file_wide"):   # the layout, the flags or the scene's rows failed: rebuild from the scene
        with outpath.OutputLock(path, field="file"):
            kept, dropped = store.rebuild_keeping_members(path, scene, str(info["device"]),
                                                          command=f"vibsand verify --repair {path}",
                                                          read_old=not info.get("unopened"))
        if info.get("unopened"):
            n_j = min(scene.size, journal.Journal(path, scene.text, str(info["device"])).members())
            print(f"rebuilt {path} from the scene in its rescue block (its HDF5 metadata does not parse): "
                  f"{n_j} member(s) from its journal, the other {scene.size - n_j} to run again")
        else:
            print(f"rebuilt {path} from its scene: {kept} done member(s) kept as they were"
                  + (f", {dropped} to run again" if dropped else ""))
    summary = runner.run_scene(scene, path, device=str(info["device"]), progress=not args.no_progress,
                               command=f"vibsand verify --repair {path}")
    for line in summary.lines():
        print(line)
    return _again(path)


def _again(path) -> int:
    """Check `path` once more after a repair and print the result: 0 where it passes, else 1."""
    lines, n_bad, _ = _report(path)
    for line in lines:
        print(line)
    return 0 if n_bad == 0 else 1
