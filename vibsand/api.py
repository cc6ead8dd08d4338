"""vibsand from Python: one function per command, each returning what it computed.

    import vibsand
    ds = vibsand.run("default")                       # a scene (name, path, dict) -> xarray.Dataset
    ds = vibsand.run("radial-region", "region.h5", periods=100, numerics={"precision": "float64"})
    shot = vibsand.shoot("radial-oscillon")           # Newton: the periodic state and its multipliers
    br = vibsand.continue_branch(shot, "gamma", 3.0)  # its branch in one parameter
    fc = vibsand.fold_curve("radial-oscillon", "gamma", "B1", 13.5, search_to=2.9)
    figs = vibsand.plot("region.h5")                  # the figures of `vibsand plot`, shown inline in a notebook

The command line (`vibsand run`, `shoot`, `continue`, `plot`) calls these functions and prints
what they return. A bad argument raises :class:`vibsand.errors.InputError` naming the field,
the value and the allowed range, before any compute. Outputs follow the command line's rules: an
existing file is replaced only with ``overwrite=True``, never the input itself, never a file
another process is writing (``vibsand.io.writer.Claim``).
"""
from __future__ import annotations

import base64
import contextlib
import copy
import dataclasses
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from vibsand._lazy import lazy
from vibsand.errors import InputError, check_range
from vibsand.io.orbit_io import read_branch, write_branch, write_fold, write_shoot
from vibsand.io.outpath import check_input
from vibsand.io.states import builtin_state_names, load_state
from vibsand.io.store import BRANCH_FORMAT, FOLD_FORMAT, file_format, in_use, open_xarray
from vibsand.io.writer import Claim
from vibsand.scan.scene import Scene, parse_scene, resolve_source, scene_text, tomllib
from vibsand.scan.schema import scene_json_schema
from vibsand.sim.metric import check_param
from vibsand.sim.params import SPECS
from vibsand.theory.ball import GAMMA_PD
from vibsand.viz.branch import plot_branch, plot_fold
from vibsand.viz.plot import plot_file
from vibsand.vocabulary import CONTINUABLE, CURVE_PARAMS

# the compute side (the runner, the orbits) imports Warp: loaded by the first call that computes, so that
# `import vibsand.api` (every command of the command line that takes a scene or a file) stays light
runner = lazy("vibsand.scan.runner")
orbit_branch = lazy("vibsand.orbit.branch")
orbit_fold = lazy("vibsand.orbit.fold")
orbit_shoot = lazy("vibsand.orbit.shoot")

__all__ = ["load_scene", "run", "shoot", "continue_branch", "fold_curve", "plot", "open", "Shot", "Plots"]

#: the sections an override may name directly (``run(scene, cells=256)``), in the order a key is looked up
#: where the scene does not set it yet; a key the scene sets stays in its section
_SECTIONS = ("model", "numerics", "parameters", "initial", "record", "verdict", "seeds")
_TOP = ("name", "description", "periods")


def _section_keys() -> dict:
    """{section: its keys} from the scene's JSON Schema (vibsand.scan.schema): the one list of scene keys."""
    sch = scene_json_schema()
    defs = sch.get("definitions", sch.get("$defs", {}))
    out = {}
    for sec in _SECTIONS:
        ref = sch["properties"][sec].get("$ref") or sch["properties"][sec]["anyOf"][0]["$ref"]
        out[sec] = tuple(defs[ref.rsplit("/", 1)[-1]]["properties"])
    return out


