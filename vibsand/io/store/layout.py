"""What a vibsand file is: its formats (a run's output, the files of states of `vibsand shoot` and
`vibsand continue`), the objects each must hold, and the small encodings every part of the store shares
(fixed-width strings, the compression filters, the effects' bit mask). docs/hdf5.md describes the layout.
"""
from __future__ import annotations

from vibsand.errors import InputError
from vibsand.io.digest import DIGEST
from vibsand.vocabulary import EFFECT_NAMES

__all__ = ["FORMAT", "FORMAT_VERSION", "STATES_FORMAT", "BRANCH_FORMAT", "FOLD_FORMAT", "STATE_FORMATS", "STR",
           "GZIP", "file_format", "missing_objects", "require_complete", "effect_mask", "mask_effects", "dec"]

FORMAT = "vibsand-scan"
FORMAT_VERSION = 3  # 2: members/round; a [refine] scene's member axis grows. 3: members/digest, Fletcher-32
#: the dtype of the per-member strings (geometry, boundary, ...)
STR = "S16"
#: the filters of every chunked dataset: shuffle, gzip level 4, Fletcher-32
GZIP = dict(compression="gzip", compression_opts=4, shuffle=True, fletcher32=True)

#: the other vibsand files with the member layout: `vibsand shoot` and `vibsand continue` (vibsand.io.orbit_io)
STATES_FORMAT = "vibsand-states"
BRANCH_FORMAT = "vibsand-branch"
FOLD_FORMAT = "vibsand-fold"
#: every format whose members a state can be loaded from (vibsand.io.states)
STATE_FORMATS = (FORMAT, STATES_FORMAT, BRANCH_FORMAT, FOLD_FORMAT)


def file_format(f) -> str:
    """The ``format`` attribute of an open file ("" where it has none)."""
    return dec(f.attrs.get("format", ""))


#: what every file of states holds (docs/hdf5.md); the run output adds _SCAN_REQUIRED, the others /final
_REQUIRED = ("members", "members/params", "members/done", "members/verdict", "members/status", "members/cells",
             "members/effects", "members/geometry", "members/boundary", "members/drive", "members/precision",
             "members/seed")
_SCAN_REQUIRED = ("members/steps", "members/point", "members/repeat", "members/group", "obs", "periods")
_FINAL_REQUIRED = ("final/h", "final/v", "final/t")


def missing_objects(f) -> list:
    """The paths (``/members/params``, ``@n_members`` for a root attribute) that a vibsand file of f's format
    must hold and f lacks; [] for a complete file or a format this does not know."""
    fmt = file_format(f)
    if fmt not in STATE_FORMATS:
        return []
    need = list(_REQUIRED)
    if fmt == FORMAT:
        need += _SCAN_REQUIRED
        if int(f.attrs.get("format_version", 0)) >= 3:
            need.append(DIGEST)
        if "final" in f:
            need += _FINAL_REQUIRED
    else:
        need += _FINAL_REQUIRED
    out = [f"@{a}" for a in ("n_members",) if a not in f.attrs]
    for name in need:
        try:
            ok = name in f
        except Exception:  # noqa: BLE001 - a damaged link reads as missing
            ok = False
        if not ok:
            out.append("/" + name)
    return out


def require_complete(f, field: str, path) -> None:
    """InputError naming what is missing unless `f` holds everything its format needs."""
    miss = missing_objects(f)
    if miss:
        raise InputError(field, str(path), "is not a complete vibsand file: missing " + ", ".join(miss[:6])
                         + (f" and {len(miss) - 6} more" if len(miss) > 6 else ""))


def effect_mask(effects) -> int:
    """The effect names as the store's bit mask (bit k: EFFECT_NAMES[k])."""
    return int(sum(1 << k for k, n in enumerate(EFFECT_NAMES) if n in effects))


def mask_effects(mask: int) -> tuple:
    """The effect names of a bit mask (the inverse of :func:`effect_mask`)."""
    return tuple(n for k, n in enumerate(EFFECT_NAMES) if int(mask) >> k & 1)


def dec(x):
    """A stored string (bytes or str) as str."""
    return x.decode() if isinstance(x, bytes) else str(x)
