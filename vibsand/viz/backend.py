"""The one place vibsand picks matplotlib's backend for the figures it writes.

Every figure vibsand draws is written to a file and closed (``vibsand.viz.plot.save_figure``), so any
backend that can render without a display will do. The current backend is kept where it is one of
those (Agg and the other file backends, or a notebook's inline backend, so that a notebook's own
figures keep showing after a call of ``vibsand.plot``); anything else (a GUI backend, which a
headless machine cannot open) is replaced by Agg.
"""
from __future__ import annotations

__all__ = ["pyplot"]

#: backends that render without a display (matplotlib's names, lower case)
FILE_BACKENDS = ("agg", "cairo", "pdf", "pgf", "ps", "svg", "template")


def pyplot():
    """``matplotlib.pyplot``, on a backend that writes files without a display (see the module)."""
    import matplotlib

    name = str(matplotlib.get_backend()).lower()
    if name not in FILE_BACKENDS and "inline" not in name:
        matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt
