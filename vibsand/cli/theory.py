"""`vibsand theory`: the inelastic-ball drive and the linear Floquet theory, on the CPU.

Sub-commands: bounce, critical, neutral, floquet. Text by default, JSON with --json. The library is
reached through lazy modules (``vibsand._lazy``), imported when a command runs: `vibsand --help`
imports this module and loads none of it; numpy comes with the first command that computes.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from vibsand.cli.libs import ball, linear, runner, validate, viz_ball
from vibsand.errors import InputError, check_choice, check_range
from vibsand.viz.backend import pyplot

__all__ = ["register"]


def register(subparsers) -> None:
    """Add the `theory` command and its subcommands to `subparsers`."""
    p = subparsers.add_parser("theory", help="inelastic-ball drive and linear Floquet theory (CPU, fast)",
                              description="The drive f(Gamma) and the linear theory of the flat layer.")
    sub = p.add_subparsers(dest="theory_command", metavar="THEORY_COMMAND")
    sub.required = True

    b = sub.add_parser("bounce", help="the ball's attractor at one Gamma, or f(Gamma) as a picture",
                       description="Attractor of the completely inelastic ball: take-off and landing phases "
                                   "(rad, phi = omega t) and impact speeds f (units g/omega_bar; kick v0 = f/omega).")
    b.add_argument("--gamma", type=float, help="plate acceleration Gamma = A omega^2 / g, in [0, 8]")
    b.add_argument("--plot", metavar="FILE.png", help="draw f over Gamma (all impact speeds of each attractor)")
    b.add_argument("--gamma-min", type=float, default=0.8, help="plot range start (default 0.8)")
    b.add_argument("--gamma-max", type=float, default=8.0, help="plot range end (default 8)")
    b.add_argument("--n", type=int, default=2000, help="Gammas in the plot (default 2000)")
    b.add_argument("--seed", type=int, default=0, help="0: start at rest; other: seeded initial phase")
    b.add_argument("--max-period", type=int, default=64,
                   help="longest cycle searched, in drive periods (default 64); longer ones are sampled")
    b.add_argument("--json", action="store_true", help="print JSON")
    b.set_defaults(func=_bounce)

    c = sub.add_parser("critical", help="critical wavenumber, kick and Gamma_c",
                       description="Minimum of the neutral curve (e:neutral) and Gamma_c from f(Gamma_c) = v0_c omega.")
    _coef_args(c)
    c.add_argument("--json", action="store_true", help="print JSON")
    c.set_defaults(func=_critical)

    n = sub.add_parser("neutral", help="the neutral curve v0_c(q) and Gamma_c(q)",
                       description="Neutral curve v0_c(q) (dominant multiplier s = -1) and the Gamma_c(q) "
                                   "it needs where the period-1 drive reaches it.")
    _coef_args(n)
    n.add_argument("--q-min", type=float, help="smallest q (default q_c / 8)")
    n.add_argument("--q-max", type=float, help="largest q (default 4 q_c)")
    n.add_argument("--n", type=int, default=200, help="number of q values (default 200)")
    n.add_argument("--plot", metavar="FILE.png", help="draw the neutral curve with the critical point")
    n.add_argument("--json", action="store_true", help="print JSON")
    n.set_defaults(func=_neutral)

    f = sub.add_parser("floquet", help="Floquet multipliers of one mode (optionally checked by simulation)",
                       description="Both multipliers s = rho +- sqrt(rho^2 - s1 s2) (eq13) of the mode exp(iqx) "
                                   "under one kick v0 per period T = 2 pi / omega.")
    f.add_argument("--q", type=float, required=True, help="wavenumber (units 1/h0), >= 0")
    f.add_argument("--v0", type=float, required=True, help="kick strength (units sqrt(g h0)), >= 0")
    _coef_args(f)
    f.add_argument("--simulate", action="store_true", help="also measure the dominant multiplier with the solver")
    f.add_argument("--geometry", default="planar", help="planar or radial (with --simulate)")
    f.add_argument("--device", default="cpu", help="Warp device for --simulate (default cpu)")
    f.add_argument("--json", action="store_true", help="print JSON")
    f.set_defaults(func=_floquet)


def _coef_args(p) -> None:
    p.add_argument("--B", "--B0", dest="B", type=float, required=True,
                   help="bottom friction B >= 0 [1/tau]: a scene's B0 (the linear theory of the flat layer has no "
                        "repose term, so B1 and kappa do not enter; --B0 is the same option)")
    p.add_argument("--D1", type=float, required=True,
                   help="height diffusion D1 > 0 [h0^2/tau] (a scene's D1; constant: h = 1 in the flat layer)")
    p.add_argument("--D2", type=float, required=True,
                   help="viscosity D2 > 0 [h0^2/tau] (a scene's D2; with fluidization on, a layer at rest has "
                        "D2 (1 + eta))")
    p.add_argument("--omega", type=float, required=True, help="dimensionless frequency omega > 0 (w sqrt(h0/g))")


#: units of the fields of the theory commands' JSON (docs/model.md, "Units"); "1": dimensionless
UNITS = {
    "gamma": "1", "Gamma_c": "1", "period": "drive periods", "span": "drive periods", "n_flights": "1",
    "impact_speeds": "g/omega_bar", "f_mean": "g/omega_bar", "f": "g/omega_bar", "f_c": "g/omega_bar",
    "takeoff_phases": "rad", "landing_phases": "rad",
    "q": "1/h0", "q_c": "1/h0", "Q2_c": "1", "wavelength": "h0", "v0": "sqrt(g h0)", "v0_c": "sqrt(g h0)",
    "v0_neutral": "sqrt(g h0)", "beta": "1", "delta": "1", "B": "1/tau", "D1": "h0^2/tau", "D2": "h0^2/tau",
    "omega": "1", "T": "tau", "s": "1", "dominant": "1", "abs_dominant": "1", "s_simulated": "1",
    "rel_error": "1",
}


def _with_units(obj):
    """A JSON object with a "units" entry naming the unit of each of its numeric fields (nested too)."""
    if not isinstance(obj, dict):
        return obj
    out = {k: _with_units(v) for k, v in obj.items()}
    units = {k: UNITS[k] for k in obj if k in UNITS}
    if units:
        out["units"] = units
    return out


def _dump(obj) -> None:
    print(json.dumps(_with_units(obj), indent=2, allow_nan=False))


def _num(x):
    """JSON-safe float (None for NaN / inf)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