def _merge(base: dict, extra: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in extra.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else copy.deepcopy(v)
    return out


def load_scene(scene=None, **overrides):
    """A validated :class:`vibsand.scan.scene.Scene` from a built-in name or a TOML path (None: "default"), a
    dict of the TOML's tables, or a Scene, with `overrides` applied.

    An override is a top-level key (``periods=50``), a whole section merged into the scene's
    (``parameters={"gamma": 3.2}``, ``numerics={"precision": "float64"}``) or a key of one section
    (``cells=256`` is model.cells, ``gamma=3.2`` parameters.gamma, ``precision="float64"``
    numerics.precision): where the scene sets the key already it is replaced there, else it goes to the
    first of model, numerics, parameters, initial, record, verdict, seeds that has it."""
    if isinstance(scene, Scene):
        text, origin, name = scene.text, scene.origin, scene.name
    elif isinstance(scene, dict):
        text, origin, name = scene_text(scene), "<dict>", str(scene.get("name", "scene"))
    elif scene is None or isinstance(scene, (str, Path)):
        text, origin, name = resolve_source(None if scene is None else str(scene))
    else:
        raise InputError("scene", type(scene).__name__, "must be a built-in scene name, a TOML path, a dict or a Scene")
    if not overrides:
        return parse_scene(text, name=name, origin=origin)
    d = tomllib.loads(text)
    keys = _section_keys()
    for k, v in overrides.items():
        if k in _SECTIONS or k in ("ramp", "refine"):
            if not isinstance(v, dict):
                raise InputError(k, v, f"a section: give a dict of its keys, e.g. {k}={{...}}")
            d[k] = _merge(d.get(k, {}), v)
        elif k in _TOP:
            d[k] = v
        else:
            owners = [s for s in _SECTIONS if k in keys[s]]
            if not owners:
                raise InputError(k, v, "not a scene key; a top-level key (" + ", ".join(_TOP) + "), a section ("
                                 + ", ".join(_SECTIONS) + ") or a key of one")
            sec = next((s for s in owners if k in d.get(s, {})), owners[0])
            d.setdefault(sec, {})[k] = v
    return parse_scene(scene_text(d), name=name, origin=origin)


def run(scene=None, out=None, *, overwrite: bool = False, device: str | None = None, progress: bool = False,
        batch_size: int | None = None, threads: int | None = None, max_batches: int | None = None, **overrides):
    """Run (or resume) a scene and return its members as an ``xarray.Dataset`` (:func:`vibsand.open`).

    scene: a built-in name (None: "default"), a TOML path, a dict or a Scene, with `overrides` as in
    :func:`load_scene`. out: the HDF5 file to write; an unfinished one is resumed (the same scene), an
    existing one replaced only with overwrite=True. Without `out` the run goes to a temporary file that
    is read into memory and removed. device, batch_size, threads, max_batches as ``vibsand run``'s
    options. The Dataset's attribute ``run_summary`` holds the lines ``vibsand run`` prints."""
    sc = load_scene(scene, **overrides)
    with contextlib.ExitStack() as stack:     # a temporary folder only where no output is given
        where = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="vibsand-run-"))) if out is None else None
        path = Path(out) if out is not None else where / f"{sc.name}.h5"
        summary = runner.run_scene(sc, str(path), device=device, overwrite=overwrite, batch_size=batch_size,
                                   progress=progress, max_batches=max_batches, threads=threads,
                                   command=f"vibsand.run({sc.origin!r})")
        return open_xarray(path, extra_attrs={"run_summary": "\n".join(summary.lines())})


def open(path):  # noqa: A001 - vibsand.open(path), like xarray.open_dataset
    """The vibsand HDF5 file at `path` as an ``xarray.Dataset`` of its members, read into memory (needs
    xarray: ``pip install 'vibsand[xarray]'``); see :func:`vibsand.io.store.open_xarray` and docs/hdf5.md."""
    return open_xarray(path)


