"""Figs. 5 and 6 of the paper, and beyond it the same setup in an axisymmetric layer: one layer at the
paper's oscillon parameters run and classified like every scan member (:func:`run_oscillon`), the first
periods resolved in time by the NumPy reference (:func:`resolve_two_periods`), the linear theory of the
flat layer (:func:`flat_layer_linear`), the full mode's initial-condition search (:func:`ic_search`), and
the figures drawn from them (:func:`oscillon_figures`).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from vibsand.kernels.observe import OBS
from vibsand.scan.paper import (
    OSCILLON,
    OSCILLON_IC,
    PLANAR_CELLS,
    PLANAR_LENGTH,
    RADIAL_CELLS,
    RADIAL_RADIUS,
    SEARCH,
    TWO_PI,
    _num,
    _plt,
)
from vibsand.scan.verdict import VERDICTS, Thresholds, classify
from vibsand.sim.params import ParamTable
from vibsand.sim.reference import ReferenceLayer
from vibsand.sim.solver import DT_FLOOR_FRACTION, Effects, Ensemble
from vibsand.theory import ball, linear
from vibsand.theory.drive import window_events
from vibsand.vocabulary import EV_KICK, EV_TAKEOFF

__all__ = ["run_oscillon", "decay_factor", "flat_layer_linear", "resolve_two_periods", "ic_search",
           "oscillon_figures", "fig5", "fig6"]


# ------------------------------------------------------------------------------ Fig. 5, 6
def _oscillon_params(geometry: str, ic: dict, m: int = 1):
    base = dict(OSCILLON, length=PLANAR_LENGTH if geometry == "planar" else RADIAL_RADIUS)
    cols = {k: np.full(m, v, dtype=np.float64) for k, v in base.items()}
    for k, v in ic.items():
        cols[k] = np.broadcast_to(np.asarray(v, dtype=np.float64), (m,)).copy()
    return ParamTable(cols)


def _effects(geometry: str):
    if geometry == "planar":
        return Effects.oscillon(geometry="planar", boundary="periodic")
    return Effects.oscillon(geometry="radial", boundary="wall")


def _cells(geometry: str) -> int:
    return PLANAR_CELLS if geometry == "planar" else RADIAL_CELLS


def run_oscillon(geometry: str, periods: int, ic: dict | None = None, *, resolve_start: int | None = 0,
                 per_period: int = 24, launch: int = 25) -> dict:
    """One layer at the paper's oscillon parameters, classified like every scan member.

    Returns the stroboscopic observables and snapshots (every period), the initial state, the
    verdict and its metrics over the last K = min(50, periods) periods, and -- if
    resolve_start is not None -- h resolved at ``per_period`` instants per period over the two
    drive periods from period ``resolve_start``, with the impact times.
    """
    ic = dict(OSCILLON_IC if ic is None else ic)
    params = _oscillon_params(geometry, ic)
    eff = _effects(geometry)
    n = _cells(geometry)
    ens = Ensemble(params, effects=eff, n_cells=n, precision="float64", ic="oscillon")
    h_init, v_init = ens.state()
    obs, snaps, resolved = [], [], None
    status = np.zeros(1, dtype=np.int32)

    def run(k):
        nonlocal status
        if k > 0:
            w = ens.run(k, periods_per_launch=launch, snapshot_every=1)
            obs.append(w.obs)
            snaps.append(w.snap_h)
            status = w.status

    if resolve_start is not None:
        r0 = int(min(max(resolve_start, 0), max(periods - 2, 0)))
        run(r0)
        h, v = ens.state()
        resolved = resolve_two_periods(params, eff, n, h[0], v[0], r0, per_period, ens.schedule)
        run(periods - r0)
    else:
        run(periods)
    obs = np.concatenate(obs, axis=1)
    snap = np.concatenate(snaps, axis=1)[0]
    thr = Thresholds()
    K = min(thr.last, periods)
    code, met = classify(obs[:, -K:], status, params["length"], thr, radial=geometry == "radial")
    amp = obs[0, :, OBS["amp"]]
    res = {
        "geometry": geometry, "cells": n, "length": float(params["length"][0]), "periods": periods, "ic": ic,
        "verdict": VERDICTS[int(code[0])], "metrics": {k2: _num(v[0]) for k2, v in met.items()},
        "window": K, "thresholds": thr.as_dict(), "amp": amp, "obs": obs[0], "snap_h": snap,
        "h_init": h_init[0], "v_init": v_init[0], "status": int(status[0]),
        "amp_end": float(amp[-1]), "amp_first": float(amp[0]), "amp_peak": float(np.nanmax(amp)),
        "d1_end": float(obs[0, -1, OBS["d1"]]), "d2_end": float(obs[0, -1, OBS["d2"]]),
        "extent_end": float(obs[0, -1, OBS["extent"]]), "resolved": resolved,
        "mass_drift": float(np.nanmax(np.abs(obs[0, :, OBS["mass"]] / obs[0, 0, OBS["mass"]] - 1.0))),
    }
    if resolved is not None:
        # the reference's h at the end of its two periods against the solver's snapshot there
        j = resolved["p0"] + 1
        res["resolved_vs_solver"] = float(np.max(np.abs(resolved["h"][-1] - snap[j])))
    res["decay_factor"] = decay_factor(amp, thr.flat_amp)
    res["linear"] = flat_layer_linear(geometry, res["length"], n)
    # when the amplitude first falls below the flat threshold (and stays below)
    below = amp < thr.flat_amp
    tail = np.flatnonzero(~below)
    res["flat_from_period"] = (int(tail[-1]) + 2 if tail.size else 1) if below[-1] else None
    return res


def decay_factor(amp, flat_amp: float, floor: float = 1e-11):
    """Measured change of the amplitude per period, exp(slope of log amp), over the final
    stretch where flat_amp > amp > floor (above float64's round-off); None if too short."""
    amp = np.asarray(amp, dtype=np.float64)
    ok = np.isfinite(amp) & (amp < flat_amp) & (amp > floor)
    if not ok[-1] and not ok.any():
        return None
    end = int(np.flatnonzero(ok)[-1])
    start = end
    while start > 0 and ok[start - 1]:
        start -= 1
    if end - start < 5:
        return None
    k = np.arange(start, end + 1)
    slope = np.polyfit(k, np.log(amp[start:end + 1]), 1)[0]
    return float(np.exp(slope))


def flat_layer_linear(geometry: str, length: float, n: int) -> dict:
    """Linear theory of the flat layer at the oscillon parameters (h = 1, v = 0, h_x = 0).

    There B = B0 (1 + B1), D1 = D1_0, D2 = D2_0 (1 + eta); one kick v0 = f(Gamma)/omega per
    period (the contact phase is dropped, as in the theory). The dominant Floquet multiplier
    over the modes the domain holds (planar periodic: q = 2 pi k / L; radial with a wall:
    J0(q r) with J1(q R) = 0) and the critical Gamma of the flat layer.
    """
    from scipy.special import jn_zeros

    p = OSCILLON
    B, D1, D2 = p["B0"] * (1 + p["B1"]), p["D1"], p["D2"] * (1 + p["eta"])
    T = TWO_PI / p["omega"]
    v0 = float(ball.impact_speed(p["gamma"])) / p["omega"]
    kmax = n // 2
    q = TWO_PI * np.arange(1, kmax + 1) / length if geometry == "planar" else jn_zeros(1, kmax) / length
    s = np.asarray(linear.dominant_multiplier(q, v0, B, D1, D2, T))
    i = int(np.argmax(np.abs(s)))
    c = linear.critical(B=B, D1=D1, D2=D2, omega=p["omega"])
    return {"B": B, "D1": D1, "D2": D2, "v0": v0, "q_dominant": float(q[i]), "s_dominant": float(s[i].real),
            "s_dominant_imag": float(s[i].imag), "abs_s": float(abs(s[i])), "gamma_c_flat": _num(c.Gamma_c),
            "f_c_flat": c.f_c}


def resolve_two_periods(params, eff, n, h, v, p0: int, per_period: int, schedule) -> dict:
    """h at per_period instants of each of the two periods [p0, p0 + 2), by the NumPy reference.

    The reference mirrors the kernel's scheme term by term (float64), so this is the solver's
    trajectory sampled within the period; the extra output instants split some time steps, so
    the two differ by the time-discretisation error (printed: about 1e-8 after two periods).
    """
    row = {k: float(params[k][0]) for k in params.columns}
    lay = ReferenceLayer(row, eff, n)
    T = TWO_PI / row["omega"]
    t = p0 * T
    ev = window_events(schedule, p0, p0 + 2, strobe_phase=0.0, takeoffs=eff.contact)
    times_out = p0 * T + np.arange(1, 2 * per_period + 1) * (T / per_period)
    events = [(float(ev.t[0, e]), int(ev.kind[0, e]), float(ev.val[0, e])) for e in range(int(ev.count[0]))]
    events = [e for e in events if e[1] in (EV_KICK, EV_TAKEOFF)]
    marks = sorted([(tt, 0, 0.0) for tt in times_out] + events, key=lambda e: (e[0], e[1]))
    in_contact = bool(~schedule.in_flight(np.array([TWO_PI * p0]))[0])
    h = np.asarray(h, dtype=np.float64).copy()
    v = np.asarray(v, dtype=np.float64).copy()
    rows, kicks = [h.copy()], []
    for te, kind, val in marks:
        h, v, t, _ = lay.step_to(h, v, t, te, in_contact, DT_FLOOR_FRACTION * T)
        if kind == EV_KICK:
            v = lay.kick(h, v, val)
            in_contact = True
            kicks.append(te / T)
        elif kind == EV_TAKEOFF:
            in_contact = False
        else:
            rows.append(h.copy())
    return {"t": np.concatenate([[p0], times_out / T]), "h": np.array(rows), "kicks": kicks, "p0": p0}


def _x(res):
    n, length = res["cells"], res["length"]
    return (np.arange(n) + 0.5) * (length / n)


def _verdict_line(res) -> str:
    m = res["metrics"]
    if res["verdict"] == "oscillon":
        head = "an oscillon (localized, period-2, steady)"
    elif res["verdict"] == "flat":
        head = "no oscillon formed: the layer relaxes to flat"
    else:
        head = f"no oscillon formed: verdict '{res['verdict']}'"
    return (f"{head}; end amplitude {res['amp_end']:.2e}, d2/d1 = {_g(m['p2_ratio'])}, "
            f"extent {_g(m['extent_frac'], '.2f')} of the domain")


def _g(x, fmt: str = ".3g") -> str:
    return "n/a" if x is None or not math.isfinite(x) else format(x, fmt)


def _describe(res, say, name: str) -> None:
    m = res["metrics"]
    ic = res["ic"]
    thr = res["thresholds"]
    say(f"  {name}: {res['geometry']}, {res['cells']} cells, {'L' if res['geometry'] == 'planar' else 'R'} = "
        f"{res['length']:g}, {res['periods']} periods; IC ic_amp = {ic['ic_amp']:g}, ic_width = {ic['ic_width']:g}, "
        f"ic_depth = {ic['ic_depth']:g}")
    say(f"    verdict (last {res['window']} periods): {res['verdict'].upper()}  -- {_verdict_line(res)}")
    say(f"    amplitude: first period {res['amp_first']:.4g}, peak {res['amp_peak']:.4g}, end {res['amp_end']:.3e}"
        + (f"; below the flat threshold {thr['flat_amp']:g} from period {res['flat_from_period']} on"
           if res["flat_from_period"] is not None else ""))
    say(f"    period-2 signature: d1 = rms(h(t)-h(t-T)) = {res['d1_end']:.3e}, d2 = rms(h(t)-h(t-2T)) = "
        f"{res['d2_end']:.3e} at the end; median d2/d1 = {_g(m['p2_ratio'], '.4g')} (period-2 needs < "
        f"{thr['period2_ratio']:g} with d1 > {thr['d1_min']:g})")
    say(f"    localization: excited extent {_g(m['extent_frac'], '.3f')} of the domain (localized needs < "
        f"{thr['extent_fraction']:g}), regions {_g(m['n_regions'], '.0f')}, steadiness {_g(m['steadiness'])}; "
        f"mass drift {res['mass_drift']:.1e}")
    lin = res["linear"]
    gc = "unreachable by the period-1 drive" if lin["gamma_c_flat"] is None else f"{lin['gamma_c_flat']:.4f}"
    say(f"    decay: measured amplitude factor per period {_g(res['decay_factor'], '.4f')}; linear theory of the "
        f"flat layer (B = {lin['B']:g}, D1 = {lin['D1']:g}, D2 = {lin['D2']:g}, v0 = {lin['v0']:.4g}): dominant "
        f"multiplier s = {lin['s_dominant']:+.4f} at q = {lin['q_dominant']:.4g} (|s| < 1: stable; s > 0: "
        f"monotone, not subharmonic), Gamma_c of the flat layer {gc}")


def _summary(res) -> dict:
    keep = ("resolved_vs_solver",) if res.get("resolved_vs_solver") is not None else ()
    keep += ("geometry", "cells", "length", "periods", "ic", "verdict", "metrics", "window", "status", "amp_end",
            "amp_first", "amp_peak", "d1_end", "d2_end", "extent_end", "flat_from_period", "mass_drift",
            "decay_factor", "linear")
    out = {k: res[k] for k in keep}
    out["thresholds"] = res["thresholds"]
    out["oscillon_formed"] = res["verdict"] == "oscillon"
    return out


def fig5(out: Path, res: dict, say, extra: dict | None = None, fname: str = "fig5.png", label: str = "Fig. 5") -> None:
    """(a) the initial condition and the first two periods, (b) the last two consecutive periods
    as deviations from the mean height (the two phases of a period-2 motion), (c) amplitude,
    d1 and d2 over the run; (d) with `extra`: the best member of the IC search."""
    plt = _plt()
    x = _x(res)
    snap = res["snap_h"]
    P = res["periods"]
    ncol = 4 if extra is not None else 3
    fig, axes = plt.subplots(1, ncol, figsize=(4.6 * ncol, 4.4), constrained_layout=True)
    a0, a1, a2 = axes[0], axes[1], axes[2]
    xl = "r / h0" if res["geometry"] == "radial" else "x / h0"
    a0.plot(x, res["h_init"], color="0.5", lw=1, label="initial condition (t = 0)")
    a0.plot(x, snap[0], color="C3", lw=1.2, label="t = T")
    if P >= 2:
        a0.plot(x, snap[1], color="C0", lw=1.2, label="t = 2T")
    a0.set_xlabel(xl)
    a0.set_ylabel("h / h0 (stroboscopic, phase 0)")
    a0.set_title("start: the transient", fontsize=9)
    a0.legend(fontsize=7.5)
    hb = 0.5 * (snap[-2] + snap[-1])
    mean = float(np.mean(hb)) if res["geometry"] == "planar" else float(np.sum(hb * x) / np.sum(x))
    a1.plot(x, snap[-2] - mean, color="C3", lw=1.4, label=f"t = {P - 1} T")
    a1.plot(x, snap[-1] - mean, color="C0", lw=1.4, label=f"t = {P} T")
    a1.plot(x, hb - mean, "k--", lw=0.8, label="mean of the two")
    a1.set_xlabel(xl)
    a1.set_ylabel(f"h - {mean:.4f}  [h0]")
    a1.set_title(f"the last two consecutive periods (amplitude {res['amp_end']:.2g})", fontsize=9)
    a1.legend(fontsize=7.5)
    a1.ticklabel_format(axis="y", style="sci", scilimits=(-2, 2))
    k = np.arange(1, P + 1)
    a2.semilogy(k, np.maximum(res["amp"], 1e-16), color="k", lw=1.2, label="amplitude max h - min h")
    a2.semilogy(k, np.maximum(res["obs"][:, 5], 1e-16), color="C1", lw=0.8, label="d1 = rms(h(t) - h(t-T))")
    a2.semilogy(k, np.maximum(res["obs"][:, 6], 1e-16), color="C2", lw=0.8, label="d2 = rms(h(t) - h(t-2T))")
    a2.axhline(res["thresholds"]["flat_amp"], color="k", ls=":", lw=0.8, label="flat threshold")
    a2.axvspan(P - res["window"] + 0.5, P + 0.5, color="0.9", lw=0, label="verdict window")
    a2.set_xlabel("drive period")
    a2.set_title(f"verdict: {res['verdict']}; median d2/d1 = {_g(res['metrics']['p2_ratio'])}", fontsize=9)
    a2.legend(fontsize=7.5)
    if extra is not None:
        a3 = axes[3]
        xe = _x(extra)
        se = extra["snap_h"]
        a3.plot(xe, se[-2], color="C3", lw=1.4, label=f"t = {extra['periods'] - 1} T")
        a3.plot(xe, se[-1], color="C0", lw=1.4, label=f"t = {extra['periods']} T")
        ic = extra["ic"]
        a3.set_title(f"IC search: {extra['verdict']} at ic_amp {ic['ic_amp']:g}, width {ic['ic_width']:g}, "
                     f"depth {ic['ic_depth']:g}", fontsize=8)
        a3.set_xlabel(xl)
        a3.legend(fontsize=7.5)
    geo = "axisymmetric (radial)" if res["geometry"] == "radial" else "one-dimensional (planar)"
    fig.suptitle(f"{label}: the paper's oscillon setup, {geo}: $\\Gamma$ = 2.5, $\\omega$ = 1.6, D1 = 0.376 h, "
                 f"D2 = 0.08 h (1 + 6 exp(-(v/0.4)$^2$)), B = 0.1 (1 + 19 exp(-(h_x/0.2)$^2$))\n"
                 f"{_verdict_line(res)}", fontsize=9)
    fig.savefig(out / fname, dpi=110)
    plt.close(fig)


def fig6(out: Path, res: dict, say, fname: str = "fig6.png", label: str = "Fig. 6") -> None:
    """(a) stroboscopic space-time diagram of h - mean(h); (b) h within two drive periods."""
    plt = _plt()
    x = _x(res)
    snap = np.vstack([res["h_init"][None, :], res["snap_h"]])
    P = res["periods"]
    show = min(P, 60)
    dev = snap[: show + 1] - snap[: show + 1].mean(axis=1, keepdims=True)
    lim = float(np.nanmax(np.abs(dev[1:]))) if show >= 1 else float(np.nanmax(np.abs(dev)))
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 5.4), constrained_layout=True)
    dx = x[1] - x[0]
    im = a1.imshow(dev, origin="lower", aspect="auto", cmap="RdBu_r", interpolation="nearest", vmin=-lim, vmax=lim,
                   extent=[x[0] - dx / 2, x[-1] + dx / 2, -0.5, show + 0.5])
    fig.colorbar(im, ax=a1, label="h - mean h  [h0]")
    a1.set_xlabel("r / h0" if res["geometry"] == "radial" else "x / h0")
    a1.set_ylabel("t / T (stroboscopic, phase 0)")
    a1.set_title(f"stroboscopic, periods 0-{show} (colours span t >= T; t = 0 saturates)", fontsize=9)
    rv = res["resolved"]
    if rv is not None:
        hh = rv["h"]
        span = float(np.nanmax(hh) - np.nanmin(hh))
        dt = rv["t"][1] - rv["t"][0]
        scale = 6 * dt / max(span, 1e-12)
        for tt, row in zip(rv["t"], hh):
            near = any(0 <= tt - kk < dt for kk in rv["kicks"])
            a2.plot(x, tt + scale * (row - 1.0), color="C3" if near else "k", lw=0.9 if near else 0.6)
        for kk in rv["kicks"]:
            a2.axhline(kk, color="C3", ls=":", lw=0.7)
        a2.set_ylabel(f"t / T   (each curve: t / T + {scale:.2g} (h - 1))")
        a2.set_title(f"resolved in periods {rv['p0']}-{rv['p0'] + 2} ({len(rv['t']) // 2} per period); "
                     f"impacts: red", fontsize=9)
        a2.set_xlabel(a1.get_xlabel())
    fig.suptitle(f"{label}: space-time diagram of the paper's oscillon setup ({res['geometry']})\n"
                 f"{_verdict_line(res)}", fontsize=9)
    fig.savefig(out / fname, dpi=110)
    plt.close(fig)