# ------------------------------------------------------------------------------------- bounce

def _bounce(args) -> int:
    if args.gamma is None and args.plot is None:
        raise InputError("gamma", None, "give --gamma G (one attractor) or --plot FILE.png (f over Gamma)")
    if args.plot is not None:
        _bounce_plot(args)
    if args.gamma is None:
        return 0
    g = check_range("gamma", args.gamma, 0.0, ball.GAMMA_MAX)
    att = ball.attractor([g], seed=args.seed, max_period=args.max_period)
    m = att.member(0)
    if args.json:
        _dump(m)
        return 0
    n = m["n_flights"]
    if n == 0:
        print(f"Gamma = {g:g}: the plate never accelerates downwards faster than g; the ball never leaves it (f = 0).")
        return 0
    if m["chaotic"]:
        head = (f"Gamma = {g:g}: chaotic (no cycle of at most {args.max_period} drive periods); seeded sample of "
                f"{n} flights over {m['span']} drive periods")
    else:
        head = f"Gamma = {g:g}: period {m['period']} ({n} flight{'s' if n != 1 else ''} per cycle)"
    print(head)
    print(f"  {'flight':>6s}  {'take-off [rad]':>14s}  {'landing [rad]':>14s}  {'f [g/omega]':>12s}  contact after [rad]")
    take, land, f = m["takeoff_phases"], m["landing_phases"], m["impact_speeds"]
    end = take[0] + 2 * math.pi * m["span"]
    show = range(n) if n <= 24 else list(range(12)) + [None] + list(range(n - 4, n))
    for k in show:
        if k is None:
            print("     ...")
            continue
        nxt = take[k + 1] if k + 1 < n else end
        print(f"  {k + 1:>6d}  {take[k]:>14.8f}  {land[k]:>14.8f}  {f[k]:>12.8f}  {nxt - land[k]:.6f}")
    print(f"f_mean = {m['f_mean']:.10g} (mean over the impacts; the layer's kicks are v0 = f / omega)")
    return 0


def _bounce_plot(args) -> None:
    lo = check_range("gamma_min", args.gamma_min, 0.0, ball.GAMMA_MAX)
    hi = check_range("gamma_max", args.gamma_max, 0.0, ball.GAMMA_MAX)
    if hi <= lo:
        raise InputError("gamma_max", hi, f"must be larger than gamma_min = {lo:g}")
    n = int(check_range("n", args.n, 2, 200000))
    path = _png("plot", args.plot)
    fig = viz_ball.bounce_figure(lo, hi, n, seed=args.seed)
    fig.savefig(path, dpi=150)
    print(f"wrote {path}", file=sys.stderr)


