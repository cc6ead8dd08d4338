"""Figures from a run's HDF5 file (matplotlib, Agg backend): `vibsand plot OUT.h5 [-o DIR]`.

Always, for one member (``--member``; default: the first oscillon, else the first extended
pattern, else member 0):

    amplitude.png    amplitude max h - min h versus drive period (stroboscopic samples)
    spacetime.png    space-time diagram of h (x or r horizontal, period vertical), from the
                     stored snapshots (like the paper's Fig. 6, but stroboscopic)
    profiles.png     h at two consecutive stored snapshots (the two phases of a period-2
                     motion) and their mean

For scans (more than one parameter point):

    scan.png         one varying parameter: the verdict's observables (maximum amplitude,
                     period-2 ratio, excited extent) of every member against it, coloured by
                     verdict, with the thresholds
    map.png          the existence map: the two varying parameters (gamma and omega when both
                     vary; ``--x/--y`` choose) coloured by the majority verdict of the members
                     at each point; the paper's oscillon (Gamma 2.5, omega 1.6) is marked.
                     An adaptively refined map ([refine]) is drawn on its finest lattice, each
                     pixel coloured by the nearest member point, the points on top

Oscillons (``vibsand.viz.oscillon``):

    oscillon.png     the member is an oscillon: its two phases, the amplitude of each phase
                     over the periods, the space-time diagram of one phase
    basin.png        a scene varying only the initial condition: the fraction of the seeds
                     that fall into the oscillon, per point and overall
    map.png          with ``--branch BRANCH.h5`` (``vibsand continue``): the branch's folds and
                     other bifurcations marked on the map

For ramp scenes:

    hysteresis.png   amplitude at the end of each Gamma level, up and down (each member thin,
                     the mean thick)
    onset_decay.png  histograms of the onset and decay Gamma over all members
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from vibsand.errors import InputError
from vibsand.io.store import ScanFile
from vibsand.sim.params import PAPER_OSCILLON
from vibsand.viz.backend import pyplot
from vibsand.viz.members import last_two_snapshots, member_label, positions, save_figure, xlabel
from vibsand.viz.oscillon import mark_state, overlay_branches, plot_basin, plot_oscillon, read_branch
from vibsand.viz.radial import radial_pair, surface_of_revolution

__all__ = ["plot_file", "VERDICT_COLORS"]

VERDICT_COLORS = {"invalid": "#222222", "flat": "#d9d9d9", "oscillon": "#d62728", "several": "#ff7f0e",
                  "extended": "#1f77b4", "not run": "#ffffff"}


def _mpl():
    return pyplot()


def _open(path):
    return ScanFile.open(path)


def _pick_member(f) -> int:
    v = f.verdicts()
    for code in (2, 3, 4):
        hit = np.flatnonzero(v == code)
        if hit.size:
            return int(hit[0])
    return 0


def plot_amplitude(f, i, out: Path, plt) -> Path:
    """amplitude.png: member i's amplitude over the periods; returns its path."""
    a = f.obs("amp", i)
    k = np.arange(a.size)
    fig, ax = plt.subplots(figsize=(7, 4))
    m = f.rows
    if 1 < m <= 64:
        allamp = f.obs("amp")
        others = [j for j in range(m) if j != i]
        for j in others:
            ax.plot(k, np.maximum(allamp[j], 1e-14), color="0.8", lw=0.5,
                    label=f"the other {len(others)} members" if j == others[0] else None)
    ax.plot(k, np.maximum(a, 1e-14), color="C3", lw=1.2, label=f"member {i}")
    ax.set_yscale("log")
    ax.set_xlabel("drive period")
    ax.set_ylabel("amplitude max h - min h  [h0]")
    ax.set_title(member_label(f, i), fontsize=8)
    thr = f.thresholds
    ax.axhline(thr["flat_amp"], color="k", ls=":", lw=0.8, label="flat threshold")
    ax.legend(fontsize=8)
    return save_figure(fig, out / "amplitude.png", plt)


