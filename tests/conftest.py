"""Shared fixtures: a seeded rng, a CUDA `device` fixture that skips without CUDA, Warp's cooperative CPU
blocks for the chunked kernel, a scene-file factory (tests/support.py has the scene texts and helpers),
the Agg backend for matplotlib, and the `slow` marker (run those with --runslow)."""
from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np
import pytest
import support


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", default=False, help="also run tests marked slow")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--runslow"):
        return
    skip_slow = pytest.mark.skip(reason="slow: needs --runslow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip_slow)


@pytest.fixture(autouse=True, scope="session")
def _agg_backend():
    import matplotlib

    matplotlib.use("Agg", force=True)
    yield


@pytest.fixture
def rng():
    """A numpy Generator with a fixed seed, so every test run draws the same numbers."""
    return np.random.default_rng(20261214)


@pytest.fixture
def device():
    """The CUDA device name; the test skips cleanly where no CUDA device exists (CI)."""
    if not support.cuda_available():
        pytest.skip("no CUDA device")
    return "cuda:0"


@pytest.fixture
def cpu_blocks(monkeypatch):
    """Warp's cooperative CPU blocks on for the test (the chunked kernel needs them on the CPU), off after it."""
    import warp as wp

    monkeypatch.setattr(wp.config, "enable_cpu_blocks", True)


@pytest.fixture
def scene_file(tmp_path):
    """A factory: ``scene_file(text)`` or ``scene_file(**over)`` (support.scene's overrides of support.BASE)
    writes the scene to tmp_path/STEM.toml and returns its path."""
    def write(scene_toml: str | None = None, *, stem: str = "scene", **over):
        return support.write_scene(tmp_path, support.text(**over) if scene_toml is None else scene_toml, stem)

    return write


@pytest.fixture(autouse=True, scope="session")
def _compile_census():
    """With VIBSAND_COMPILE_CENSUS=FILE, every CPU kernel build of this process appends a line to FILE: the test
    that ran it (PYTEST_CURRENT_TEST), the module's cache folder and the seconds it took (a diagnostic of what the
    suite compiles and for which test; builds in a test's subprocess are not seen). Off by default."""
    path = os.environ.get("VIBSAND_COMPILE_CENSUS")
    if not path:
        yield
        return
    import time

    import warp._src.build as build

    orig = build.build_cpu

    def logged(obj_path, *a, **kw):
        t0 = time.perf_counter()
        try:
            return orig(obj_path, *a, **kw)
        finally:
            with open(path, "a", encoding="utf-8") as fh:
                fh.write(f"{os.environ.get('PYTEST_CURRENT_TEST', '?')}\t{os.path.basename(os.path.dirname(obj_path))}"
                         f"\t{time.perf_counter() - t0:.2f}\n")

    build.build_cpu = logged
    yield
    build.build_cpu = orig
