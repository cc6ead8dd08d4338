"""What :meth:`vibsand.sim.solver.Ensemble.run` keeps of a run: recorders, called after every launch window.

A recorder is any object with a method ``record(ensemble, window, done)``; ``run`` calls it after
each launch window with the ensemble (its state is the state at the end of the window), the
window's :class:`vibsand.sim.solver.Window` (observables, snapshots, status and steps of that window
only) and the periods done so far in this run. Two optional methods frame the run:
``start(ensemble, periods)`` before the first launch and ``finish(ensemble)`` after the last.
A recorder only reads: what the ensemble computes does not depend on the recorders given.

::

    states = StateRecorder(at=[100, 200])
    win = ens.run(200, periods_per_launch=25, recorders=[states])
    states.states      # [(100, h, v, last_obs), (200, h, v, last_obs)]

Recorders here: :class:`WindowRecorder` (everything, concatenated: what ``run`` returns, so the
observables and snapshots need no recorder of their own), :class:`StateRecorder` (the state
at chosen periods), :class:`ProgressRecorder` (a callback of the periods done: ``run``'s
``progress``).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from vibsand.errors import InputError

__all__ = ["Recorder", "WindowRecorder", "StateRecorder", "ProgressRecorder", "check_recorders"]


class Recorder:
    """Base class (optional: any object with ``record`` is a recorder)."""

    def start(self, ensemble, periods: int) -> None:
        """Called once before the first launch window of a run of `periods` periods."""

    def record(self, ensemble, window, done: int) -> None:  # pragma: no cover - the protocol
        """Called after each launch window; `done`: periods done so far in this run."""
        raise NotImplementedError

    def finish(self, ensemble) -> None:
        """Called once after the last launch window."""


def check_recorders(recorders) -> list:
    """The recorders as a list; InputError naming ``recorders`` for an object without ``record``."""
    if recorders is None:
        return []
    out = list(recorders)
    for r in out:
        if not callable(getattr(r, "record", None)):
            raise InputError("recorders", type(r).__name__, "each recorder needs a method record(ensemble, window, "
                             "done) (vibsand.sim.recorders)")
    return out


def _cat(parts, axis=1):
    return np.concatenate(parts, axis=axis)


class WindowRecorder(Recorder):
    """Every window, concatenated along the period axis into one Window (what ``Ensemble.run`` returns)."""

    def __init__(self):
        self.windows = []

    def start(self, ensemble, periods):
        """Start a run: no windows yet."""
        self.windows = []

    def record(self, ensemble, window, done):
        """Keep the launch window."""
        self.windows.append(window)

    def window(self):
        """One Window: observables and snapshots concatenated, the last status, the steps summed."""
        ws = self.windows
        if not ws:
            raise ValueError("no window recorded yet")
        return replace(ws[-1], periods=np.concatenate([w.periods for w in ws]), obs=_cat([w.obs for w in ws]),
                       snap_periods=np.concatenate([w.snap_periods for w in ws]), snap_h=_cat([w.snap_h for w in ws]),
                       snap_v=_cat([w.snap_v for w in ws]), status=ws[-1].status,
                       steps=np.sum([w.steps for w in ws], axis=0))


class StateRecorder(Recorder):
    """The state (h, v) and the last window's observables at the end of the windows that end at one
    of `at` (periods done in this run; None: after every window): ``states`` is a list of
    (done, h, v, last_obs) with last_obs (M, NOBS) the window's last sample."""

    def __init__(self, at=None):
        self.at = None if at is None else {int(p) for p in at}
        self.states = []

    def start(self, ensemble, periods):
        """Start a run: no states yet."""
        self.states = []

    def record(self, ensemble, window, done):
        """Keep (periods done, h, v, last observables) where `done` is one of the periods asked for."""
        if self.at is None or done in self.at:
            h, v = ensemble.state()
            self.states.append((done, h, v, window.obs[:, -1]))


class ProgressRecorder(Recorder):
    """Calls ``callback(done)`` after each window (``Ensemble.run``'s ``progress``)."""

    def __init__(self, callback):
        if not callable(callback):
            raise InputError("progress", type(callback).__name__, "must be callable with the periods done")
        self.callback = callback

    def record(self, ensemble, window, done):
        """Report the periods done to the callback."""
        self.callback(done)
