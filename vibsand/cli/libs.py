"""The library the commands call, each module named once as a lazy module (:mod:`vibsand._lazy`).

Every command module is imported to build the parser (`vibsand --help` registers them all), so none imports what
its commands run at module level: it imports the names it calls from here (``from vibsand.cli.libs import
runner``) and its functions call through them (``runner.run_scene(...)``); the module behind a name is imported
the first time a command reads it. Warp, h5py, matplotlib and xarray stay out of `vibsand --help` and the theory
commands (tests/test_cli_startup.py).
"""
from __future__ import annotations

from vibsand._lazy import lazy

__all__ = ["api", "ball", "distributed", "io_verify", "journal", "linear", "outpath", "refine", "rescue", "runner",
           "scan_reproduce", "scene_mod", "schema", "store", "validate", "viz_ball", "writer"]

api = lazy("vibsand.api")
scene_mod = lazy("vibsand.scan.scene")
schema = lazy("vibsand.scan.schema")
runner = lazy("vibsand.scan.runner")                # Warp
refine = lazy("vibsand.scan.refine")
distributed = lazy("vibsand.scan.distributed")
scan_reproduce = lazy("vibsand.scan.reproduce")
store = lazy("vibsand.io.store")                    # h5py
writer = lazy("vibsand.io.writer")
journal = lazy("vibsand.io.journal")
outpath = lazy("vibsand.io.outpath")
rescue = lazy("vibsand.io.rescue")
io_verify = lazy("vibsand.io.verify")
ball = lazy("vibsand.theory.ball")
linear = lazy("vibsand.theory.linear")
validate = lazy("vibsand.sim.validate")             # Warp: theory floquet --simulate only
viz_ball = lazy("vibsand.viz.ball")                 # matplotlib: theory bounce --plot only