def plot_spacetime(f, i, out: Path, plt) -> Path | None:
    """spacetime.png: member i's stroboscopic h over x (or r) and the periods; None without snapshots."""
    if not f.has_snapshots:
        return None
    x, n = positions(f, i)
    h = f.snapshot_h(i)[:, :n]
    per = f.snapshot_periods()
    if not np.isfinite(h).any():
        return None
    fig, ax = plt.subplots(figsize=(7, 6))
    dx = x[1] - x[0]
    extent = [x[0] - dx / 2, x[-1] + dx / 2, per[0] + 1 - 0.5, per[-1] + 1 + 0.5]
    im = ax.imshow(h, origin="lower", aspect="auto", extent=extent, cmap="viridis", interpolation="nearest")
    fig.colorbar(im, ax=ax, label="h / h0")
    ax.set_xlabel(xlabel(f, i))
    ax.set_ylabel("t / T (stroboscopic, drive periods)")
    ax.set_title("space-time diagram of h: " + member_label(f, i), fontsize=8)
    return save_figure(fig, out / "spacetime.png", plt)


def _profile_scale(curves):
    """How to draw h: (offset, factor, y label). Profiles that vary by 5% or more are drawn as h; nearly
    flat ones as h minus their mean level, in units of a power of ten, so that the axis needs no offset
    and its label states the scale."""
    spread = max(float(np.nanmax(c) - np.nanmin(c)) for c in curves)
    level = float(np.nanmean(np.concatenate(curves)))
    if not np.isfinite(spread) or spread >= 0.05 * max(level, 1e-300):
        return 0.0, 1.0, "h / h0"
    k = int(np.floor(np.log10(spread)))
    return level, 10.0 ** (-k), f"(h - {level:.6g}) / 1e{k}  [h0]"


def plot_profiles(f, i, out: Path, plt) -> Path | None:
    """profiles.png: member i's last two stroboscopic profiles (or its final state); None without either."""
    x, n = positions(f, i)
    fig, ax = plt.subplots(figsize=(7, 4))
    last = last_two_snapshots(f, i, n)
    curves, labels, styles, kind = [], [], [], None
    if last is not None:
        (ha, pa), (hb, pb) = last
        ha, hb = ha.astype(np.float64), hb.astype(np.float64)
        curves = [ha, hb, 0.5 * (ha + hb)]
        labels = [f"period {pa + 1}", f"period {pb + 1}", "mean of the two"]
        styles = [dict(), dict(), dict(color="k", ls="--", lw=0.8)]
        if pb - pa != 1:
            ax.text(0.01, 0.97, f"snapshots are {pb - pa} periods apart", transform=ax.transAxes,
                    va="top", fontsize=8)
        kind = "snapshots"
    elif f.has_final:
        hf = f.final_h(i)[:n].astype(np.float64)
        if np.isfinite(hf).any():
            curves, labels, styles = [hf], ["final state (no snapshots stored)"], [dict()]
        kind = "final"
    if not curves:
        plt.close(fig)
        return None
    dtype = f.state_dtype(kind == "snapshots")
    eps = float(np.finfo(dtype).eps) if dtype.kind == "f" else 0.0
    spread = max(float(np.nanmax(c) - np.nanmin(c)) for c in curves)
    if spread <= 64 * eps * max(abs(float(np.nanmean(curves[0]))), 1.0):
        # flat to within the stored precision: what is left is rounding of h, not a profile
        level = float(np.nanmean(np.concatenate(curves)))
        for c, lab, st in zip(curves, labels, styles):
            ax.plot(x, np.full_like(x, float(np.nanmean(c))), label=lab, **st)
        ax.set_ylim(level - 0.1, level + 0.1)
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.set_ylabel("h / h0")
        ax.text(0.02, 0.04, f"flat to the precision of the stored {dtype} h: max h - min h = {spread:.2g}\n"
                f"(under 64 rounding steps); each profile is drawn at its mean", transform=ax.transAxes, fontsize=8)
    else:
        off, fac, ylab = _profile_scale(curves)
        for c, lab, st in zip(curves, labels, styles):
            ax.plot(x, (c - off) * fac, label=lab, **st)
        ax.set_ylabel(ylab)
        ax.ticklabel_format(axis="y", useOffset=False)
    ax.set_xlabel(xlabel(f, i))
    what = "profiles at two consecutive periods" if kind == "snapshots" else "final profile"
    ax.set_title(f"{what}: " + member_label(f, i), fontsize=8)
    ax.legend(fontsize=8)
    return save_figure(fig, out / "profiles.png", plt)


