"""What a run reports: its summary (:class:`RunSummary`, the lines `vibsand run` prints), where its wall
time went (:class:`TimeSplit`), and, while it runs, the progress bar and the compile notes above it."""
from __future__ import annotations

import sys
from dataclasses import dataclass, field

__all__ = ["RunSummary", "TimeSplit", "progress_bar", "bar_note"]


@dataclass
class RunSummary:
    path: str
    n_members: int
    n_done_before: int
    n_run: int
    complete: bool
    seconds: float
    resumed: bool
    device: str
    verdict_counts: dict = field(default_factory=dict)
    ramp: dict | None = None
    refine: list | None = None  # lines about the refinement rounds
    notes: list = field(default_factory=list)  # a rebuild from the journal, members rerun after a failed check
    split: dict | None = None  # seconds of this run in kernel, host and HDF5 (:class:`TimeSplit`)

    def lines(self) -> list:
        """The lines `vibsand run` prints for the run: members, time, its split and the verdicts."""
        out = []
        rate = self.n_run / self.seconds if self.seconds > 0 else float("nan")
        state = "complete" if self.complete else "incomplete (rerun the same command to resume)"
        out.append(f"{self.path}: {self.n_members} members, {self.n_run} run now in {self.seconds:.1f} s "
                   f"({rate:.2f} members/s) on {self.device}; {state}")
        if self.resumed:
            out.append(f"resumed: {self.n_done_before} members were already done")
        if self.split:
            out.append("time: " + ", ".join(f"{k} {v:.1f} s" for k, v in self.split.items()))
        if self.verdict_counts:
            out.append("verdicts: " + ", ".join(f"{k} {v}" for k, v in self.verdict_counts.items()))
        if self.ramp:
            for line in self.ramp.get("lines", []):
                out.append(line)
        out.extend(self.refine or [])
        out.extend(self.notes)
        return out


@dataclass
class TimeSplit:
    """Where a run's wall time went, in seconds.

    ``kernel``: inside the ensembles' launches, from the first launch of a window to its
    observables on the host (``Ensemble.run``; with several CPU threads, their sum divided by
    the number of threads); ``HDF5``: the journal, the file's writes and syncs, and the last
    pass that completes the file; ``host``: the rest (ensembles and initial states built,
    results gathered, verdicts).
    """

    kernel: float = 0.0
    io: float = 0.0

    def as_dict(self, wall: float) -> dict:
        """{kernel, host, HDF5} seconds, host being the wall time less the other two."""
        return {"kernel": self.kernel, "host": max(0.0, wall - self.kernel - self.io), "HDF5": self.io}


def progress_bar(scene, n_before: int):
    """The run's bar: the fraction of the work done (member-periods) with its ETA, and the whole
    members finished so far (written to the file), e.g. ``default:  40%|####  | 2/6 members done [00:12<00:18]``."""
    from tqdm import tqdm

    class _Bar(tqdm):
        done = 0

        @property
        def format_dict(self):
            d = super().format_dict
            d["done"] = self.done
            return d

    bar = _Bar(total=scene.size, initial=n_before, unit="member", file=sys.stderr, dynamic_ncols=True,
               smoothing=0.1, desc=scene.name,
               bar_format="{desc}: {percentage:3.0f}%|{bar}| {done}/{total_fmt} members done "
                          "[{elapsed}<{remaining}]")
    bar.done = n_before
    bar.refresh()
    return bar


def bar_note(line: str) -> None:
    """A line above the progress bar (compile notes)."""
    from tqdm import tqdm

    tqdm.write(f"vibsand: {line}", file=sys.stderr)