def ic_search(geometry: str, periods: int) -> dict:
    """Every combination of SEARCH in one ensemble; verdicts by the classifier."""
    import itertools

    rows = list(itertools.product(SEARCH["ic_amp"], SEARCH["ic_width"], SEARCH["ic_depth"]))
    m = len(rows)
    ic = {"ic_amp": [r[0] for r in rows], "ic_width": [r[1] for r in rows], "ic_depth": [r[2] for r in rows],
          "ic_center": 0.5, "noise": 0.0}
    params = _oscillon_params(geometry, ic, m)
    ens = Ensemble(params, effects=_effects(geometry), n_cells=_cells(geometry), precision="float64", ic="oscillon")
    w = ens.run(periods, periods_per_launch=25)
    obs = w.obs
    thr = Thresholds()
    K = min(thr.last, periods)
    code, met = classify(obs[:, -K:], w.status, params["length"], thr, radial=geometry == "radial")
    names = [VERDICTS[int(c)] for c in code]
    amp_end = obs[:, -1, OBS["amp"]]
    counts = {v: names.count(v) for v in VERDICTS if names.count(v)}
    best = int(np.nanargmax(np.where(np.isfinite(amp_end), amp_end, -np.inf)))
    osc = [i for i, v in enumerate(names) if v == "oscillon"]
    return {"geometry": geometry, "periods": periods, "members": m, "counts": counts,
            "oscillons": [dict(zip(("ic_amp", "ic_width", "ic_depth"), rows[i])) for i in osc],
            "largest_end_amplitude": float(amp_end[best]),
            "largest_end_amplitude_ic": dict(zip(("ic_amp", "ic_width", "ic_depth"), rows[best])),
            "max_amp_first_period": float(np.nanmax(obs[:, 0, OBS["amp"]]))}