def _papers_parameters(f) -> bool:
    """Do the members have the paper's Fig. 5 transport coefficients (so its point belongs on the map)?"""
    g = f.params_group()
    return all(np.allclose(g[k][...], PAPER_OSCILLON[k]) for k in ("D1", "D2", "B0", "B1", "kappa", "eta", "v_f"))


def _map_axes(f, xname, yname):
    g = f.params_group()
    varying = f.varying
    numeric = [v for v in varying if v in g and np.unique(g[v][...]).size > 1]
    for name, opt in ((xname, "--x"), (yname, "--y")):
        if name is not None and name not in g:
            raise InputError(opt, name, "not a parameter; known: " + ", ".join(g))
    if xname is None or yname is None:
        if "gamma" in numeric and "omega" in numeric:
            auto = ["omega", "gamma"]
        else:
            auto = numeric[:2]
        if xname is None:
            xname = next((a for a in auto if a != yname), None)
        if yname is None:
            yname = next((a for a in auto if a != xname), None)
    return xname, yname


def plot_map(f, out: Path, plt, xname=None, yname=None, overlay=None) -> Path | None:
    """The verdict map; `overlay(ax, xname, yname)` draws on top (the --branch bifurcations)."""
    g = f.params_group()
    m = f.rows
    if np.unique(f.points()).size < 2:
        return None
    xname, yname = _map_axes(f, xname, yname)
    if xname is None:
        return None
    if yname is None:
        return plot_scan(f, out, plt, xname)
    ref = f.refine
    if ref is not None and yname is not None:
        if {xname, yname} <= set(ref.get("parameters", [])) and int(f.rounds().max()) > 0:
            return plot_refined_map(f, out, plt, xname, yname, ref)
    names = f.verdict_names
    v = f.verdicts().astype(int)
    done = f.done()
    x = g[xname][...]
    y = g[yname][...]
    xs, xi = np.unique(x, return_inverse=True)
    ys, yi = np.unique(y, return_inverse=True)
    ncat = len(names) + 1
    counts = np.zeros((ys.size, xs.size, ncat), dtype=int)
    cat = np.where(done, v, len(names))
    np.add.at(counts, (yi, xi, cat), 1)
    has = counts.sum(axis=2) > 0
    major = np.where(has, counts.argmax(axis=2), len(names))
    from matplotlib.colors import BoundaryNorm, ListedColormap

    labels = names + ["not run"]
    cmap = ListedColormap([VERDICT_COLORS.get(n, "#ffffff") for n in labels])
    norm = BoundaryNorm(np.arange(ncat + 1) - 0.5, ncat)
    fig, ax = plt.subplots(figsize=(7, 5.5))

    def edges(c):
        if c.size == 1:
            return np.array([c[0] - 0.5, c[0] + 0.5])
        mid = 0.5 * (c[1:] + c[:-1])
        return np.concatenate([[2 * c[0] - mid[0]], mid, [2 * c[-1] - mid[-1]]])

    ax.pcolormesh(edges(xs), edges(ys), major, cmap=cmap, norm=norm, shading="flat", edgecolors="w", linewidth=0.3)
    if xs.size <= 12:          # few values: tick each one, at its cell's centre
        ax.set_xticks(xs)
    if ys.size <= 12:
        ax.set_yticks(ys)
    reps = counts.sum(axis=2)
    if reps.max() > 1 and xs.size * ys.size <= 400:
        osc = counts[:, :, 2] + counts[:, :, 3]
        for a in range(ys.size):
            for b in range(xs.size):
                if osc[a, b]:
                    ax.text(xs[b], ys[a], f"{osc[a, b]}/{reps[a, b]}", ha="center", va="center", fontsize=6)
    if {xname, yname} == {"gamma", "omega"} and _papers_parameters(f):
        px, py = (1.6, 2.5) if xname == "omega" else (2.5, 1.6)
        ax.plot([px], [py], marker="*", ms=14, mfc="none", mec="k", ls="", label="paper's oscillon (Fig. 5)")
        ax.legend(loc="upper right", fontsize=8)
    if overlay is not None:
        overlay(ax, xname, yname)
    fig.legend(handles=_verdict_handles(labels, cat), loc="lower center", ncol=4, fontsize=8)
    ax.set_xlabel(_axis_label(f, xname))
    ax.set_ylabel(_axis_label(f, yname))
    mixed = int(((counts > 0).sum(axis=2) > 1).sum())
    note = f"; {mixed} points with mixed verdicts (counts: oscillons / members)" if mixed else ""
    ax.set_title(f"{f.scene_name}: verdict of {m} members (majority per point{note})", fontsize=9)
    return save_figure(fig, out / "map.png", plt, rect=(0, 0.06, 1, 1))