def _png(field, path):
    if not str(path).lower().endswith(".png"):
        raise InputError(field, path, "must be a .png file name")
    parent = Path(path).parent
    if not parent.is_dir():
        raise InputError(field, path, f"cannot be written: {parent} is not an existing directory")
    if Path(path).is_dir():
        raise InputError(field, path, "is a directory")
    return path


# ------------------------------------------------------------------------------------ critical

def _critical_dict(c) -> dict:
    return {
        "q_c": c.q_c, "Q2_c": c.Q2_c, "v0_c": c.v0_c, "f_c": c.f_c,
        "Gamma_c": _num(c.Gamma_c), "reason": c.reason, "wavelength": c.wavelength,
        "beta": c.beta, "delta": c.delta, "B": c.B, "D1": c.D1, "D2": c.D2, "omega": c.omega,
    }


def _critical_of(args):
    import numpy as np

    with np.errstate(over="ignore"):  # extreme B T: an overflow in a branch np.where discards
        return linear.critical(B=args.B, D1=args.D1, D2=args.D2, omega=args.omega)


def _critical(args) -> int:
    c = _critical_of(args)
    if args.json:
        _dump(_critical_dict(c))
        return 0
    print(f"B = {c.B:g}, D1 = {c.D1:g}, D2 = {c.D2:g}, omega = {c.omega:g}  (beta = B T = {c.beta:.6g}, "
          f"delta = D2/D1 = {c.delta:.6g})")
    print(f"  Q_c^2 = D1 q_c^2 T  = {c.Q2_c:.12g}")
    print(f"  q_c                 = {c.q_c:.12g}  [1/h0]")
    print(f"  wavelength 2 pi/q_c = {c.wavelength:.12g}  [h0]")
    print(f"  v0_c                = {c.v0_c:.12g}  [sqrt(g h0)]")
    print(f"  f_c = v0_c omega    = {c.f_c:.12g}  [g/omega_bar]")
    if c.Gamma_c is None:
        print("  Gamma_c             = unreachable")
        print(f"  reason: {c.reason}")
    else:
        print(f"  Gamma_c             = {c.Gamma_c:.12g}")
    return 0


# ------------------------------------------------------------------------------------- neutral

def _neutral(args) -> int:
    import numpy as np

    c = _critical_of(args)
    qmin = c.q_c / 8 if args.q_min is None else check_range("q_min", args.q_min, 0.0, None, lo_open=True)
    qmax = 4 * c.q_c if args.q_max is None else check_range("q_max", args.q_max, 0.0, None, lo_open=True)
    if qmax <= qmin:
        raise InputError("q_max", qmax, f"must be larger than q_min = {qmin:g}")
    n = int(check_range("n", args.n, 2, 100000))
    q = np.geomspace(qmin, qmax, n)
    path = _png("plot", args.plot) if args.plot is not None else None
    with np.errstate(over="ignore", invalid="ignore"):  # extreme q: kicks overflow to inf = unreachable
        v0, f = linear.neutral_curve(q, B=c.B, D1=c.D1, D2=c.D2, omega=c.omega)
    gam = np.full(q.shape, np.nan)
    fin = np.isfinite(f)
    if fin.any():
        gam[fin] = linear.gamma_for_impact_speed(f[fin])
    if not np.isfinite(v0).any():
        raise InputError("q_min" if args.q_min is not None else "q_max", qmin if args.q_min is not None else qmax,
                         "no finite neutral kick in [q_min, q_max]: the range lies where v0_c overflows")
    if path is not None:
        fig = neutral_figure(q, v0, gam, c)
        fig.savefig(path, dpi=150)
        print(f"wrote {path}", file=sys.stderr)
    if args.json:
        _dump({"critical": _critical_dict(c), "q": q.tolist(), "v0_c": [_num(x) for x in v0],
               "f": [_num(x) for x in f], "Gamma_c": [_num(x) for x in gam]})
        return 0
    print(f"neutral curve for B = {c.B:g}, D1 = {c.D1:g}, D2 = {c.D2:g}, omega = {c.omega:g}")
    print(f"  {'q':>10s}  {'v0_c':>12s}  {'f = v0_c omega':>14s}  {'Gamma_c':>10s}")
    rows = np.unique(np.linspace(0, n - 1, min(n, 13)).round().astype(int))
    for i in rows:
        gs = "unreachable" if not np.isfinite(gam[i]) else f"{gam[i]:.6f}"
        print(f"  {q[i]:>10.5g}  {v0[i]:>12.6g}  {f[i]:>14.6g}  {gs:>10s}")
    gc = "unreachable" if c.Gamma_c is None else f"{c.Gamma_c:.6f}"
    print(f"minimum: q_c = {c.q_c:.6g}, v0_c = {c.v0_c:.6g}, f_c = {c.f_c:.6g}, Gamma_c = {gc}")
    return 0