def _search_best(geometry: str, found: dict, periods: int, say, res: dict) -> dict | None:
    """The run from the first oscillon the IC search `found` in `geometry` (described, and summarised into
    res["<geometry>_search_best"]); None where the search found none."""
    if not found.get(geometry, {}).get("oscillons"):
        return None
    ic = dict(OSCILLON_IC, **found[geometry]["oscillons"][0])
    best = run_oscillon(geometry, periods, ic, resolve_start=None)
    _describe(best, say, f"{geometry}, best of the search")
    res[f"{geometry}_search_best"] = _summary(best)
    return best


def oscillon_figures(out: Path, quick: bool, say) -> dict:
    """Figs. 5 and 6: the paper's oscillon setup, planar and radial, run and described."""
    periods = 60 if quick else 200
    res = {}
    say(f"Fig. 5, 6  the paper's oscillon setup (Gamma 2.5, omega 1.6, every effect), float64, {periods} periods")
    planar = run_oscillon("planar", periods, resolve_start=0)
    _describe(planar, say, "planar")
    if planar.get("resolved_vs_solver") is not None:
        say(f"    fig. 6's resolved periods (NumPy reference from the solver's state) end "
            f"{planar['resolved_vs_solver']:.1e} from the solver's own snapshot at t = 2T (max |dh|)")
    res["planar"] = _summary(planar)
    extra = {}
    if not quick:
        from concurrent.futures import ThreadPoolExecutor

        # the two geometries concurrently (Warp's CPU launches release the GIL: one core each)
        with ThreadPoolExecutor(max_workers=2) as pool:
            futs = {geo: pool.submit(ic_search, geo, periods) for geo in ("planar", "radial")}
            found = {geo: f.result() for geo, f in futs.items()}
        for geo in ("planar", "radial"):
            s = found[geo]
            extra[geo] = s
            say(f"  IC search ({geo}, {s['members']} members: ic_amp {SEARCH['ic_amp']} x ic_width "
                f"{SEARCH['ic_width']} x ic_depth {SEARCH['ic_depth']}, {periods} periods): "
                + ", ".join(f"{k} {v}" for k, v in s["counts"].items())
                + f"; largest amplitude after period 1: {s['max_amp_first_period']:.3g}, at the end: "
                f"{s['largest_end_amplitude']:.2e} (at {s['largest_end_amplitude_ic']})")
            if s["oscillons"]:
                say(f"    OSCILLON found at: {s['oscillons']}")
        res["search"] = extra
    best_planar = _search_best("planar", extra, periods, say, res)
    fig5(out, planar, say, extra=best_planar)
    fig6(out, planar, say)
    say("  -> fig5.png (last two periods + amplitude), fig6.png (space-time: stroboscopic and within periods 0-2)")
    say(f"Beyond the paper: the same setup in an axisymmetric layer (R = {RADIAL_RADIUS:g}, {RADIAL_CELLS} cells)")
    radial = run_oscillon("radial", periods, resolve_start=None)
    _describe(radial, say, "radial")
    res["radial"] = _summary(radial)
    best_radial = _search_best("radial", extra, periods, say, res)
    fig5(out, radial, say, extra=best_radial, fname="fig_radial.png", label="Beyond the paper")
    say("  -> fig_radial.png")
    return res
