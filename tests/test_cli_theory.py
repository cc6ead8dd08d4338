"""`vibsand theory ...`: JSON keys and values, plots, --simulate plumbing, clean errors, start-up time."""
from __future__ import annotations

import json
import math
import subprocess
import sys
import types

import pytest

from vibsand.cli import main as cli
from vibsand.theory import ball, linear

TWO_PI = 2 * math.pi
FIT = ["--B", "0.08", "--D1", "2.1", "--D2", "0.12", "--omega", "1"]


def _json(argv, capsys):
    assert cli.main(argv + ["--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_bounce_json_gives_the_attractor_cycle(capsys):
    out = _json(["theory", "bounce", "--gamma", "4.0"], capsys)
    for key in ("gamma", "period", "impact_speeds", "takeoff_phases", "landing_phases", "f_mean", "chaotic"):
        assert key in out
    at = ball.attractor([4.0])
    assert out["period"] == 2 and out["chaotic"] is False
    assert out["impact_speeds"] == pytest.approx(list(at.f[0, :2]), abs=1e-14)
    assert out["f_mean"] == pytest.approx(sum(out["impact_speeds"]) / 2)
    assert len(out["takeoff_phases"]) == len(out["landing_phases"]) == 2
    locked = _json(["theory", "bounce", "--gamma", "3.5"], capsys)
    assert locked["period"] == 1 and locked["impact_speeds"] == pytest.approx([TWO_PI], abs=1e-10)
    rest = _json(["theory", "bounce", "--gamma", "0.7"], capsys)
    assert rest["impact_speeds"] == [] and rest["f_mean"] == 0.0 and rest["period"] == 1


def test_bounce_json_period_is_null_when_no_cycle_is_found(capsys):
    out = _json(["theory", "bounce", "--gamma", "7.3", "--max-period", "2"], capsys)
    assert out["period"] is None and out["chaotic"] is True
    assert out["span"] >= 256 and len(out["impact_speeds"]) == out["n_flights"] > 100


def test_bounce_text_lists_the_flights(capsys):
    assert cli.main(["theory", "bounce", "--gamma", "2.5"]) == 0
    text = capsys.readouterr().out
    assert "period 1" in text and "f_mean" in text and "take-off" in text


def test_bounce_plot_writes_a_png(tmp_path, capsys):
    path = tmp_path / "bounce.png"
    assert cli.main(["theory", "bounce", "--plot", str(path), "--gamma-min", "1", "--gamma-max", "5", "--n", "300"]) == 0
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_critical_json_keys_and_values(capsys):
    out = _json(["theory", "critical"] + FIT, capsys)
    for key in ("q_c", "Q2_c", "v0_c", "f_c", "Gamma_c", "reason", "wavelength"):
        assert key in out
    c = linear.critical(B=0.08, D1=2.1, D2=0.12, omega=1.0)
    assert out["q_c"] == c.q_c and out["Gamma_c"] == c.Gamma_c and out["reason"] is None
    assert out["wavelength"] == pytest.approx(TWO_PI / out["q_c"])


def test_critical_json_reports_unreachable_gamma_c_as_null_with_reason(capsys):
    out = _json(["theory", "critical", "--B", "0.5", "--D1", "3", "--D2", "3", "--omega", "1"], capsys)
    assert out["Gamma_c"] is None and "exceeds" in out["reason"]
    assert cli.main(["theory", "critical", "--B", "0.5", "--D1", "3", "--D2", "3", "--omega", "1"]) == 0
    assert "unreachable" in capsys.readouterr().out


def test_neutral_json_and_plot(tmp_path, capsys):
    path = tmp_path / "neutral.png"
    out = _json(["theory", "neutral"] + FIT + ["--n", "41", "--plot", str(path)], capsys)
    assert path.read_bytes()[:4] == b"\x89PNG"
    assert len(out["q"]) == len(out["v0_c"]) == len(out["Gamma_c"]) == 41
    c = out["critical"]
    assert min(v for v in out["v0_c"]) >= c["v0_c"] * (1 - 1e-12)
    reach = [g for g in out["Gamma_c"] if g is not None]
    assert reach and min(reach) >= c["Gamma_c"] - 1e-12
    # where the needed f exceeds 2 pi the drive cannot reach the curve
    for f, g in zip(out["f"], out["Gamma_c"]):
        assert (g is None) == (f > TWO_PI)


def test_floquet_json_gives_both_multipliers_and_the_dominant_one(capsys):
    out = _json(["theory", "floquet", "--q", "0.5", "--v0", "6"] + FIT, capsys)
    sp, sm = linear.multipliers(0.5, 6.0, 0.08, 2.1, 0.12, TWO_PI)
    assert out["s"] == [[sp.real, sp.imag], [sm.real, sm.imag]]
    assert out["dominant"] == [sm.real, sm.imag] and out["dominant"][0] < -1 and out["unstable"] is True


def test_floquet_simulate_calls_the_validator_and_reports_the_error(monkeypatch, capsys):
    calls = {}

    def simulate_floquet(**kw):
        calls.update(kw)
        return {"s_simulated": complex(-1.1, 0.0), "n_cells": 64}

    fake = types.ModuleType("vibsand.sim.validate")
    fake.simulate_floquet = simulate_floquet
    monkeypatch.setitem(sys.modules, "vibsand.sim.validate", fake)
    out = _json(["theory", "floquet", "--q", "0.5", "--v0", "6"] + FIT + ["--simulate", "--geometry", "radial"], capsys)
    assert calls == dict(q=0.5, v0=6.0, B=0.08, D1=2.1, D2=0.12, omega=1.0, geometry="radial", device="cpu")
    dom = complex(*out["dominant"])
    assert out["s_simulated"] == [-1.1, 0.0]
    assert out["rel_error"] == pytest.approx(abs(-1.1 - dom) / abs(dom))


def test_floquet_simulate_without_the_simulator_is_a_clean_error(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "vibsand.sim.validate", None)   # makes the import fail
    assert cli.main(["theory", "floquet", "--q", "0.5", "--v0", "6"] + FIT + ["--simulate"]) == 2
    err = capsys.readouterr().err
    assert "not available" in err and "Traceback" not in err


# the refusals themselves, each with its field and value, are rows of tests/test_bad_input.py's BAD table
@pytest.mark.parametrize("argv,field", [
    (["theory", "critical", "--B", "0.1", "--D1", "0", "--D2", "1", "--omega", "1"], "D1"),
    (["theory", "bounce", "--gamma", "8.5"], "gamma"),
    (["theory", "floquet", "--q", "-1", "--v0", "1", "--B", "0", "--D1", "1", "--D2", "1", "--omega", "1"], "q"),
])
def test_bad_input_in_a_subprocess_has_no_traceback(argv, field):
    r = subprocess.run([sys.executable, "-m", "vibsand"] + argv, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and f"{field} =" in r.stderr and r.stdout == ""


@pytest.mark.parametrize("argv", [
    ["theory", "bounce", "--gamma", "2.5"],
    ["theory", "critical"] + FIT,
    ["theory", "neutral"] + FIT,
    ["theory", "floquet", "--q", "0.5", "--v0", "6"] + FIT,
])
def test_theory_command_answers_within_two_seconds_including_start_up(argv):
    """Measured as the CPU time the command takes (user + system, start-up included), the better of
    two runs: on a machine whose cores other jobs share, the wall time also counts their work."""
    import resource

    best = math.inf
    for _ in range(2):
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        r = subprocess.run([sys.executable, "-m", "vibsand"] + argv, capture_output=True, text=True, timeout=60)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        best = min(best, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime))
        assert r.returncode == 0, r.stderr
    assert best < 2.0


@pytest.mark.parametrize("argv", [
    ["theory", "bounce", "--gamma", "4.0"],
    ["theory", "critical", "--B", "0.08", "--D1", "2.1", "--D2", "0.12", "--omega", "1"],
    ["theory", "neutral", "--B", "0.08", "--D1", "2.1", "--D2", "0.12", "--omega", "1", "--n", "5"],
    ["theory", "floquet", "--q", "0.5", "--v0", "6", "--B", "0.08", "--D1", "2.1", "--D2", "0.12", "--omega", "1"],
])
def test_theory_json_names_the_unit_of_every_numeric_field(argv, capsys):
    def check(obj):
        numeric = {k for k, v in obj.items() if k != "units" and not isinstance(v, (bool, dict, str))
                   and v is not None}
        assert numeric <= set(obj["units"]), numeric - set(obj["units"])
        for v in obj.values():
            if isinstance(v, dict) and v is not obj["units"]:
                check(v)

    check(_json(argv, capsys))


def test_theory_accepts_the_scene_name_B0_for_the_bottom_friction(capsys):
    a = _json(["theory", "critical", "--B", "0.08", "--D1", "2.1", "--D2", "0.12", "--omega", "1"], capsys)
    b = _json(["theory", "critical", "--B0", "0.08", "--D1", "2.1", "--D2", "0.12", "--omega", "1"], capsys)
    assert a == b and a["B"] == 0.08