# --------------------------------------------------------------------------- periodic states
@dataclass(frozen=True)
class Shot:
    """A periodic state of the p-period stroboscopic map, converged by Newton's method (:func:`shoot`).

    orbit: the ``vibsand.orbit.shoot.Orbit`` (parameters, effects, cells, periods); result: the
    ``ShootResult`` (state u, residuals, Floquet multipliers); verdict: the state's verdict after
    8 periods; source, member: where the start came from; output: the file written, if any."""

    orbit: object
    result: object
    verdict: str
    source: str
    member: int
    wall_s: float
    output: str | None = None

    @property
    def converged(self) -> bool:
        """True where Newton reached the tolerance."""
        return bool(self.result.converged)

    @property
    def u(self) -> np.ndarray:
        """The state (n,), h then v (``Orbit.unpack``)."""
        return self.result.u

    @property
    def stable(self) -> bool:
        """True where every non-neutral Floquet multiplier lies inside the unit circle."""
        return bool(self.result.floquet is not None and self.result.floquet.stable)

    @property
    def multipliers(self) -> np.ndarray:
        """The leading Floquet multipliers of the constant-mass map, largest first."""
        return self.result.floquet.multipliers if self.result.floquet is not None else np.array([])

    def state(self) -> tuple:
        """(h, v): the layer's height (N,) and velocity (N,) at the strobe phase."""
        return self.orbit.unpack(self.u)

    def to_json(self) -> dict:
        """What `vibsand shoot --json` prints: convergence, multipliers, verdict, timings, source."""
        out = self.result.to_json(self.orbit)
        out.update(verdict=self.verdict, wall_s=self.wall_s, jacobian_s=self.result.jacobian_s, source=self.source,
                   member=self.member)
        if self.output is not None:
            out["output"] = self.output
        return out

    def __repr__(self) -> str:
        o, r = self.orbit, self.result
        what = "converged" if r.converged else "NOT converged"
        fl = r.floquet
        stab = "" if fl is None else f", largest |s| {fl.max_multiplier:.6f} ({'stable' if fl.stable else 'unstable'})"
        return (f"Shot({what} after {r.iterations} Newton steps, amplitude {r.amplitude:.6g}, verdict {self.verdict}"
                f"{stab}; {self.source} member {self.member}, {o.effects.geometry} {o.cells} cells, "
                f"period {o.periods}, Gamma {o.params['gamma']:.6g})")


def _claim(out, overwrite: bool, source):
    """The output claimed before any compute (vibsand.io.writer.Claim), or None without one."""
    if out is None:
        return None
    src = source if isinstance(source, str) and os.path.exists(source) else None
    return Claim(str(out), overwrite=overwrite, field="-o", sources=[src]).acquire()


def _start(source, member, select, periods: int, device: str, params=()):
    """(stored state, orbit, u0) of a file of states, a built-in state name or a :class:`Shot`."""
    if isinstance(source, Shot):
        orbit = source.orbit
        for opt, name in params:
            check_param(name, orbit.effects.geometry, opt)
        return None, orbit, source.u.copy()
    dev = runner.check_device(device)
    st = load_state(str(source), member=member, select=select,
                    fields={"file": "FILE.h5", "member": "--member", "select": "--select"})
    for opt, name in params:     # before any compute (a fold is located before fold_curve checks)
        check_param(name, st.effects.geometry, opt)
    orbit = orbit_shoot.Orbit(st.params, st.effects, st.cells, periods=periods, drive=st.drive, device=dev,
                  strobe_phase=st.phase)
    return st, orbit, orbit.pack(st.h, st.v)


def _origin(source, st) -> tuple:
    if st is None:
        return source.source, source.member
    return st.source, st.member