def neutral_figure(q, v0, gam, c):
    """The neutral curve v0_c(q) and Gamma_c(q), with the critical point marked."""
    import numpy as np

    plt = pyplot()

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6.5), sharex=True, constrained_layout=True)
    a1.plot(q, v0, "-", color="k", lw=1.2)
    a1.fill_between(q, v0, np.nanmax(v0[np.isfinite(v0)]) * 1.05, color="tab:red", alpha=0.08, lw=0)
    a1.plot([c.q_c], [c.v0_c], "o", color="tab:red", ms=6,
            label=f"critical: $q_c$ = {c.q_c:.4g}, $v_0^c$ = {c.v0_c:.4g}")
    a1.text(0.02, 0.9, "unstable (s < -1)", transform=a1.transAxes, color="tab:red", fontsize=8)
    a1.axhline(2 * np.pi / c.omega, color="tab:blue", ls="--", lw=0.8,
               label=r"largest period-1 kick $2\pi/\omega$ (locked state)")
    a1.set_yscale("log")
    a1.set_ylabel(r"neutral kick $v_0^c(q)$ [$\sqrt{g h_0}$]")
    a1.legend(fontsize=8, loc="upper right")
    a1.set_title(f"B = {c.B:g}, D1 = {c.D1:.4g}, D2 = {c.D2:.4g}, $\\omega$ = {c.omega:g}  "
                 f"($\\beta$ = {c.beta:.3g}, $\\delta$ = {c.delta:.3g})", fontsize=9)
    ok = np.isfinite(gam)
    a2.plot(q[ok], gam[ok], "-", color="k", lw=1.2)
    if c.Gamma_c is not None:
        a2.plot([c.q_c], [c.Gamma_c], "o", color="tab:red", ms=6, label=f"$\\Gamma_c$ = {c.Gamma_c:.4f}")
        a2.legend(fontsize=8, loc="upper right")
    else:
        a2.text(0.5, 0.5, "critical point unreachable by the period-1 drive", transform=a2.transAxes,
                ha="center", fontsize=9, color="tab:red")
    a2.set_ylabel(r"$\Gamma_c(q)$ (from $f(\Gamma) = v_0^c \omega$)")
    a2.set_xlabel(r"wavenumber $q$ [$1/h_0$]")
    a2.set_xscale("log")
    return fig


# ------------------------------------------------------------------------------------- floquet

#: --simulate refuses modes that need more time steps than this for its one drive period (about
#: 1e5 steps/s for the two members on one CPU core: a couple of minutes)
SIMULATE_MAX_STEPS = 1e7
_SIM_CELLS = {"planar": 128, "radial": 256}   # vibsand.sim.validate.DEFAULT_CELLS
_J1_ZERO_2 = 7.015586669815619                # second zero of J1: the radial disk is this / q


def _simulate_cost(args, geometry: str, omega: float) -> None:
    """Refuse a --simulate whose one drive period would take hours (checked before any compute).

    The solver's step is safety / (2 c max(D1, D2)/dx^2 + (|v| + 1)/dx + B) (kernels/step.py, no
    effect switched on, c = 2 on the disk), dx = one wavelength (planar) or the disk radius
    divided by the cells.
    """
    if args.q <= 0:
        raise InputError("q", args.q, "allowed range is (0, inf] with --simulate (the mode needs a wavelength)")
    n = _SIM_CELLS[geometry]
    length = 2 * math.pi / args.q if geometry == "planar" else _J1_ZERO_2 / args.q
    inv_dx = n / length
    c = 1.0 if geometry == "planar" else 2.0
    rate = 2 * c * max(args.D1, args.D2) * inv_dx**2 + (abs(args.v0) + 1.0) * inv_dx + args.B
    steps = 2 * math.pi / omega * rate / 0.8
    if not steps <= SIMULATE_MAX_STEPS:
        # name the likeliest culprit: a long period, a stiff friction, a large diffusivity or a short mode
        if 2 * math.pi * rate / 0.8 <= SIMULATE_MAX_STEPS:
            field = "omega"
        elif args.B >= rate / 2:
            field = "B"
        elif max(args.D1, args.D2) >= args.q ** 2:
            field = "D1" if args.D1 >= args.D2 else "D2"
        else:
            field = "q"
        raise InputError(field, getattr(args, field), f"--simulate would need about {steps:.2g} time steps for one "
                         f"drive period (at most {SIMULATE_MAX_STEPS:.0g}: lower q, D1, D2 or B, or raise omega)")