def _axis_label(f, name) -> str:
    """A parameter's axis label with its unit, e.g. 'Gamma', 'ic_width  [h0]'."""
    sym = {"gamma": "Gamma", "omega": "omega"}.get(name, name)
    unit = ""
    if f.has_param(name):
        unit = f.param_unit(name)
    return sym if unit in ("", "1") else f"{sym}  [{unit}]"


def _verdict_handles(labels, codes):
    """Legend patches for every verdict that occurs among `codes` (indices into labels), with counts."""
    from matplotlib.patches import Patch


    codes = np.asarray(codes).ravel()
    out = []
    for k, name in enumerate(labels):
        n = int((codes == k).sum())
        if n:
            out.append(Patch(facecolor=VERDICT_COLORS.get(name, "#ffffff"), edgecolor="k", label=f"{name} ({n})"))
    return out


def plot_scan(f, out: Path, plt, xname) -> Path | None:
    """A scan with one varying parameter: per member, the observables the verdict reads against that
    parameter, coloured by verdict (seed repeats side by side at the same abscissa)."""
    g = f.params_group()
    names = f.verdict_names
    done = f.done()
    v = f.verdicts().astype(int)
    x = g[xname][...]
    met = f.metrics_group()
    thr = f.thresholds
    panels = [
        ("amp_max", "max amplitude max h - min h  [h0]", True, "flat_amp"),
        ("p2_ratio", "period-2 ratio: median d2 / median d1", True, "period2_ratio"),
        ("extent_frac", "excited extent / domain size", False, "extent_fraction"),
    ]
    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 7.5), sharex=True)
    for ax, (key, label, log, line) in zip(axes, panels):
        if key not in met:
            ax.set_visible(False)
            continue
        y = met[key][...]
        for k, name in enumerate(names):
            sel = done & (v == k) & np.isfinite(y)
            if log:
                sel &= y > 0
            if sel.any():
                ax.plot(x[sel], y[sel], "o", ms=5, mfc=VERDICT_COLORS[name], mec="k", mew=0.5, ls="")
        if thr.get(line) is not None:
            ax.axhline(thr[line], color="k", ls=":", lw=0.8)
            ax.text(0.99, thr[line], f"{line} ", transform=ax.get_yaxis_transform(), ha="right", va="bottom",
                    fontsize=7)
        if log and np.any(done & np.isfinite(y) & (y > 0)):
            ax.set_yscale("log")
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel(_axis_label(f, xname))
    fig.legend(handles=_verdict_handles(names, v[done]), loc="lower center", ncol=5, fontsize=8)
    reps = int(f.repeats().max()) + 1
    m = int(done.sum())
    axes[0].set_title(f"{f.scene_name}: {m} members over {xname}"
                      + (f", {reps} seeds per point" if reps > 1 else "")
                      + f" (verdict from the last {thr.get('last', '?')} periods)", fontsize=9)
    return save_figure(fig, out / "scan.png", plt, rect=(0, 0.05, 1, 1))


