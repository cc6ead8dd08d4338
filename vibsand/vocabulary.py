"""The names the whole package shares, each defined once: effects, event kinds, IC kinds, devices,
and the spellings of a scene's structural settings (geometry, boundary, drive, precision).

The scene parser, the solver, the store, the NumPy reference and the Warp kernels
(``vibsand.kernels``) all import these from here, so adding an effect or an event kind is one
edit. This module imports nothing beyond the standard library and ``vibsand.errors``, so any
module may import it without a cycle and without starting Warp. The parameter columns of the
kernels' per-member table are derived from ``vibsand.sim.params.SPECS`` (``PARAM_COLUMNS`` there).
"""
from __future__ import annotations

import re

from vibsand.errors import InputError

__all__ = ["EFFECT_NAMES", "EV_KICK", "EV_TAKEOFF", "EV_STROBE", "EVENT_KINDS", "IC_KINDS", "IC_FLAT",
           "IC_OSCILLON", "IC_GIVEN", "SCENE_IC_KINDS", "GEOMETRIES", "BOUNDARIES", "DRIVES", "PRECISIONS",
           "STATUS_NAMES", "VERDICTS", "METRIC_NAMES", "CONTINUABLE", "CURVE_PARAMS", "STRUCTURAL", "KERNEL_FORMS", "KERNEL_CHOICES",
           "DEVICE_SPELLING", "DEVICE_PATTERN", "is_cuda",
           "check_device_spelling", "canonical_device", "normalize_device"]

#: the model's optional effects, in the order of the store's effect bit mask (bit k = EFFECT_NAMES[k]);
#: each has its term in vibsand/kernels/<module>.py and in vibsand/sim/reference.py, and a row in
#: docs/model.md's effect table (tests/test_vocabulary.py checks all four)
EFFECT_NAMES = ("height_diffusion", "repose", "fluidization", "saturation", "contact", "advection")

#: the kinds of drive event a launch window hands the kernels (vibsand.theory.drive builds them)
EV_KICK = 1      # impact: kick with strength ev_val, the layer lands (contact starts)
EV_TAKEOFF = 2   # take-off: contact ends
EV_STROBE = 3    # stroboscopic sample into obs slot ev_slot; snapshot slot int(ev_val) (-1: none)
EVENT_KINDS = {"kick": EV_KICK, "takeoff": EV_TAKEOFF, "strobe": EV_STROBE}

#: the initial conditions, as the integer code in the ic_kind column of the parameter table
IC_FLAT = 0
IC_OSCILLON = 1
IC_GIVEN = 2     # the host uploaded h, v: only the seeded noise is added
IC_KINDS = {"flat": IC_FLAT, "oscillon": IC_OSCILLON, "given": IC_GIVEN}
#: a scene's initial.kind: "state" starts from a stored state (the kernels' IC_GIVEN)
SCENE_IC_KINDS = ("flat", "oscillon", "state")

#: a scene's structural settings (model.geometry, model.boundary, model.drive, numerics.precision)
GEOMETRIES = ("planar", "radial")
BOUNDARIES = ("periodic", "wall")
DRIVES = ("ball", "delta")
PRECISIONS = ("float32", "float64")

#: a member's status code (the kernels' ST_* constants) and its name
STATUS_NAMES = {0: "ok", 1: "non-finite", 2: "negative h", 3: "time step collapsed"}

#: the verdict classes of a member (vibsand.scan.verdict), its verdict code being the index
VERDICTS = ("invalid", "flat", "oscillon", "several", "extended")
#: the per-member numbers a verdict is read from, in the store's order (vibsand.scan.verdict)
METRIC_NAMES = ("amp_mean", "amp_max", "extent_frac", "n_regions", "p2_ratio", "d1_median", "steadiness")

#: per-member settings that select a different kernel or ensemble: members differing in one are
#: grouped into separate ensembles by the runner
# the parameters a branch may be continued in (vibsand.orbit.branch; `vibsand continue --param`)
CONTINUABLE = ("gamma", "omega", "D1", "D2", "B0", "B1", "kappa", "eta", "v_f", "p1", "p2", "alpha")

# the parameters a fold or period-doubling curve may move in (vibsand.orbit.fold; `vibsand continue --fold`)
CURVE_PARAMS = ("gamma", "omega", "B1", "eta", "kappa", "v_f", "D1", "D2", "B0", "alpha")

STRUCTURAL = ("cells", "effects", "geometry", "boundary", "drive", "precision", "ic_kind")

#: the kernel forms (vibsand.kernels: loop.py, tiled.py, chunked.py) and a scene's numerics.kernel choices;
#: "auto" is chunked on CUDA where its cells per lane fit, else tiled where its tiles fit, else loop
KERNEL_FORMS = ("loop", "tiled", "chunked")
KERNEL_CHOICES = ("auto",) + KERNEL_FORMS

#: how a device is spelled in a scene or on the command line
DEVICE_SPELLING = 'must be "cpu", "cuda" or "cuda:N"'
#: the same as a regular expression (N: at most 6 digits), as the scene's JSON Schema gives it
DEVICE_PATTERN = "^(cpu|cuda|cuda:[0-9]{1,6})$"


def is_cuda(device) -> bool:
    """True for "cuda" and "cuda:N" (any suffix after the colon)."""
    return str(device) == "cuda" or str(device).startswith("cuda:")


def check_device_spelling(field: str, device: str) -> str:
    """`device` as written ("cpu", "cuda" or "cuda:N", N at most 6 digits); InputError otherwise."""
    if re.fullmatch(DEVICE_PATTERN, device):
        return device
    raise InputError(field, device, DEVICE_SPELLING)


def canonical_device(device):
    """The name Warp and the file use: ``cuda`` means ``cuda:0``; any other name is kept."""
    return "cuda:0" if device == "cuda" else device


def normalize_device(device, field: str = "--device") -> str:
    """The device name recorded in the file: ``cpu`` or ``cuda:N`` (``cuda`` -> ``cuda:0``)."""
    d = canonical_device(str(device))
    if d == "cpu" or (d.startswith("cuda:") and d[5:].isdigit()):
        return d
    raise InputError(field, device, DEVICE_SPELLING)
