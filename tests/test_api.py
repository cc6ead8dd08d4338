"""vibsand.api: the Python interface (vibsand.run, load_scene, shoot, continue_branch, fold_curve, plot, open)."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

import vibsand
from vibsand.errors import InputError

pytest.importorskip("xarray")


def test_run_default_returns_its_members_and_verdicts_as_a_dataset():
    """The README's Python line: the default scene's two members, the oscillon and the flat layer."""
    ds = vibsand.run("default")
    assert ds.sizes["member"] == 2 and list(ds["verdict"].values) == ["oscillon", "flat"]
    assert "verdict" in repr(ds) and "members, 2 run now" in ds.attrs["run_summary"]


def test_the_readme_python_command_prints_the_members_and_verdicts():
    r = subprocess.run([sys.executable, "-c", "import vibsand; ds = vibsand.run('default'); print(ds)"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "member: 2" in r.stdout and "verdict" in r.stdout and "'oscillon' 'flat'" in r.stdout


def test_run_into_a_file_resumes_it_and_keeps_it_without_overwrite(tmp_path):
    out = tmp_path / "d.h5"
    a = vibsand.run("default", out, periods=60)
    assert out.exists() and a.sizes["period"] == 60
    b = vibsand.run("default", out, periods=60)            # the same scene: resumed, nothing to run
    assert "0 run now" in b.attrs["run_summary"] and list(a["verdict"].values) == list(b["verdict"].values)
    with pytest.raises(InputError, match="periods|differs|scene"):
        vibsand.run("default", out, periods=70)            # another scene on the same file: refused
    c = vibsand.run("default", out, periods=70, overwrite=True)
    assert c.sizes["period"] == 70


def test_overrides_go_to_the_section_that_has_the_key():
    sc = vibsand.load_scene("default", cells=64, gamma=3.2, precision="float64", periods=7, verdict={"last": 5},
                            initial={"noise": 0.02})
    assert set(sc.members.structural["cells"]) == {64} and sc.periods == 7
    assert np.all(sc.members.params["gamma"] == 3.2) and sc.numerics.precision == "float64"
    assert np.all(sc.members.params["noise"] == 0.02)
    base = vibsand.load_scene("default")
    assert np.all(base.members.params["gamma"] == 3.115026) and set(base.members.structural["cells"]) == {128}


@pytest.mark.parametrize("kw,field", [({"no_such_key": 1}, "no_such_key"), ({"model": 3}, "model"),
                                      ({"cells": 3}, "model.cells"), ({"gamma": -1.0}, "parameters.gamma")])
def test_a_bad_override_names_its_field(kw, field):
    with pytest.raises(InputError) as e:
        vibsand.load_scene("default", **kw)
    assert e.value.field == field


def test_a_scene_may_be_a_dict():
    from vibsand.scan.scene import resolve_source, tomllib

    d = tomllib.loads(resolve_source("default")[0])
    sc = vibsand.load_scene(d, periods=60)
    assert sc.periods == 60 and sc.size == 2 and sc.name == "default"


def test_shoot_continue_and_fold_return_typed_results_that_say_what_they_hold(tmp_path):
    """The radial oscillon from its built-in state: Newton converges to a stable state; its branch in Gamma
    continued two steps; one fold curve point from the built-in fold curve's state; each written where asked."""
    shot = vibsand.shoot("radial-oscillon", out=tmp_path / "s.h5")
    assert shot.converged and shot.stable and shot.verdict == "oscillon" and (tmp_path / "s.h5").exists()
    h, v = shot.state()
    assert h.shape == v.shape == (shot.orbit.cells,) and repr(shot).startswith("Shot(converged after")
    br = vibsand.continue_branch(shot, "gamma", 3.2, max_points=3, out=tmp_path / "b.h5")
    assert len(br.points) == 3 and len(br.verdicts) == 3 and br.output == str(tmp_path / "b.h5")
    assert repr(br).startswith("Branch(3 points, gamma 3.11") and "stable" in repr(br)
    fc = vibsand.fold_curve("radial-oscillon-folds", "gamma", "B1", 13.5, member=5, max_points=2)
    assert len(fc.points) == 2 and fc.states.shape == (2, shot.orbit.size) and len(fc.verdicts) == 2
    assert abs(fc.points[0].a - 2.9018) < 1e-3 and repr(fc).startswith("FoldCurve(fold, 2 points (gamma, B1)")
    with pytest.raises(InputError) as e:
        vibsand.shoot(tmp_path / "s.h5", out=tmp_path / "s.h5")    # never the input itself
    assert e.value.field == "-o"


def test_plot_returns_the_figures_shown_inline(tmp_path):
    vibsand.run("default", tmp_path / "d.h5", periods=60)
    figs = vibsand.plot(tmp_path / "d.h5", tmp_path / "figs")
    names = {p.name for p in figs}
    assert {"amplitude.png", "spacetime.png", "profiles.png"} <= names and all(p.exists() for p in figs)
    html = figs._repr_html_()
    assert html.count("data:image/png;base64,") == len(figs) and repr(figs).startswith(f"Plots({len(figs)} figures")
    with pytest.raises(InputError) as e:
        vibsand.plot(tmp_path / "d.h5", x="not_a_parameter")
    assert e.value.field == "--x"