def plot_refined_map(f, out: Path, plt, xname, yname, ref) -> Path:
    """An adaptive map: every point of the finest lattice coloured by the verdict of the
    nearest member point (in units of the finest spacing), the member points on top."""
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from scipy.spatial import cKDTree

    g = f.params_group()
    names = f.verdict_names
    done = f.done()
    v = f.verdicts().astype(int)
    x, y, rnd = g[xname][...][done], g[yname][...][done], f.rounds()[done]
    v = v[done]
    pts, inv = np.unique(np.stack([x, y], axis=1), axis=0, return_inverse=True)
    inv = np.asarray(inv).ravel()
    counts = np.zeros((pts.shape[0], len(names)), dtype=int)
    np.add.at(counts, (inv, np.clip(v, 0, len(names) - 1)), 1)
    lab = counts.argmax(axis=1)
    prnd = np.full(pts.shape[0], 0)
    np.maximum.at(prnd, inv, rnd)
    sp = dict(zip(ref["parameters"], ref["final_spacing"]))
    dx, dy = sp[xname], sp[yname]
    x0, x1, y0, y1 = pts[:, 0].min(), pts[:, 0].max(), pts[:, 1].min(), pts[:, 1].max()
    nx = int(min(1000, round((x1 - x0) / dx) + 1))
    ny = int(min(1000, round((y1 - y0) / dy) + 1))
    gx, gy = np.linspace(x0, x1, nx), np.linspace(y0, y1, ny)
    X, Y = np.meshgrid(gx, gy)
    tree = cKDTree(np.stack([pts[:, 0] / dx, pts[:, 1] / dy], axis=1))
    _, near = tree.query(np.stack([X.ravel() / dx, Y.ravel() / dy], axis=1))
    img = lab[near].reshape(ny, nx)
    cmap = ListedColormap([VERDICT_COLORS.get(n, "#ffffff") for n in names])
    norm = BoundaryNorm(np.arange(len(names) + 1) - 0.5, len(names))
    fig, ax = plt.subplots(figsize=(7, 5.5))
    hx, hy = (x1 - x0) / max(nx - 1, 1) / 2, (y1 - y0) / max(ny - 1, 1) / 2
    ax.imshow(img, origin="lower", aspect="auto", cmap=cmap, norm=norm, interpolation="nearest",
              extent=[x0 - hx, x1 + hx, y0 - hy, y1 + hy])
    sizes = 3.0 + 12.0 / (1.0 + prnd)
    ax.scatter(pts[:, 0], pts[:, 1], s=sizes, c="k", marker=".", linewidths=0, label="member points")
    if {xname, yname} == {"gamma", "omega"} and _papers_parameters(f):
        px, py = (1.6, 2.5) if xname == "omega" else (2.5, 1.6)
        if x0 <= px <= x1 and y0 <= py <= y1:
            ax.plot([px], [py], marker="*", ms=14, mfc="none", mec="k", ls="", label="paper's oscillon (Fig. 5)")
    ax.legend(loc="upper right", fontsize=8)
    fig.legend(handles=_verdict_handles(names, v), loc="lower center", ncol=4, fontsize=8)
    ax.set_xlabel(_axis_label(f, xname))
    ax.set_ylabel(_axis_label(f, yname))
    rounds = ref.get("members_per_round", [])
    ax.set_title(f"{f.scene_name}: adaptive map, {int(done.sum())} members in {len(rounds)} rounds "
                 f"(a uniform grid at this resolution: {ref.get('uniform_members', '?')})", fontsize=9)
    return save_figure(fig, out / "map.png", plt, rect=(0, 0.06, 1, 1))


