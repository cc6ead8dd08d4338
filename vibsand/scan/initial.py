"""A member's initial state taken from the scene's stored state (``initial.kind = "state"``).

:func:`state_initial` remaps the stored state (or, with ``select = "nearest"``, each member's nearest one)
to each member's grid and, where it was stored at another drive phase, carries it to the scene's strobe
phase under the member's own parameters (:func:`carry_to_phase`); the kernel adds the member's noise.
"""
from __future__ import annotations

import numpy as np

from vibsand.io.states import StateSet, remap
from vibsand.sim.params import SPECS, ParamTable
from vibsand.sim.solver import Ensemble

__all__ = ["state_initial", "carry_to_phase"]


def state_initial(scene, sub: np.ndarray, cells: int, boundary: str, *, effects=None, drive: str = "ball",
                  device: str = "cpu"):
    """(h, v), each (len(sub), cells): the scene's stored state remapped to each member's grid
    (``vibsand.io.states.remap``: its cells and its domain length) and carried to the scene's strobe phase;
    the kernel adds the member's noise.

    A state stored at another drive phase (``StoredState.phase``: a file of states at mid-flight, or a run
    sampled at another ``record.strobe_phase``) is first advanced from its phase to the scene's under each
    member's own parameters (float64, no noise; one launch, :func:`carry_to_phase`), so that whatever the
    drive does in between (a landing, a take-off) happens at the member's own Gamma. `effects` and `drive`
    (the members' effect set and drive) are needed only then.
    """
    st = scene.state
    lengths = scene.members.params["length"][sub]
    if isinstance(st, StateSet):      # select = "nearest": each member its nearest stored state
        states, pick = st.states, st.nearest({a: scene.members.params[a][sub] for a in st.axes}, m=sub.size)
    else:
        states, pick = (st,), np.zeros(sub.size, dtype=np.int64)
    cache = {}
    h = np.empty((sub.size, cells))
    v = np.empty((sub.size, cells))
    for j, (L, k) in enumerate(zip(lengths, pick)):
        key = (float(L), int(k))
        if key not in cache:
            s = states[int(k)]
            cache[key] = remap(s.h, s.v, length=s.length, geometry=s.geometry, boundary=boundary, cells=cells,
                               length_to=key[0], alpha=s.params.get("alpha", 1.0))
        h[j], v[j] = cache[key]
    phase = np.array([states[int(k)].phase for k in pick])
    to = float(scene.record.strobe_phase)
    for ph in np.unique(phase[phase != to]):
        rows = np.flatnonzero(phase == ph)
        if effects is None:
            raise ValueError("state_initial: a state stored at another phase needs the members' effects")
        h[rows], v[rows] = carry_to_phase(scene, sub[rows], h[rows], v[rows], float(ph), to, cells=cells,
                                          effects=effects, drive=drive, device=device)
    return h, v


def carry_to_phase(scene, sub: np.ndarray, h: np.ndarray, v: np.ndarray, phase: float, to: float, *, cells: int,
                   effects, drive: str, device: str):
    """(h, v) (K, cells) at the drive phase `phase` advanced to the next instant at phase `to` (fractions of a
    period), each row under the parameters of the scene's member sub[row] with its noise off: one launch of
    ``Ensemble.advance_fraction`` in float64 (as ``vibsand.orbit.shoot.Orbit.shift`` does for an orbit)."""
    cols = {k: np.asarray(scene.members.params[k][sub], dtype=np.float64).copy() for k in SPECS}
    cols["noise"] = np.zeros(len(sub))
    ens = Ensemble(ParamTable(cols), effects=effects, n_cells=cells, drive=drive, precision="float64",
                   device=device, safety=scene.numerics.safety, strobe_phase=phase, ic="given", initial=(h, v),
                   ball_seed=scene.model["ball_seed"])
    ens.advance_fraction((to - phase) % 1.0)
    return ens.state()