def _pair(z) -> list:
    return [float(z.real), float(z.imag)]


def _floquet(args) -> int:
    import numpy as np

    geometry = check_choice("geometry", args.geometry, ("planar", "radial"))
    omega = check_range("omega", args.omega, 0.0, None, lo_open=True)
    T = 2 * math.pi / omega
    with np.errstate(over="ignore", invalid="ignore"):
        sp, sm = linear.multipliers(args.q, args.v0, args.B, args.D1, args.D2, T)
        v0c = float(linear.neutral_v0(args.q, args.B, args.D1, args.D2, T))
    if not all(math.isfinite(x) for x in (sp.real, sp.imag, sm.real, sm.imag)):
        # eq13 overflows in double precision: D1 q^2 T or the kick's square beyond ~1e308
        field, val = ("q", args.q) if not math.isfinite(args.D1 * args.q * args.q * T) else ("v0", args.v0)
        raise InputError(field, val, "too large: the Floquet multipliers overflow in double precision "
                         f"(q = {args.q:g}, v0 = {args.v0:g}, D1 q^2 T = {args.D1 * args.q * args.q * T:.3g})")
    dom = sp if abs(sp) >= abs(sm) else sm
    if args.simulate:
        _simulate_cost(args, geometry, omega)
    out = {
        "q": args.q, "v0": args.v0, "B": args.B, "D1": args.D1, "D2": args.D2, "omega": omega, "T": T,
        "s": [_pair(sp), _pair(sm)],
        "dominant": _pair(dom),
        "abs_dominant": float(abs(dom)),
        "unstable": bool(abs(dom) > 1.0),
        "v0_neutral": _num(v0c),
    }
    if args.simulate:
        try:
            simulate_floquet = validate.simulate_floquet
        except ImportError as e:
            print(f"vibsand: error: the Floquet simulator (vibsand.sim.validate.simulate_floquet) is not available: {e}",
                  file=sys.stderr)
            return 2
        runner.check_device(args.device, "--device")
        res = simulate_floquet(q=args.q, v0=args.v0, B=args.B, D1=args.D1, D2=args.D2, omega=omega,
                               geometry=geometry, device=args.device)
        s_sim = complex(res["s_simulated"])
        out["geometry"] = geometry
        out["device"] = args.device
        out["s_simulated"] = _pair(s_sim)
        out["rel_error"] = float(abs(s_sim - dom) / abs(dom) if abs(dom) > 0 else abs(s_sim))
        for k, v in res.items():
            if k not in out and k != "s_simulated":
                try:
                    json.dumps(v)
                    out[k] = v
                except (TypeError, ValueError):
                    pass
    if args.json:
        _dump(out)
        return 0
    print(f"mode q = {args.q:g}, kick v0 = {args.v0:g}, B = {args.B:g}, D1 = {args.D1:g}, D2 = {args.D2:g}, "
          f"omega = {omega:g} (T = {T:.6g})")
    for name, z in (("s+", sp), ("s-", sm)):
        print(f"  {name} = {z.real:+.12g} {z.imag:+.12g}i   |s| = {abs(z):.12g}")
    state = "unstable (subharmonic, s < -1)" if abs(dom) > 1 else "stable"
    print(f"  dominant s = {dom.real:+.12g} {dom.imag:+.12g}i: {state}; neutral kick at this q: v0_c = {v0c:.8g}")
    if args.simulate:
        z = complex(*out["s_simulated"])
        print(f"  simulated ({geometry}, {args.device}): s = {z.real:+.10g} {z.imag:+.10g}i, "
              f"relative error {out['rel_error']:.3g}")
    return 0
