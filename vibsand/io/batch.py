"""One batch's results on their way from the compute half of a run to its files: :class:`BatchResult`.

The compute half (:func:`vibsand.scan.batch.compute_batch`, in this process or on a Dask worker) fills in the
arrays, the runner (:func:`vibsand.scan.runner.commit_batch`) adds the verdicts, the journal
(:class:`vibsand.io.journal.Journal`) keeps the whole of it, bit for bit, and the store
(:meth:`vibsand.io.store.Store.write_batch` and :meth:`~vibsand.io.store.Store.write_results`) writes it into the run
file. It lives here, in vibsand.io, because the journal and the store take it and vibsand.io imports nothing of
vibsand.scan. It holds NumPy arrays, so it pickles: a Dask worker sends it back whole.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np

__all__ = ["BatchResult"]


@dataclass(frozen=True, eq=False)
class BatchResult:
    """What the m members of one batch (or of a piece of one) computed, in the order of their member indices.

    Every array has the member axis first. P is the scene's number of periods, NOBS the number of observables per
    sample (the columns of vibsand.kernels.observe.OBS_NAMES), S the number of snapshots, N the widest grid of the
    batch: past a narrower member's own cells its per-cell arrays hold NaN. "state" is the members' precision,
    float32 or float64 (float64 where a batch mixes both). Units as in docs/hdf5.md: lengths in h0, velocities in
    sqrt(g h0), times in tau.

    obs             (m, P, NOBS) float64: the stroboscopic samples, one per drive period; NaN from the sample
                    where a member froze (status != 0)
    status          (m,) int32: solver status, 0 ok (vibsand.vocabulary.STATUS_NAMES)
    steps           (m,) int64: time steps taken
    final_t         (m,) float64: the time of the final state [tau]
    final_h         (m, N) state: the final height at the cell centres [h0]
    final_v         (m, N) state: the final velocity at the faces [sqrt(g h0)]
    snap_h          (m, S, N) state, or None when the scene records no snapshots: h every ``snapshot_every``
                    periods [h0]; NaN where a member had frozen before the sample
    snap_v          (m, S, N) state, or None with snap_h: v at the same samples [sqrt(g h0)]
    kernel_seconds  float: wall seconds of the batch's kernel launches (shards that ran side by side counted
                    once), for the run's time split; written to no file
    verdict         (m,) int8, or None until the runner classified the batch: codes into
                    vibsand.vocabulary.VERDICTS
    metrics         {name: (m,) float64}, or None with verdict: the numbers the verdict used, plus
                    ``hmin_min`` and ``mass_drift``; each name is its dataset ``members/metrics/<name>``
    ramp            {name: array}, or None (no ramp, or not classified yet): ``amp`` (m, L) float64 and ``flat``
                    (m, L) uint8 per ramp level, ``onset`` and ``decay`` (m,) float64 [Gamma, NaN: none]; each
                    name is its dataset ``ramp/<name>``
    """

    obs: np.ndarray
    status: np.ndarray
    steps: np.ndarray
    final_t: np.ndarray
    final_h: np.ndarray
    final_v: np.ndarray
    snap_h: np.ndarray | None = None
    snap_v: np.ndarray | None = None
    kernel_seconds: float = 0.0
    verdict: np.ndarray | None = None
    metrics: dict | None = None
    ramp: dict | None = None

    #: the arrays the run file's datasets get, in the order the journal has always stored them
    ARRAYS: ClassVar[tuple] = ("obs", "status", "steps", "final_t", "snap_h", "snap_v", "final_h", "final_v")
    #: those whose last axis is the cells (N), NaN-padded to the batch's widest grid
    PER_CELL: ClassVar[tuple] = ("snap_h", "snap_v", "final_h", "final_v")

    def arrays(self) -> dict:
        """{name: array} of the computed arrays present (:attr:`ARRAYS`, in that order; no snapshots: none)."""
        return {name: getattr(self, name) for name in self.ARRAYS if getattr(self, name) is not None}

    @classmethod
    def from_arrays(cls, arrays: dict, *, verdict=None, metrics: dict | None = None,
                    ramp: dict | None = None) -> BatchResult:
        """The result of :meth:`arrays` (as the journal reads it back) and the verdicts; TypeError for a name
        that is not one of :attr:`ARRAYS` or a required one missing."""
        unknown = set(arrays) - set(cls.ARRAYS)
        if unknown:
            raise TypeError(f"not arrays of a batch result: {sorted(unknown)}")
        return cls(**arrays, verdict=verdict, metrics=metrics, ramp=ramp)

    def classified(self, verdict, metrics: dict, ramp: dict | None = None) -> BatchResult:
        """The same result with the runner's verdicts (verdict codes, metrics, ramp results) added."""
        return replace(self, verdict=np.asarray(verdict), metrics=dict(metrics),
                       ramp=None if ramp is None else dict(ramp))

    def take(self, rows) -> BatchResult:
        """The members `rows` (a boolean mask or indices along the member axis) of every array, verdicts included."""
        pick = lambda a: None if a is None else np.asarray(a)[rows]  # noqa: E731
        picks = lambda d: None if d is None else {k: pick(v) for k, v in d.items()}  # noqa: E731
        return replace(self, **{name: pick(a) for name, a in self.arrays().items()}, verdict=pick(self.verdict),
                       metrics=picks(self.metrics), ramp=picks(self.ramp))
