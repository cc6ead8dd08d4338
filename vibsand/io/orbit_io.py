"""Files of periodic states: the output of `vibsand shoot` and `vibsand continue`.

Both write the member layout of a run's output (docs/hdf5.md: ``/members`` with every
parameter, the grid and structural settings, a verdict, and ``/final/h``, ``/final/v``,
``/final/t``), so that ``vibsand.io.states.load_state`` (and with it ``[initial] kind =
"state"``, `vibsand shoot` and `vibsand continue`) reads a converged state or any point of
a branch exactly as it reads a member of a run. On top of it:

* a shoot file (root attr ``format = "vibsand-states"``) has one member, the periodic state,
  and the group ``/shoot``: ``residuals`` (iterations + 1,), ``multipliers`` (k, 2) as
  [re, im] sorted by |s|, ``neutral`` (2,), and attrs ``converged``, ``iterations``,
  ``max_multiplier``, ``stable``, ``amplitude``, ``periods``, ``reason``;
* a branch file (``format = "vibsand-branch"``) has one member per branch point and, at the
  root, ``values`` (K,) of the continued parameter (attr ``param``), ``amplitude`` (K,),
  ``stable`` (K,) uint8, ``max_multiplier`` (K,), ``multipliers`` (K, k, 2), ``arclength``
  (K,), the group ``base_params`` (one scalar per parameter of the starting state) and the
  group ``bifurcations`` with ``param`` (B,) and ``kind`` (B,) str (``vibsand.orbit.branch.
  BIFURCATION_KINDS``), ``amplitude`` (B,) and ``multiplier`` (B, 2);
* a fold file (``format = "vibsand-fold"``, ``vibsand continue --fold``) has one member per point
  of a curve of folds (or period doublings) in two parameters and, at the root, attrs ``kind``,
  ``param``, ``param2``, ``stop_reason``, ``launches``; ``values`` (K,) and ``values2`` (K,) of the
  two parameters, ``amplitude``, ``stable``, ``max_multiplier``, ``multipliers`` (K, k, 2),
  ``arclength``, ``sigma`` and ``c2`` (the test function and the fold's quadratic coefficient,
  ``vibsand.orbit.fold``), the group ``base_params`` and the group ``cusps`` with ``param``,
  ``param2`` (C,) and ``extrapolated`` (C,) uint8 (1: the curve ended before the cusp, which is
  then the zero of c2 extrapolated from its last two points).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from vibsand.io.store import (
    BRANCH_FORMAT,
    FOLD_FORMAT,
    STATES_FORMAT,
    ScanFile,
    put_branch,
    put_fold,
    put_shoot,
    read_branch_file,
    read_fold_file,
    write_states_file,
)
from vibsand.io.writer import Claim

__all__ = ["write_states", "write_shoot", "write_branch", "read_branch", "write_fold", "read_fold"]


def write_states(path, *, fmt: str, orbits, U, t, verdicts, attrs: dict | None = None, extra=None,
                 overwrite: bool = False, claim=None) -> None:
    """Write the member layout for states U (K, n) of `orbits` (one Orbit per row): the one entry point of
    every state file (shoot, branch, fold, ...), through the one writer of vibsand files (vibsand.io.writer).

    verdicts: (K,) verdict names (a name outside vibsand.scan.verdict.VERDICTS, e.g. "not run", is stored
    as -1). extra(f): a callback that adds the file's own groups (vibsand.io.store.put_shoot, put_branch).
    claim: the vibsand.io.writer.Claim on `path` that the command took before its compute (the usual case:
    it is kept); without one, a claim is taken here (refused: an existing file without `overwrite`, a file
    another process writes, an odd name) and released after the write. The file is built in memory and
    put in place by rename (temporary file, fsync, rename, fsync of the folder; nothing left on failure).
    """
    own = claim is None
    if own:
        claim = Claim(path, overwrite=overwrite, field="-o").acquire()
    elif Path(claim.path) != Path(path):
        raise ValueError(f"the claim is on {claim.path}, not on {path}")  # pragma: no cover - a programming error

    def fill(f):
        write_states_file(f, fmt=fmt, orbits=orbits, U=U, t=t, verdicts=verdicts, attrs=attrs)
        if extra is not None:
            extra(f)

    try:
        claim.write(fill)
    finally:
        if own:
            claim.release()


def write_shoot(path, orbit, result, verdict: str, *, top: int = 16, source: str = "", overwrite: bool = False,
                claim=None) -> None:
    """One converged (or last) state of ``vibsand.orbit.shoot.newton`` and its multipliers."""
    t = (1.0 + orbit.strobe_phase) * 2.0 * np.pi / orbit.params["omega"]
    write_states(path, fmt=STATES_FORMAT, orbits=[orbit], U=result.u[None], t=t, verdicts=[verdict],
                 attrs=dict(source=source, periods=orbit.periods), extra=lambda f: put_shoot(f, orbit, result, top),
                 overwrite=overwrite, claim=claim)


def write_branch(path, orbit, branch, verdicts, *, top: int = 16, source: str = "", overwrite: bool = False,
                 claim=None) -> None:
    """Every point of a ``vibsand.orbit.branch.Branch`` as a member, with the branch's datasets."""
    pts = branch.points
    orbits = [orbit.with_param(branch.param, p.lam) for p in pts]
    k = max(1, min(top, min(p.floquet.multipliers.size for p in pts)))
    t = (1.0 + orbit.strobe_phase) * 2.0 * np.pi / np.array([o.params["omega"] for o in orbits])
    write_states(path, fmt=BRANCH_FORMAT, orbits=orbits, U=np.array([p.u for p in pts]), t=t, verdicts=verdicts,
                 attrs=dict(source=source, periods=orbit.periods), extra=lambda f: put_branch(f, orbit, branch, k),
                 overwrite=overwrite, claim=claim)


def write_fold(path, orbit, curve, U, verdicts, *, top: int = 16, source: str = "", overwrite: bool = False,
               claim=None) -> None:
    """Every point of a ``vibsand.orbit.fold.FoldCurve`` as a member (its states U (K, n), at `orbit`'s
    strobe phase), with the curve's datasets."""
    pts = curve.points
    orbits = [orbit.with_param(curve.param, p.a).with_param(curve.param2, p.b) for p in pts]
    k = max(1, min(top, min(p.floquet.multipliers.size for p in pts)))
    t = (1.0 + orbit.strobe_phase) * 2.0 * np.pi / np.array([o.params["omega"] for o in orbits])
    write_states(path, fmt=FOLD_FORMAT, orbits=orbits, U=U, t=t, verdicts=verdicts,
                 attrs=dict(source=source, periods=orbit.periods), extra=lambda f: put_fold(f, orbit, curve, k),
                 overwrite=overwrite, claim=claim)


def read_fold(path) -> dict:
    """A fold file's datasets (``vibsand.io.store.read_fold_file``)."""
    with ScanFile.open(path, field="fold", formats=(FOLD_FORMAT,),
                       wrong="is not a fold file of `vibsand continue --fold` (format 'vibsand-fold')") as f:
        return read_fold_file(f.f)


def read_branch(path) -> dict:
    """A branch file's datasets: param, values, amplitude, stable, max_multiplier, bifurcations
    (list of {param, kind, amplitude}), base_params, stop_reason."""
    with ScanFile.open(path, field="branch", formats=(BRANCH_FORMAT,),
                       wrong="is not a branch file of `vibsand continue` (format 'vibsand-branch')") as f:
        return read_branch_file(f.f)