def plot_ramp(f, out: Path, plt) -> list:
    """hysteresis.png (each level's final amplitude against Gamma) and the onset and decay histogram of a
    Gamma ramp; [] without a ramp."""
    if not f.has_ramp:
        return []
    g = f.ramp("gamma")
    d = f.ramp("direction")
    amp = f.ramp("amp")
    done = f.done()
    up = d > 0
    top = np.flatnonzero(up)[-1]
    dn = np.concatenate([[top], np.flatnonzero(d < 0)])
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for j in np.flatnonzero(done)[:200]:
        ax.plot(g[up], amp[j, up], color="C3", lw=0.4, alpha=0.4)
        ax.plot(g[dn], amp[j, dn], color="C0", lw=0.4, alpha=0.4)
    if done.any():
        with np.errstate(all="ignore"):
            mean = np.nanmean(amp[done], axis=0)
        ax.plot(g[up], mean[up], "-o", color="C3", ms=3, label="Gamma up (mean)")
        ax.plot(g[dn], mean[dn], "-s", color="C0", ms=3, label="Gamma down (mean)")
    thr = f.thresholds
    ax.axhline(thr["flat_amp"], color="k", ls=":", lw=0.8, label="flat threshold")
    ax.set_xlabel("Gamma")
    ax.set_ylabel("amplitude at the end of each level [h0]")
    ax.set_title(f"{f.scene_name}: hysteresis loop ({int(done.sum())} members)", fontsize=9)
    ax.legend(fontsize=8)
    p1 = save_figure(fig, out / "hysteresis.png", plt)
    onset = f.ramp("onset")[done]
    decay = f.ramp("decay")[done]
    fig, ax = plt.subplots(figsize=(7, 4))
    levels = np.unique(g)
    step = np.min(np.diff(levels)) if levels.size > 1 else 0.1
    bins = np.concatenate([levels - step / 2, [levels[-1] + step / 2]])
    for val, name, c in ((onset, "onset", "C3"), (decay, "decay", "C0")):
        v = val[np.isfinite(val)]
        lab = f"{name}: {v.size}/{val.size} members"
        if v.size:
            lab += f", mean {v.mean():.3f}, sd {v.std(ddof=1) if v.size > 1 else 0.0:.3f}"
        ax.hist(v, bins=bins, color=c, alpha=0.6, label=lab)
    ax.set_xlabel("Gamma")
    ax.set_ylabel("members")
    ax.set_title("onset Gamma (up) and decay Gamma (down)", fontsize=9)
    ax.legend(fontsize=8)
    p2 = save_figure(fig, out / "onset_decay.png", plt)
    return [p1, p2]


def plot_surface(f, i, out: Path) -> Path | None:
    """Radial members: the last two stroboscopic profiles (or the final state) as surfaces of revolution."""
    if f.geometry(i) != "radial":
        return None

    r, n = positions(f, i)
    last = last_two_snapshots(f, i, n)
    if last is not None:
        (ha, pa), (hb, pb) = last
        return radial_pair(r, ha, hb, out / "surface.png", labels=(f"period {pa + 1}", f"period {pb + 1}"),
                           title="h(r) as a surface of revolution: " + member_label(f, i))
    if f.has_final:
        hf = f.final_h(i)[:n]
        if np.isfinite(hf).all():
            return surface_of_revolution(r, hf, out / "surface.png", title="final h(r): " + member_label(f, i))
    return None


def plot_file(path, outdir=None, *, member: int | None = None, x: str | None = None, y: str | None = None,
              branches=()) -> list:
    """Write the figures of one output file into `outdir`; return their paths.

    `branches`: branch files (``vibsand continue``) whose bifurcations are marked on the map."""

    brs = [read_branch(b) for b in branches]
    f = _open(path)
    try:
        m = f.rows
        if member is not None and not (0 <= member < m):
            raise InputError("--member", member, f"allowed range is [0, {m - 1}]")
        done = f.done()
        if not done.any():
            raise InputError("file", str(path), "has no finished member yet (run or resume it first)")
        if brs:
            if np.unique(f.points()).size < 2:
                raise InputError("--branch", brs[0]["path"], f"{path} has no parameter map to mark it on")
            xs, ys = _map_axes(f, x, y)
            for br in brs:  # before any figure is drawn
                if br["param"] not in (xs, ys):
                    raise InputError("--branch", br["path"], f"continues {br['param']}, which is not an axis of "
                                     f"the map ({xs} x {ys}); choose the axes with --x/--y")
        out = Path(outdir) if outdir is not None else Path(path).with_name(Path(path).stem + "-plots")
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise InputError("-o", str(out), f"cannot create the directory: {e.strerror or e}") from None
        plt = _mpl()
        i = _pick_member(f) if member is None else member

        def over(ax, xn, yn):  # a state-seeded map marks its state; --branch adds the bifurcations
            mark_state(ax, f, xn, yn)
            overlay_branches(ax, brs, xn, yn)
        paths = [plot_amplitude(f, i, out, plt), plot_spacetime(f, i, out, plt), plot_profiles(f, i, out, plt),
                 plot_surface(f, i, out), plot_oscillon(f, i, out, plt), plot_map(f, out, plt, x, y, over),
                 plot_basin(f, out, plt)]
        paths += plot_ramp(f, out, plt)
        return [p for p in paths if p is not None]
    finally:
        f.close()
