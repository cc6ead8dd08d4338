"""Lab units (mm, Hz) <-> dimensionless omega, q, lambda/h0."""
from __future__ import annotations

import json
import math

import pytest

from vibsand.cli import main as cli
from vibsand.errors import InputError
from vibsand.theory import units


def test_omega_of_the_bizon_experiment_matches_the_definition():
    # h0 = 2.98 mm at 30 Hz: omega = 2 pi f sqrt(h0 / g)
    out = units.to_dimensionless(h0_mm=2.98, freq_hz=30.0, wavelength_mm=10.0)
    assert out["omega"] == pytest.approx(2 * math.pi * 30.0 * math.sqrt(2.98e-3 / 9.80665), rel=1e-15)
    assert out["omega"] == pytest.approx(3.28586, abs=1e-5)
    assert out["lambda_h0"] == pytest.approx(10.0 / 2.98, rel=1e-15)
    assert out["q"] == pytest.approx(2 * math.pi * 2.98 / 10.0, rel=1e-15)
    assert out["T"] == pytest.approx(2 * math.pi / out["omega"], rel=1e-15)
    assert out["time_unit_s"] == pytest.approx(math.sqrt(2.98e-3 / 9.80665), rel=1e-15)


@pytest.mark.parametrize("h0,f,lam", [(2.98, 30.0, 10.0), (1.49, 12.5, 33.0), (0.3, 200.0, 1.1)])
def test_forward_and_reverse_conversions_round_trip(h0, f, lam):
    fw = units.to_dimensionless(h0_mm=h0, freq_hz=f, wavelength_mm=lam)
    back_q = units.from_dimensionless(omega=fw["omega"], h0_mm=h0, q=fw["q"])
    back_l = units.from_dimensionless(omega=fw["omega"], h0_mm=h0, lambda_h0=fw["lambda_h0"])
    for back in (back_q, back_l):
        assert back["freq_hz"] == pytest.approx(f, rel=1e-14)
        assert back["wavelength_mm"] == pytest.approx(lam, rel=1e-14)
    assert units.hz_from_omega(units.omega_from_hz(f, h0), h0) == pytest.approx(f, rel=1e-15)


@pytest.mark.parametrize("kw,field", [
    (dict(h0_mm=-1.0, freq_hz=30.0), "h0_mm"), (dict(h0_mm=2.98, freq_hz=0.0), "freq_hz"),
    (dict(h0_mm=2.98, freq_hz=float("nan")), "freq_hz"), (dict(h0_mm=2.98, freq_hz=30.0, wavelength_mm=-2.0), "wavelength_mm"),
])
def test_bad_lab_values_raise_input_error_naming_the_field(kw, field):
    with pytest.raises(InputError) as e:
        units.to_dimensionless(**kw)
    assert e.value.field == field


def test_reverse_rejects_bad_and_conflicting_inputs():
    with pytest.raises(InputError) as e:
        units.from_dimensionless(omega=0.0, h0_mm=2.98)
    assert e.value.field == "omega"
    with pytest.raises(InputError) as e:
        units.from_dimensionless(omega=1.0, h0_mm=2.98, q=1.0, lambda_h0=6.0)
    assert e.value.field == "q"


def test_units_command_prints_json_and_text(capsys):
    assert cli.main(["units", "--h0-mm", "2.98", "--freq-hz", "30", "--wavelength-mm", "10", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["omega"] == pytest.approx(3.28586, abs=1e-5) and "q" in out and "lambda_h0" in out
    assert cli.main(["units", "--omega", "1", "--h0-mm", "2.98", "--lambda-h0", "12"]) == 0
    text = capsys.readouterr().out
    assert "Hz" in text and "wavelength" in text and "mm" in text


@pytest.mark.parametrize("argv,field", [
    (["units", "--h0-mm", "-2", "--freq-hz", "30"], "h0_mm"),
    (["units", "--h0-mm", "2.98"], "freq_hz"),
    (["units", "--h0-mm", "2.98", "--omega", "1", "--freq-hz", "3"], "omega"),
    (["units", "--h0-mm", "2.98", "--omega", "-1"], "omega"),
])
def test_units_command_bad_input_exits_2_naming_the_field(argv, field, capsys):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"vibsand: error: {field} =")
