"""Oscillon figures: the oscillon summary, the basin fractions, and branch files marked on a map."""
import h5py
import numpy as np
import pytest
from support import HD_BASE, RADIAL, run_text, text

from vibsand.cli.main import main
from vibsand.errors import InputError
from vibsand.sim.params import SPECS
from vibsand.viz.oscillon import basin_fractions, overlay_branches, read_branch
from vibsand.viz.plot import plot_file

# a 2 x 2 map around the radial oscillon, started from it
MAP = text(name="tiny-existence", periods=10, model={"geometry": "radial", "cells": 128}, initial={"kind": "state",
           "file": "radial-oscillon"}, record={"snapshots": True}, numerics={"threads": 1}, verdict__last=8,
           parameters={"length": 20.0, "kappa": RADIAL["kappa"], "eta": RADIAL["eta"],
                       "grid": {"gamma": [3.0, RADIAL["gamma"]], "B1": [RADIAL["B1"], 14.0]}})
# seeded bumps of two sizes and widths, two seeds each
BASIN = text(HD_BASE, name="tiny-basin", periods=6, model__geometry="radial", seeds={"repeats": 2},
             parameters={"length": 10.0, "v0": 1.0, "grid": {"ic_amp": [0.0, 2.0], "ic_width": [1.0, 2.0]}},
             initial__kind="oscillon", record=None, numerics={"threads": 1}, verdict__last=4)


@pytest.fixture(scope="module")
def existence(tmp_path_factory):
    out = tmp_path_factory.mktemp("ex") / "map.h5"
    run_text(MAP, out)
    return out


def fake_branch(path, *, param="gamma", folds=(3.04,), base=None, fmt="vibsand-branch"):
    base = {**{k: s.default for k, s in SPECS.items()}, "gamma": 3.115026, "B1": 13.668741, **(base or {})}
    with h5py.File(path, "w") as f:
        f.attrs["format"] = fmt
        f.attrs["param"] = param
        g = f.create_group("base_params")
        for k, v in base.items():
            g[k] = float(v)
        f["values"] = np.linspace(3.0, 3.7, 8)
        f["amplitude"] = np.linspace(0.5, 0.9, 8)
        f["stable"] = np.ones(8, dtype=np.uint8)
        b = f.create_group("bifurcations")
        b["param"] = np.asarray(folds, dtype=np.float64)
        b.create_dataset("kind", data=["fold"] * len(folds), dtype=h5py.string_dtype())
    return path


def test_an_oscillon_member_gets_the_oscillon_summary(existence, tmp_path):
    with h5py.File(existence, "r") as f:
        assert 2 in f["members/verdict"][...]  # the state kept at its own parameters
    paths = plot_file(existence, tmp_path / "p")
    names = {p.name for p in paths}
    assert {"oscillon.png", "map.png", "profiles.png", "spacetime.png"} <= names
    assert (tmp_path / "p" / "oscillon.png").stat().st_size > 10_000


def test_the_map_marks_each_fold_at_its_value_and_the_base_point(existence, tmp_path):
    import matplotlib.pyplot as plt

    br = read_branch(fake_branch(tmp_path / "b.h5", folds=(3.04, 3.71)))
    assert br["param"] == "gamma" and br["bifurcations"] == [(3.04, "fold"), (3.71, "fold")]
    fig, ax = plt.subplots()
    assert overlay_branches(ax, [br], "gamma", "B1") == 2
    pts = sorted((float(line.get_xdata()[0]), float(line.get_ydata()[0])) for line in ax.lines)
    assert pts == [(3.04, 13.668741), (3.71, 13.668741)]
    fig2, ax2 = plt.subplots()
    overlay_branches(ax2, [br], "B1", "gamma")  # the axes swapped: the fold moves with its parameter
    assert (float(ax2.lines[0].get_xdata()[0]), float(ax2.lines[0].get_ydata()[0])) == (13.668741, 3.04)
    fig3, ax3 = plt.subplots()  # continuations at two B1: their low and high folds make two fold lines
    b2 = read_branch(fake_branch(tmp_path / "b2.h5", folds=(3.1, 3.65), base={"B1": 13.8}))
    assert overlay_branches(ax3, [br, b2], "gamma", "B1") == 4
    lines = [line for line in ax3.lines if len(line.get_xdata()) == 2]
    assert sorted((tuple(line.get_xdata()), tuple(line.get_ydata())) for line in lines) == [
        ((3.04, 3.1), (13.668741, 13.8)), ((3.71, 3.65), (13.668741, 13.8))]
    plt.close("all")
    paths = plot_file(existence, tmp_path / "q", branches=[tmp_path / "b.h5"])
    assert "map.png" in {p.name for p in paths}


def test_the_cli_overlays_branches_and_refuses_bad_ones_in_one_line(existence, tmp_path, capsys):
    good = fake_branch(tmp_path / "g.h5")
    assert main(["plot", str(existence), "-o", str(tmp_path / "o"), "--branch", str(good), "--branch", str(good)]) == 0
    capsys.readouterr()
    bad = [fake_branch(tmp_path / "fmt.h5", fmt="other"), fake_branch(tmp_path / "eta.h5", param="eta"),
           tmp_path / "none.h5"]
    for b in bad:
        assert main(["plot", str(existence), "-o", str(tmp_path / "o2"), "--branch", str(b)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"vibsand: error: --branch = '{b}'"), err
    assert not (tmp_path / "o2").exists()  # refused before any figure


def test_a_built_in_fold_curve_is_drawn_by_its_name():
    """--branch radial-oscillon-folds (a built-in state, no file of that name here) is the shipped fold
    curve; a name that is neither a file nor a built-in state is refused by name."""
    c = read_branch("radial-oscillon-folds")
    assert c["kind"] == "curve" and (c["param"], c["param2"]) == ("gamma", "B1") and len(c["curve"]) > 3
    with pytest.raises(InputError) as e:
        read_branch("radial-oscillon-foldz")
    assert e.value.field == "--branch" and "built-in" in str(e.value)


def test_an_incomplete_branch_file_is_an_input_error(tmp_path):
    p = tmp_path / "x.h5"
    with h5py.File(p, "w") as f:
        f.attrs["format"] = "vibsand-branch"
        f.attrs["param"] = "gamma"
    with pytest.raises(InputError) as e:
        read_branch(p)
    assert e.value.field == "--branch"


def test_basin_fractions_count_the_oscillon_verdicts_per_point(tmp_path):
    out = tmp_path / "basin.h5"
    run_text(BASIN, out)
    with h5py.File(out, "r") as f:  # make some members oscillons: the fractions must follow the verdicts
        v = f["members/verdict"][...]
    v2 = v.copy()
    v2[[0, 1, 5]] = 2
    with h5py.File(out, "r+") as f:
        f["members/verdict"][...] = v2
    b = basin_fractions(out)
    assert b["axes"] == ["ic_amp", "ic_width"]
    assert b["overall"] == pytest.approx(np.mean(v2 == 2))
    per = {(a, w): (hit, n) for a, w, hit, n in b["points"]}
    assert per[(0.0, 1.0)] == (2, 2) and per[(0.0, 2.0)][0] == int(np.sum(v2[2:4] == 2))
    assert per[(2.0, 2.0)] == (int(np.sum(v2[6:8] == 2)), 2)
    paths = plot_file(out, tmp_path / "p")
    assert "basin.png" in {p.name for p in paths}
