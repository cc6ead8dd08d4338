"""What many test files share: scene texts made from one small base scene, the scene-and-reference setup of
the store, journal and fault tests, the checks of a file's bits and of a failed command's stderr, and
whether CUDA is there.

conftest.py makes fixtures of them; a test file imports this module for what it needs at import time
(its scene texts)."""
from __future__ import annotations

import copy
import hashlib
from pathlib import Path

from vibsand.errors import error_line
from vibsand.io.store import differing_datasets
from vibsand.scan.runner import run_scene
from vibsand.scan.scene import parse_scene, scene_text
from vibsand.sim.params import RADIAL_OSCILLON

HD = ["height_diffusion", "saturation", "advection"]

#: A small scan: 32 cells, the delta drive, saturation and advection, snapshots every 2 periods, two members
#: a batch; seconds of CPU in all. Each test file changes what it tests (see :func:`scene`).
BASE = {
    "name": "scene", "periods": 12,
    "model": {"cells": 32, "effects": ["saturation", "advection"], "drive": "delta"},
    "parameters": {"length": 20.0, "D1": 0.3, "D2": 0.3},
    "initial": {"noise": 0.01},
    "record": {"snapshots": True, "snapshot_every": 2},
    "numerics": {"batch_size": 2, "periods_per_launch": 6, "threads": 1},
    "verdict": {"last": 6},
}

#: BASE with height diffusion and the model's default D1, D2: the scans of the runner, plot and scene tests.
HD_BASE = {**copy.deepcopy(BASE), "model": {**BASE["model"], "effects": HD}, "parameters": {"length": 20.0}}

#: A hysteresis ramp's layer (the ball drive, fluidization and contact, float64); each test adds its [ramp].
HYSTERESIS = {
    "name": "hysteresis",
    "model": {"cells": 32, "effects": ["fluidization", "saturation", "contact", "advection"], "drive": "ball"},
    "parameters": {"omega": 1.62105, "D1": 0.37, "D2": 0.37, "B0": 0.45, "eta": 0.5, "v_f": 0.2, "length": 14.0},
    "initial": {"noise": 0.01},
    "numerics": {"precision": "float64"},
}

#: Four rows whose last one's time step collapses at once (B0 = 1e14): frozen, invalid, NaN observables.
FROZEN_LAST = {"v0": [0.2, 0.9, 1.5, 1.5], "B0": [0.1, 0.1, 0.1, 1e14]}

#: The radial oscillon's parameters (those of the built-in state "radial-oscillon") that differ from the defaults.
RADIAL = {k: RADIAL_OSCILLON[k] for k in ("gamma", "B1", "eta", "kappa")}


def scene(base: dict = BASE, **over) -> dict:
    """A copy of `base` with `over` applied: ``section__key=value`` sets one key of a section (``a__b__c`` goes
    deeper), ``key=value`` a whole top-level entry; the value None removes the key."""
    d = copy.deepcopy(base)
    for dotted, val in over.items():
        *path, key = dotted.split("__")
        t = d
        for p in path:
            t = t.setdefault(p, {})
        if val is None:
            t.pop(key, None)
        else:
            t[key] = copy.deepcopy(val)
    return d


def text(base: dict = BASE, **over) -> str:
    """The TOML text of :func:`scene` (base, over)."""
    return scene_text(scene(base, **over))


def write_scene(folder: Path, scene_toml: str, stem: str = "scene") -> Path:
    path = Path(folder) / f"{stem}.toml"
    path.write_text(scene_toml)
    return path


def run_text(scene_toml: str, out: Path, origin=None):
    """Run a scene text to `out` (without progress); `origin` is the scene file it came from, if any."""
    return run_scene(parse_scene(scene_toml, origin=str(origin) if origin else "<text>"), out, progress=False)


def scene_and_reference(folder: Path, scene_toml: str, stem: str = "scene") -> tuple[Path, Path]:
    """The scene written to folder/STEM.toml and its uninterrupted run folder/ref.h5, the file that every
    interrupted, damaged or resumed run of it is compared with."""
    sf = write_scene(folder, scene_toml, stem)
    ref = Path(folder) / "ref.h5"
    run_text(scene_toml, ref, origin=sf)
    return sf, ref


def assert_same(a, b):
    """Every dataset bit for bit, NaN padding included."""
    assert differing_datasets(a, b) == []


def sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def cuda_available() -> bool:
    try:
        import warp as wp

        wp.config.quiet = True
        wp.init()
        return wp.get_cuda_device_count() > 0
    except Exception:
        return False


def one_error_line(err: str) -> str:
    """The one `vibsand: error:` line of a command's stderr; fails the test on anything else (a traceback too)."""
    clean, line = error_line(err)
    assert clean, err
    return line
