"""Oscillon figures of `vibsand plot` (drawn by ``vibsand.viz.plot.plot_file`` where they apply).

    oscillon.png  for a member with the verdict "oscillon" (or "several") and stored snapshots:
                  its two phases h(r) (or h(x)) at the last two periods, the amplitude of each
                  phase over the periods (even and odd periods apart: a period-2 state shows two
                  flat lines), and the stroboscopic space-time diagram of one phase (every other
                  period, so that the period-2 alternation does not stripe the picture)
    basin.png     for a scene that varies only the initial condition (ic_amp, ic_width,
                  ic_depth, ic_center, noise, seed repeats): the fraction of the members at each
                  point whose verdict is "oscillon", one panel per value of the third axis, and
                  the fraction over every member

``read_branch(path)`` reads a continuation branch file (``vibsand continue``: root attribute
``format = "vibsand-branch"``, ``param``, group ``base_params``, datasets ``values``,
``amplitude``, ``stable``, group ``bifurcations`` with ``param`` and ``kind``) and
``overlay_branches(ax, branches, xname, yname)`` marks its bifurcations on a map whose axes
are xname, yname: a bifurcation at parameter value p sits at p on the axis of the branch's
``param`` and at the branch's ``base_params`` value on the other axis. With several branches of
one parameter (continuations at several values of the other axis), their k-th folds (in
increasing parameter value) are joined by a dashed fold line.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from vibsand.errors import InputError
from vibsand.io.states import load_state, resolve
from vibsand.io.store import BRANCH_FORMAT, FOLD_FORMAT, ScanFile, file_format, read_branch_file, read_fold_file
from vibsand.sim.params import IC_PARAMS, SPECS
from vibsand.viz.members import last_two_snapshots, member_label, positions, save_figure, xlabel

__all__ = ["plot_oscillon", "plot_basin", "read_branch", "overlay_branches", "mark_state", "state_params", "IC_NAMES",
           "BRANCH_FORMAT"]

#: the parameters of the initial condition (a basin scene varies only these, and seeds)
IC_NAMES = IC_PARAMS
_LABEL = {"gamma": "Gamma", "omega": "omega", "ic_amp": "inward speed ic_amp", "ic_width": "width ic_width",
          "ic_depth": "thinning ic_depth"}
_MARK = {"fold": "X", "period-doubling": "D", "drive-change": "s"}


# --------------------------------------------------------------------------- oscillon.png
def plot_oscillon(f, i, out: Path, plt) -> Path | None:
    """oscillon.png: an oscillon member's two phases and its summary; None for a member whose verdict is
    not "oscillon" or "several", or without snapshots."""

    names = f.verdict_names
    code = int(f.verdicts(i))
    if not (0 <= code < len(names)) or names[code] not in ("oscillon", "several") or not f.has_snapshots:
        return None
    x, n = positions(f, i)
    last = last_two_snapshots(f, i, n)
    if last is None:
        return None
    (ha, pa), (hb, pb) = last
    amp = f.obs("amp", i)
    k = np.arange(amp.size) + 1
    sh = f.snapshot_h(i)[:, :n]
    sp = f.snapshot_periods() + 1
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.3), gridspec_kw=dict(width_ratios=[1.2, 1.0, 1.1]))
    ax = axes[0]
    ax.plot(x, ha, label=f"period {pa + 1}")
    ax.plot(x, hb, label=f"period {pb + 1}")
    ax.plot(x, 0.5 * (ha + hb), "k--", lw=0.8, label="mean of the two")
    ax.set_xlabel(xlabel(f, i))
    ax.set_ylabel("h / h0")
    ax.set_title("its two phases, the last two periods", fontsize=9)
    ax.legend(fontsize=8)
    ax = axes[1]
    for par, lab in ((0, "even periods"), (1, "odd periods")):
        sel = (k % 2) == par
        ax.plot(k[sel], amp[sel], ".", ms=3, label=lab)
    ax.set_xlabel("drive period")
    ax.set_ylabel("amplitude max h - min h  [h0]")
    ax.set_title("amplitude of each phase", fontsize=9)
    ax.legend(fontsize=8)
    ax = axes[2]
    ok = np.isfinite(sh).all(axis=1)
    one = ok & ((sp % 2) == (pb + 1) % 2)
    if one.sum() >= 2:
        dx = x[1] - x[0]
        im = ax.imshow(sh[one], origin="lower", aspect="auto", cmap="viridis", interpolation="nearest",
                       extent=[x[0] - dx / 2, x[-1] + dx / 2, sp[one][0] - 1, sp[one][-1] + 1])
        fig.colorbar(im, ax=ax, label="h / h0")
    ax.set_xlabel(xlabel(f, i))
    ax.set_ylabel("t / T (every other period)")
    ax.set_title(f"stroboscopic space-time diagram, the phase of period {pb + 1}", fontsize=9)
    fig.suptitle(f"{f.scene_name}: " + member_label(f, i), fontsize=10)
    return save_figure(fig, out / "oscillon.png", plt, rect=(0, 0, 1, 0.95))


# --------------------------------------------------------------------------- basin.png
def basin_axes(f) -> list:
    """The varying initial-condition axes of a basin scene (empty if the scene varies anything else)."""
    g = f.params_group()
    varying = f.varying
    if not varying or any(v not in IC_NAMES for v in varying):
        return []
    return [v for v in varying if np.unique(g[v][...]).size > 1]


def plot_basin(f, out: Path, plt) -> Path | None:
    """basin.png: the oscillon fraction over the initial-condition axes of a basin scene; None otherwise."""
    from matplotlib.colors import Normalize


    axes_ = basin_axes(f)
    if not axes_:
        return None
    g = f.params_group()
    names = f.verdict_names
    done = f.done()
    osc = (f.verdicts() == names.index("oscillon")) & done
    xname = axes_[0]
    yname = axes_[1] if len(axes_) > 1 else None
    zname = axes_[2] if len(axes_) > 2 else None
    x = g[xname][...]
    y = g[yname][...] if yname else np.zeros_like(x)
    z = g[zname][...] if zname else np.zeros_like(x)
    xs, ys, zs = np.unique(x), np.unique(y), np.unique(z)
    nz = zs.size
    fig, axs = plt.subplots(1, nz, figsize=(4.6 * nz + 1.2, 4.4), squeeze=False)
    norm = Normalize(0.0, 1.0)
    im = None
    for c, zv in enumerate(zs):
        ax = axs[0, c]
        frac = np.full((ys.size, xs.size), np.nan)
        cnt = np.zeros((ys.size, xs.size), dtype=int)
        hit = np.zeros((ys.size, xs.size), dtype=int)
        for a, yv in enumerate(ys):
            for b, xv in enumerate(xs):
                sel = (x == xv) & (y == yv) & (z == zv) & done
                cnt[a, b], hit[a, b] = int(sel.sum()), int(osc[sel].sum())
                if cnt[a, b]:
                    frac[a, b] = hit[a, b] / cnt[a, b]
        im = ax.imshow(frac, origin="lower", cmap="Reds", norm=norm, aspect="auto", interpolation="nearest")
        for a in range(ys.size):
            for b in range(xs.size):
                if cnt[a, b]:
                    ax.text(b, a, f"{hit[a, b]}/{cnt[a, b]}", ha="center", va="center", fontsize=7,
                            color="w" if frac[a, b] > 0.6 else "k")
        ax.set_xticks(range(xs.size), [f"{v:.3g}" for v in xs], fontsize=7)
        ax.set_yticks(range(ys.size), [f"{v:.3g}" for v in ys], fontsize=7)
        ax.set_xlabel(_LABEL.get(xname, xname))
        if c == 0 and yname:
            ax.set_ylabel(_LABEL.get(yname, yname))
        sub = f"{zname} = {zv:.3g}: " if zname else ""
        ax.set_title(f"{sub}{hit.sum()}/{cnt.sum()} into the oscillon", fontsize=9)
    fig.colorbar(im, ax=axs[0, :].tolist(), label="fraction of the seeds in the oscillon", shrink=0.9)
    n_all, n_osc = int(done.sum()), int(osc.sum())
    fig.suptitle(f"{f.scene_name}: basin of the oscillon, {n_osc} of {n_all} initial conditions "
                 f"({100.0 * n_osc / max(n_all, 1):.1f}%) fall into it", fontsize=10)
    fig.savefig(out / "basin.png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    return out / "basin.png"


def basin_fractions(path) -> dict:
    """{"overall": fraction, "points": [(params..., hits, members)]} of a basin output (for reports)."""
    with ScanFile.open(path) as f:
        axes_ = basin_axes(f)
        g = f.params_group()
        names = f.verdict_names
        done = f.done()
        osc = (f.verdicts() == names.index("oscillon")) & done
        pt = f.points()
        rows = []
        for p in np.unique(pt[done]):
            sel = (pt == p) & done
            j = int(np.flatnonzero(sel)[0])
            rows.append(tuple(float(g[a][j]) for a in axes_) + (int(osc[sel].sum()), int(sel.sum())))
    return {"axes": axes_, "overall": float(osc.sum() / max(done.sum(), 1)), "points": rows}


# --------------------------------------------------------------------------- branches
def read_branch(path, field: str = "--branch") -> dict:
    """A continuation branch file as {param, base_params, values, amplitude, stable, bifurcations}."""
    p = resolve(path, field)   # a file, or a built-in fold curve or branch by name
    with ScanFile.open(p, field=field, formats=(BRANCH_FORMAT, FOLD_FORMAT), wrong=f"is not a branch file (format = "
                       f"'{BRANCH_FORMAT}', from `vibsand continue`, or '{FOLD_FORMAT}', from `vibsand continue "
                       "--fold`)", complete=False) as f:
        try:
            if file_format(f.f) == FOLD_FORMAT:
                c = read_fold_file(f.f)
                return dict(param=c["param"], param2=c["param2"], kind="curve", base_params=c["base_params"],
                            path=str(path), curve=np.column_stack([c["values"], c["values2"]]),
                            curve_kind=c["kind"], cusps=c["cusps"], bifurcations=[])
            b = read_branch_file(f.f)
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(field, str(path), f"is an incomplete branch file ({e})") from None
    param = b["param"]
    out = dict(param=param, base_params=b["base_params"], path=str(path),
               values=np.asarray(b["values"], dtype=np.float64), amplitude=np.asarray(b["amplitude"], dtype=np.float64),
               stable=np.asarray(b["stable"]).astype(bool),
               bifurcations=[(float(x["param"]), x["kind"]) for x in b["bifurcations"]])
    if param not in SPECS:
        raise InputError(field, str(path), f"continues '{param}', which is not a parameter")
    return out


def overlay_branches(ax, branches, xname, yname) -> int:
    """Mark every bifurcation of `branches` on a map with axes (xname, yname); returns how many.

    A branch whose parameter is on neither axis, or whose base point lacks the other axis's
    parameter, is an InputError naming ``--branch``.
    """
    count = 0
    for _k, br in enumerate(branches):
        param = br["param"]
        if br.get("kind") == "curve":         # a fold curve: drawn as a line in its plane
            if {param, br["param2"]} != {xname, yname}:
                raise InputError("--branch", br["path"], f"is a curve in ({param}, {br['param2']}), not in the "
                                 f"map's plane ({xname} x {yname}); choose the axes with --x/--y")
            xy = br["curve"] if param == xname else br["curve"][:, ::-1]
            ax.plot(xy[:, 0], xy[:, 1], "-", color="k", lw=2.0, zorder=4, label=f"{br['curve_kind']} curve")
            for c in br["cusps"]:
                cx, cy = (c["param"], c["param2"]) if param == xname else (c["param2"], c["param"])
                ax.plot([cx], [cy], "*", color="k", ms=13, mfc="w", zorder=5,
                        label="cusp" + (" (extrapolated)" if c["extrapolated"] else ""))
            ax.legend(loc="upper right", fontsize=8)
            count += 1 + len(br["cusps"])
            continue
        if param not in (xname, yname):
            raise InputError("--branch", br["path"], f"continues {param}, which is not an axis of the map "
                             f"({xname} x {yname}); choose the axes with --x/--y")
        other = yname if param == xname else xname
        if other is not None and other not in br["base_params"]:
            raise InputError("--branch", br["path"], f"has no base value of {other} (group base_params)")
        ov = br["base_params"].get(other, 0.0) if other is not None else 0.0
        for val, kind in br["bifurcations"]:
            px, py = (val, ov) if param == xname else (ov, val)
            ax.plot([px], [py], marker=_MARK.get(kind, "^"), ms=10, mfc="none", mec="k", mew=1.6, ls="")
            ax.annotate(f"{kind} {_LABEL.get(param, param)} = {val:.4g}", (px, py), xytext=(6, 6),
                        textcoords="offset points", fontsize=7,
                        bbox=dict(boxstyle="round,pad=0.2", fc="w", ec="0.5", alpha=0.85))
            count += 1
    _fold_lines(ax, branches, xname, yname)
    return count


def _fold_lines(ax, branches, xname, yname) -> None:
    """Join the k-th fold of each branch (same parameter, different base points) by a dashed line."""
    by_param = {}
    for br in branches:
        if br.get("kind") == "curve":
            continue
        other = yname if br["param"] == xname else xname
        if other is None:
            continue
        folds = sorted(v for v, kind in br["bifurcations"] if kind == "fold")
        by_param.setdefault((br["param"], other), []).append((br["base_params"][other], folds))
    labelled = False
    for (param, _other), rows in by_param.items():
        if len(rows) < 2:
            continue
        for k in range(max(len(f) for _, f in rows)):
            pts = sorted((o, f[k]) for o, f in rows if len(f) > k)
            if len(pts) < 2:
                continue
            o, v = np.array(pts).T
            xs, ys = (v, o) if param == xname else (o, v)
            ax.plot(xs, ys, "k--", lw=1.5, zorder=3, label=None if labelled else "fold line (continuation)")
            labelled = True
    if labelled:
        ax.legend(loc="upper right", fontsize=8)


# --------------------------------------------------------------------------- the seed state
def state_params(f) -> dict | None:
    """The parameters of the stored state a ``kind = "state"`` output started from (None if it did
    not, or the state can no longer be read: a plot does not fail for a moved file)."""
    if not any(k == "state" for k in f.ic_kinds()):
        return None
    try:
        import tomllib
    except ModuleNotFoundError:  # pragma: no cover - Python 3.10
        import tomli as tomllib
    # deliberate, inside the function: scan is a layer above viz; only the built-in scenes' folder is needed
    from vibsand.scan.scene import SCENE_DIR

    try:
        ini = tomllib.loads(f.scene_text).get("initial", {})
        origin = f.scene_origin
        base = SCENE_DIR if origin.startswith("builtin:") else (None if origin.startswith("<") else Path(origin).parent)
        st = load_state(ini["file"], member=ini.get("member"), select=ini.get("select"), base_dir=base)
    except (InputError, KeyError, OSError, ValueError, tomllib.TOMLDecodeError):
        return None
    return st.params


def mark_state(ax, f, xname, yname) -> bool:
    """Mark the seed state's own parameter point on a map of a ``kind = "state"`` output."""
    p = state_params(f)
    if p is None or xname not in p or (yname is not None and yname not in p):
        return False
    py = p[yname] if yname is not None else 0.0
    ax.plot([p[xname]], [py], marker="*", ms=15, mfc="none", mec="k", mew=1.4, ls="",
            label="the seed state's parameters")
    ax.legend(loc="upper right", fontsize=8)
    return True