def shoot(source, *, member: int | None = None, select: str | None = None, periods: int = 2, tol: float = 1e-10,
          max_iter: int = 12, device: str = "cpu", out=None, overwrite: bool = False, log=None) -> Shot:
    """Newton's method for the periodic state of the `periods`-period map from a stored state.

    source: a file of states (a run output: the member's final state; a shoot, branch or fold file)
    or a built-in state name ("radial-oscillon"); member or select (a verdict) picks the member. The
    Jacobian is one ensemble launch of n + 1 members in float64. out: write the state and its
    multipliers there (the branch file format of one point). log(str): progress lines."""
    check_range("--max-iter", max_iter, 0, 100)
    check_range("--tol", tol, 0.0, 1.0, lo_open=True)
    check_range("--periods", periods, 1, 64)
    say = log or (lambda s: None)
    claim = _claim(out, overwrite, source)
    try:
        st, orbit, u0 = _start(source, member, select, periods, device)
        src, mem = _origin(source, st)
        say(f"shooting: {src} member {mem} ({orbit.effects.geometry}, {orbit.cells} cells, {orbit.size} unknowns), "
            f"period {orbit.periods}; one Jacobian = one launch of {orbit.size + 1} members")
        t0 = time.perf_counter()
        res = orbit_shoot.newton(orbit, u0, tol=tol, max_iter=max_iter,
                     progress=lambda i, r: say(f"  iteration {i}: relative residual {r:.3e}"))
        wall = time.perf_counter() - t0
        verdict = orbit_shoot.state_verdicts(orbit, res.u)[0]
        if claim is not None:
            write_shoot(str(out), orbit, res, verdict, source=f"{src} member {mem}", claim=claim)
        return Shot(orbit=orbit, result=res, verdict=verdict, source=src, member=mem, wall_s=wall,
                    output=None if out is None else str(out))
    finally:
        if claim is not None:
            claim.release()


def continue_branch(source, param: str, to: float, *, member: int | None = None, select: str | None = None,
                    periods: int = 2, step: float = 0.02, max_step: float = 0.1, max_points: int = 200,
                    device: str = "cpu", out=None, overwrite: bool = False, log=None):
    """The branch of periodic states through a stored state (or a :class:`Shot`) in `param`, towards `to`
    (pseudo-arclength continuation round folds; ``vibsand.orbit.branch``): a ``Branch`` with its
    points, stability and bifurcations, and ``verdicts`` (one per point) added. out: the branch file."""
    if param not in CONTINUABLE:
        raise InputError("--param", param, "must be one of " + ", ".join(CONTINUABLE))
    check_range("--max-points", max_points, 2, 100000)
    check_range("--step", step, 0.0, 1.0, lo_open=True)
    check_range("--max-step", max_step, step, 1.0)
    if param == "gamma":
        check_range("--to", to, 1.0, GAMMA_PD)
    else:
        check_range("--to", to, 0.0, None)
    SPECS[param].check(to, "--to: ")
    check_range("--periods", periods, 1, 64)
    say = log or (lambda s: None)
    claim = _claim(out, overwrite, source)
    try:
        st, orbit, u0 = _start(source, member, select, periods, device, params=(("--param", param),))
        src, mem = _origin(source, st)
        say(f"continuing {src} member {mem} in {param} from {orbit.params[param]:g} towards {to:g} "
            f"(p = {orbit.periods}, {orbit.size} unknowns)")
        t0 = time.perf_counter()

        def progress(p):
            say(f"  {param} = {p.lam:.6f}  amplitude {p.amplitude:.5f}  max |s| {p.floquet.max_multiplier:.4f}"
                f"  {'stable' if p.stable else 'unstable'}  ({time.perf_counter() - t0:.0f} s)")

        br = orbit_branch.continue_branch(orbit, u0, param, to, ds=step, ds_max=max_step, max_points=max_points,
                                          progress=progress)
        br.verdicts = orbit_shoot.state_verdicts(orbit, np.array([p.u for p in br.points]), param=param,
                                                 values=br.values)
        if claim is not None:
            write_branch(str(out), orbit, br, br.verdicts, source=f"{src} member {mem}", claim=claim)
        br.output = None if out is None else str(out)
        return br
    finally:
        if claim is not None:
            claim.release()


# --------------------------------------------------------------------------- figures
class Plots(list):
    """The figures one call of :func:`plot` wrote (a list of their paths), shown inline in a notebook."""

    def _repr_html_(self) -> str:
        imgs = []
        for p in self:
            data = base64.b64encode(Path(p).read_bytes()).decode("ascii")
            imgs.append(f'<figure style="display:inline-block;margin:4px"><img src="data:image/png;base64,{data}" '
                        f'style="max-width:480px"/><figcaption>{Path(p).name}</figcaption></figure>')
        return "".join(imgs)

    def __repr__(self) -> str:
        return f"Plots({len(self)} figures: " + ", ".join(Path(p).name for p in self) + ")"


def plot(path, out=None, *, member: int | None = None, x: str | None = None, y: str | None = None,
         branch=()) -> Plots:
    """The figures of a vibsand file, as ``vibsand plot`` draws them, written into the folder `out` (default
    <file>-plots next to it): a run output's amplitude, space-time, profiles, maps (with the branch or fold
    files `branch` drawn over a map); a branch or fold file's own figure. Returns their paths (shown
    inline in a notebook)."""
    path = str(path)
    branch = [branch] if isinstance(branch, (str, Path)) else list(branch)
    if Path(path).is_dir():
        raise InputError("file", path, "is a directory, not a vibsand output file")
    if Path(path).exists() or os.path.islink(path):
        check_input(path, "file")   # a FIFO or a device: refused before HDF5 opens (and blocks on) it
    if Path(path).is_file() and in_use(path):
        raise InputError("file", path, "is open for writing in another process (a run still going?): plot it "
                         "when the run has ended, or stopped (it resumes later)")
    fmt = _format(path)
    if fmt in (BRANCH_FORMAT, FOLD_FORMAT):   # a branch of `vibsand continue`, or a fold curve of --fold
        where = str(out) if out is not None else str(Path(path).with_name(Path(path).stem + "-plots"))
        return Plots([(plot_branch if fmt == BRANCH_FORMAT else plot_fold)(path, where)])
    for name, opt in ((x, "--x"), (y, "--y")):  # before any figure is drawn (plot_map checks late)
        if name is not None and name not in SPECS:
            raise InputError(opt, name, "not a parameter; known: " + ", ".join(sorted(SPECS)))
    return Plots(plot_file(path, out, member=member, x=x, y=y, branches=[str(b) for b in branch]))


def _format(path) -> str:
    """The file's format attribute ('' where it has none or is not HDF5; plot_file then says why)."""
    try:
        with h5py.File(path, "r") as f:
            return file_format(f)
    except (OSError, ValueError):
        return ""


# --------------------------------------------------------------------------- fold curves
def fold_curve(source, param: str, param2: str, to2: float, *, member: int | None = None, select: str | None = None,
               kind: str = "fold", search_to: float | None = None, periods: int = 2, step: float = 0.02,
               max_step: float = 0.1, min_step: float = 2e-3, max_points: int = 200, device: str = "cpu", out=None,
               overwrite: bool = False, log=None):
    """The curve of folds (kind "fold") or period doublings in (param, param2) through a stored state
    (``vibsand.orbit.fold``): a ``FoldCurve`` with its points, cusps and why it stopped, ``verdicts`` and
    ``states`` (at the source's strobe phase) added. From a branch file without member/select it starts
    at the branch's first fold; from a state it starts at the fold nearest it, or, given `search_to`,
    first continues the state in `param` to its first fold. out: the fold file."""
    if kind not in ("fold", "period-doubling"):
        raise InputError("--fold", kind, 'must be "fold" or "period-doubling"')
    for name, val in (("--param", param), ("--param2", param2)):
        if val not in CURVE_PARAMS:
            raise InputError(name, val, "must be one of " + ", ".join(CURVE_PARAMS))
    if param2 == param:
        raise InputError("--param2", param2, "must differ from --param")
    if to2 is None:
        raise InputError("--to2", "missing", "--fold needs --to2 VALUE (where --param2 should go)")
    SPECS[param2].check(to2, "--to2: ")
    if param2 == "gamma":
        check_range("--to2", to2, 1.0, GAMMA_PD)
    check_range("--max-points", max_points, 2, 100000)
    check_range("--step", step, 0.0, 1.0, lo_open=True)
    check_range("--max-step", max_step, step, 1.0)
    check_range("--min-step", min_step, 0.0, step, lo_open=True)
    check_range("--periods", periods, 1, 64)
    say = log or (lambda s: None)
    claim = _claim(out, overwrite, source)
    try:
        a0 = None
        src = source
        is_branch = (isinstance(src, (str, Path)) and str(src) not in builtin_state_names() and os.path.isfile(src)
                     and _format(src) == BRANCH_FORMAT)
        if is_branch and member is None and select is None:
            b = read_branch(str(src))
            if b["param"] != param:
                raise InputError("--param", param, f"the branch {src} is continued in {b['param']}: its folds lie "
                                 f"in {b['param']}, so --param must be {b['param']}")
            folds = [x["param"] for x in b["bifurcations"] if x["kind"] == kind]
            if not folds:
                raise InputError("FILE.h5", str(src), f"the branch has no {kind}: pass --member K of a state near one")
            a0 = float(folds[0])
            member = int(np.argmin(np.abs(np.asarray(b["values"]) - a0)))
        st, orbit0, u0 = _start(source, member, select, periods, device,
                                params=(("--param", param), ("--param2", param2)))
        srcname, mem = _origin(source, st)
        if param2 not in orbit0.params or param not in orbit0.params:
            raise InputError("--param2", param2, "the state has no value of it")
        phase0 = orbit0.strobe_phase
        bounds = {}
        for name in (param, param2):
            spec = SPECS[name]
            lo, hi = (1.0, GAMMA_PD) if name == "gamma" else (spec.lo if spec.lo is not None else -np.inf,
                                                             spec.hi if spec.hi is not None else np.inf)
            bounds[name] = (lo, hi)
        say(f"fold curve: {srcname} member {mem} in ({param}, {param2}) towards {param2} = {to2:g} "
            f"({orbit0.size} unknowns; one launch of 2 (n + 3) = {2 * (orbit0.size + 3)} members per Newton step "
            "with fresh second derivatives, n + 3 otherwise)")
        t0 = time.perf_counter()

        def progress(p):
            say(f"  {param} = {p.a:.6f}  {param2} = {p.b:.6f}  amplitude {p.amplitude:.5f}  Newton {p.newton}  "
                f"({time.perf_counter() - t0:.0f} s)")

        first, orbit = orbit_fold.start(orbit0, u0, param, param2, kind=kind, a0=a0, search_to=search_to,
                                        progress=lambda p: say(f"  (to the first {kind}) {param} = {p.lam:.6f}"))
        cur = orbit_fold.fold_curve(orbit, None, param, param2, to2, kind=kind, ds=step, ds_min=min_step,
                                    ds_max=max_step, max_points=max_points, bounds=bounds, start=first,
                                    progress=progress)
        cols = {param: np.array([p.a for p in cur.points]), param2: np.array([p.b for p in cur.points])}
        U = orbit_fold.states_at(orbit, cur, phase0)     # at the source's strobe phase, as every state file holds them
        orbit = dataclasses.replace(orbit, strobe_phase=phase0)
        verdicts = orbit_shoot.state_verdicts(orbit, U, params=cols)
        for p, u in zip(cur.points, U):       # the amplitude at the stored states' phase, as a branch file has it
            p.amplitude = float(orbit.amplitude(u))
        if claim is not None:
            write_fold(str(out), orbit, cur, U, verdicts, source=f"{srcname} member {mem}", claim=claim)
        cur.verdicts, cur.states, cur.source, cur.member = verdicts, U, srcname, mem
        cur.output = None if out is None else str(out)
        return cur
    finally:
        if claim is not None:
            claim.release()
