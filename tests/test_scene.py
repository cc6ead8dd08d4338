"""Scene parsing: built-in scenes are valid, and every bad field is refused with its dotted name
before anything runs (a property test throws malformed and extreme scenes at the parser)."""
import copy
import datetime
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import HD_BASE, scene

from vibsand.errors import InputError
from vibsand.scan.scene import Scene, builtin_names, load_scene, parse_scene, scene_from_dict, scene_text

TINY_D = scene(HD_BASE, name="tiny", periods=20, parameters__grid={"v0": [0.5, 1.5]},
               numerics={"batch_size": 1, "periods_per_launch": 10}, verdict__last=10)
TINY = scene_text(TINY_D)


def tiny(**patch) -> dict:
    return scene(TINY_D, **patch)


def test_every_builtin_scene_is_valid():
    names = builtin_names()
    assert {"default", "oscillon-map", "hysteresis", "basin", "paper-fig5"} <= set(names)
    for name in names:
        sc = load_scene(name)
        assert sc.size >= 1 and sc.periods >= 1 and sc.name == name


def test_paper_fig5_has_the_papers_parameters():
    sc = load_scene("paper-fig5")
    p = {k: v[0] for k, v in sc.members.params.items()}
    assert (p["gamma"], p["omega"], p["D1"], p["D2"], p["B0"], p["B1"], p["kappa"], p["eta"], p["v_f"]) == (
        2.5, 1.6, 0.376, 0.08, 0.1, 19.0, 0.2, 6.0, 0.4)
    assert sc.members.structural["effects"][0] == ("height_diffusion", "repose", "fluidization", "saturation",
                                                  "contact", "advection")
    assert sc.members.structural["ic_kind"][0] == "oscillon"
    assert sc.periods == 200 and sc.record.snapshots and sc.record.snapshot_every == 1


def test_hysteresis_scene_is_the_fig4_case_with_a_ramp():
    sc = load_scene("hysteresis")
    p = {k: v[0] for k, v in sc.members.params.items()}
    assert (p["eta"], p["v_f"], p["omega"], p["D1"], p["D2"], p["B0"]) == (0.5, 0.2, 1.62105, 0.37, 0.37, 0.45)
    eff = sc.members.structural["effects"][0]
    assert "fluidization" in eff and "contact" in eff and "repose" not in eff and "height_diffusion" not in eff
    assert sc.ramp is not None and sc.ramp.down and sc.size >= 4
    assert max(sc.ramp.gammas) > 2.8 and min(sc.ramp.gammas) < 2.3


def test_the_same_text_gives_the_same_scene():
    a, b = parse_scene(TINY), parse_scene(TINY)
    assert a.text == b.text
    for k in a.members.params:
        np.testing.assert_array_equal(a.members.params[k], b.members.params[k])


def test_tiny_scene_fields():
    sc = parse_scene(TINY)
    assert sc.size == 2 and sc.n_snapshots == 10 and sc.verdict.last == 10
    assert sc.members.structural["boundary"][0] == "periodic"


def test_radial_default_boundary_is_wall():
    sc = scene_from_dict(tiny(model__geometry="radial"))
    assert set(sc.members.structural["boundary"]) == {"wall"}


def test_verdict_last_defaults_to_the_run_length_when_short():
    d = tiny()
    del d["verdict"]
    assert scene_from_dict(d).verdict.last == 20


@pytest.mark.parametrize("patch,field", [
    ({"parameters__grid__v0": [0.5, 1.0, -2.0]}, "parameters.grid.v0[2]"),
    ({"parameters__gamma": 9.5}, "parameters.gamma"),
    ({"parameters__D1": 0.0}, "parameters.D1"),
    ({"parameters__D2": -1.0}, "parameters.D2"),
    ({"parameters__bogus": 1.0}, "parameters.bogus"),
    ({"model__cells": 4}, "model.cells"),
    ({"model__cells": 32.5}, "model.cells"),
    ({"model__cells": "32"}, "model.cells"),
    ({"model__effects": ["repose", "repose"]}, "model.effects[1]"),
    ({"model__effects": ["contact"]}, "model.effects"),          # delta drive has no contact
    ({"model__geometry": "radial", "model__boundary": "periodic"}, "model.boundary"),
    ({"model__geometry": "spherical"}, "model.geometry"),
    ({"model__colour": "red"}, "model.colour"),
    ({"periods": 0}, "periods"),
    ({"periods": True}, "periods"),
    ({"record__strobe_phase": 1.0}, "record.strobe_phase"),
    ({"record__snapshot_every": 50}, "record.snapshot_every"),
    ({"record__snapshots": "yes"}, "record.snapshots"),
    ({"numerics__safety": 0.0}, "numerics.safety"),
    ({"numerics__precision": "float16"}, "numerics.precision"),
    ({"numerics__device": "tpu"}, "numerics.device"),
    ({"numerics__batch_size": 0}, "numerics.batch_size"),
    ({"numerics__kernel": "gpu"}, "numerics.kernel"),
    ({"verdict__last": 21}, "verdict.last"),
    ({"verdict__flat_amp": -1.0}, "verdict.flat_amp"),
    ({"verdict__extent_fraction": 1.5}, "verdict.extent_fraction"),
    ({"verdict__whatever": 1}, "verdict.whatever"),
    ({"initial__kind": "gaussian"}, "initial.kind"),
    ({"initial__noise": 1.0}, "initial.noise"),
    ({"initial__v0": 1.0}, "initial.v0"),
    ({"seeds__repeats": 0}, "seeds.repeats"),
    ({"extra": 1}, "extra"),
    ({"name": ""}, "name"),
])
def test_bad_fields_are_named(patch, field):
    with pytest.raises(InputError) as e:
        scene_from_dict(tiny(**patch))
    assert e.value.field == field, str(e.value)
    msg = str(e.value)
    assert msg.startswith(f"{field} = ") and len(msg.split(": ", 1)[1]) > 5  # field, value, and what is allowed


def test_out_of_range_message_names_value_and_range():
    with pytest.raises(InputError) as e:
        scene_from_dict(tiny(parameters__grid__v0=[0.5, 2000.0]))
    assert str(e.value) == "parameters.grid.v0[1] = 2000.0: allowed range is [0, 1000]"


def test_ramp_rules():
    d = tiny()
    d["model"]["drive"] = "ball"
    del d["parameters"]["grid"]
    del d["periods"]
    d["ramp"] = {"gamma_min": 2.0, "gamma_max": 3.0, "step": 0.25, "dwell": 10}
    sc = scene_from_dict(d)
    assert sc.ramp.gammas == (2.0, 2.25, 2.5, 2.75, 3.0, 2.75, 2.5, 2.25, 2.0)
    assert sc.periods == 90 and sc.members.params["gamma"][0] == 2.0
    for bad, field in (
        ({"parameters": {"gamma": 2.5}}, "parameters.gamma"),
        ({"periods": 80}, "periods"),
        ({"ramp": dict(d["ramp"], gamma_max=1.0)}, "ramp.gamma_max"),
        ({"ramp": dict(d["ramp"], levels=3)}, "ramp.step"),
        ({"ramp": dict(d["ramp"], rate=0.1)}, "ramp.rate"),
        ({"ramp": {"mode": "continuous", "gamma_min": 2.0, "gamma_max": 3.0}}, "ramp.rate"),
        ({"model": dict(d["model"], drive="delta", effects=["saturation"])}, "model.drive"),
    ):
        e2 = copy.deepcopy(d)
        for k, v in bad.items():
            e2[k] = v if k not in ("model", "parameters") else {**e2[k], **v}
        with pytest.raises(InputError) as e:
            scene_from_dict(e2)
        assert e.value.field == field


def test_continuous_ramp_levels():
    d = tiny()
    d["model"]["drive"] = "ball"
    del d["parameters"]["grid"]
    del d["periods"]
    d["ramp"] = {"mode": "continuous", "gamma_min": 2.0, "gamma_max": 2.5, "rate": 0.01, "update_every": 5,
                 "down": False}
    sc = scene_from_dict(d)
    np.testing.assert_allclose(sc.ramp.gammas, np.linspace(2.0, 2.5, 11))
    assert sc.ramp.dwell == 5 and sc.periods == 55 and set(sc.ramp.direction) == {1}


def test_toml_syntax_error_is_an_input_error():
    with pytest.raises(InputError) as e:
        parse_scene("periods = = 3\n[model\n")
    assert "not valid TOML" in str(e.value)


def test_missing_scene_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError) as e:
        load_scene(str(tmp_path / "nope.toml"))
    assert e.value.field == "scene"
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(InputError):
        load_scene(str(tmp_path / "bin.toml"))


# ------------------------------------------------------------------ property test
leaf = st.one_of(
    st.none(), st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.sampled_from(["all", "none", "planar", "radial", "wall", "periodic", "ball", "delta", "float64", "lhs",
                     "uniform", "oscillon", "flat", "cpu", "cuda:0", "repose", "contact"]),
    st.datetimes(min_value=datetime.datetime(2000, 1, 1), max_value=datetime.datetime(2030, 1, 1)),
)
value = st.recursive(leaf, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                   st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                     max_leaves=12)
KEYS = ["name", "periods", "model", "parameters", "grid", "table", "random", "seeds", "initial", "record",
        "numerics", "verdict", "ramp", "cells", "effects", "gamma", "omega", "D1", "v0", "method", "samples",
        "lo", "hi", "start", "stop", "num", "log", "kind", "noise", "last", "dwell", "step", "gamma_min",
        "gamma_max", "snapshots", "batch_size", "safety", "repeats", "base", "mode"]


def _paths(d, prefix=()):
    out = [prefix]
    if isinstance(d, dict):
        for k, v in d.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(d, list):
        for k, v in enumerate(d):
            out += _paths(v, prefix + (k,))
    return out


@st.composite
def mutated_scene(draw):
    d = tiny()
    if draw(st.booleans()):
        d["ramp"] = {"gamma_min": 2.0, "gamma_max": 2.5, "step": 0.25, "dwell": 5}
        d["model"]["drive"] = "ball"
        del d["periods"]
        del d["parameters"]["grid"]
    for _ in range(draw(st.integers(1, 4))):
        paths = _paths(d)
        path = draw(st.sampled_from(paths))
        op = draw(st.sampled_from(["set", "add", "del"]))
        parent = d
        for p in path[:-1]:
            parent = parent[p]
        if not path:
            continue
        key = path[-1]
        if op == "set":
            parent[key] = draw(value)
        elif op == "del" and isinstance(parent, dict):
            del parent[key]
        elif op == "add" and isinstance(parent[key], dict):
            parent[key][draw(st.sampled_from(KEYS))] = draw(value)
        elif op == "add" and isinstance(parent[key], list):
            parent[key].append(draw(value))
    return d


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_scene())
def test_parser_returns_a_scene_or_raises_input_error(d):
    try:
        sc = scene_from_dict(d)
    except InputError as e:
        assert e.field is not None and str(e)
        return
    assert isinstance(sc, Scene)
    assert sc.size >= 1 and sc.periods >= 1
    for _k, v in sc.members.params.items():
        assert v.shape == (sc.size,) and np.isfinite(v).all()
    assert (sc.members.seeds >= 0).all() and (sc.members.seeds < 2**31).all()


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.sampled_from(KEYS), value, max_size=6))
def test_parser_on_arbitrary_tables(d):
    try:
        scene_from_dict(d)
    except InputError:
        pass


@settings(max_examples=100, deadline=None)
@given(st.text(max_size=200))
def test_parser_on_arbitrary_text(text):
    try:
        parse_scene(text)
    except InputError:
        pass


def test_extreme_values_are_refused_not_crashed():
    for val in (math.inf, -math.inf, math.nan, 10**400, -(10**30), 1e308):
        with pytest.raises(InputError):
            scene_from_dict(tiny(parameters__gamma=val))
        with pytest.raises(InputError):
            scene_from_dict(tiny(model__cells=val))


# --------------------------------------------------------------------------- kind = "state"
STATE_SCENE = """
name = "from-state"
periods = 4
[model]
geometry = "radial"
cells = 64
[initial]
kind = "state"
file = "radial-oscillon"
select = "oscillon"
"""


def test_a_state_scene_carries_the_selected_stored_state():
    sc = parse_scene(STATE_SCENE)
    assert sc.state is not None and sc.state.source == "builtin:radial-oscillon"
    assert sc.state.verdict == "oscillon" and sc.state.cells == 128
    assert set(sc.members.structural["ic_kind"]) == {"state"}
    assert parse_scene(STATE_SCENE.replace("[initial]", "[initial]\nnoise = 0.0")).state.digest == sc.state.digest


def test_a_state_file_is_found_relative_to_the_scene_file(tmp_path):
    import shutil

    from vibsand.io.states import builtin_state_path

    (tmp_path / "sub").mkdir()
    shutil.copy(builtin_state_path("radial-oscillon"), tmp_path / "sub" / "osc.h5")
    p = tmp_path / "scene.toml"
    p.write_text(STATE_SCENE.replace('"radial-oscillon"', '"sub/osc.h5"'))
    sc = load_scene(str(p))
    assert sc.state.source == str(tmp_path / "sub" / "osc.h5")


@pytest.mark.parametrize("old,new,field", [
    ('file = "radial-oscillon"', 'file = "no-such.h5"', "initial.file"),
    ('file = "radial-oscillon"', "file = 3", "initial.file"),
    ('file = "radial-oscillon"\n', "", "initial.file"),
    ('select = "oscillon"', "member = 1", "initial.member"),
    ('select = "oscillon"', "member = -1", "initial.member"),
    ('select = "oscillon"', 'select = "flat"', "initial.select"),
    ('select = "oscillon"', 'select = "round"', "initial.select"),
    ('select = "oscillon"', 'select = "oscillon"\nmember = 0', "initial.select"),
    ('kind = "state"', 'kind = "flat"', "initial.file"),
    ('geometry = "radial"', 'geometry = "planar"', "model.geometry"),
])
def test_bad_state_fields_are_named(old, new, field):
    with pytest.raises(InputError) as e:
        parse_scene(STATE_SCENE.replace(old, new))
    assert e.value.field == field


def test_the_oscillon_scenes_are_at_the_known_radial_oscillon():
    known = dict(gamma=3.115026, B1=13.668741, eta=3.186249, kappa=0.180653, omega=1.6, length=20.0)
    ic = dict(ic_amp=2.173701, ic_width=1.827341, ic_depth=0.247601, noise=0.01)
    for name in ("radial-oscillon", "default", "radial-basin", "radial-existence"):
        sc = load_scene(name)
        p = sc.members.params
        fixed = {k: v for k, v in known.items() if k not in sc.members.varying}
        assert all(np.all(p[k] == v) for k, v in fixed.items()), name
        assert set(sc.members.structural["geometry"]) == {"radial"} and set(sc.members.structural["cells"]) == {128}
    ro = load_scene("radial-oscillon")
    assert all(ro.members.params[k][0] == v for k, v in ic.items()) and list(ro.members.seeds) == [368]
    ex = load_scene("radial-existence")
    assert ex.state is not None and ex.state.source == "builtin:radial-oscillon"
    g, b = ex.members.params["gamma"], ex.members.params["B1"]
    assert g.min() < 3.05 and g.max() > 3.70 and b.min() < 13.668741 < b.max()
    basin = load_scene("radial-basin")
    pts = set(zip(basin.members.params["ic_amp"], basin.members.params["ic_width"], basin.members.params["ic_depth"]))
    assert (2.173701, 1.827341, 0.247601) in pts and 368 in set(basin.members.seeds)


def test_the_region_scene_is_seeded_from_the_whole_fold_curve():
    """radial-region starts each member from the built-in seeds just inside the fold curve nearest its
    (Gamma, B1): the seed is a StateSet over those two axes, and its grid spans the curve's part across
    the rows."""
    from vibsand.io.states import StateSet

    sc = load_scene("radial-region")
    assert isinstance(sc.state, StateSet) and set(sc.state.axes) == {"gamma", "B1"}
    assert sc.state.source == "builtin:radial-oscillon-inside" and len(sc.state.states) >= 100
    g = np.array([s.params["gamma"] for s in sc.state.states])
    b = np.array([s.params["B1"] for s in sc.state.states])
    p = sc.members.params
    assert p["gamma"].min() <= g.min() and p["B1"].min() <= b.min() <= b.max() <= p["B1"].max()


def _verdicts_by(sc, out, param: str) -> dict:
    """Run scene `sc` into `out`: {the member's value of `param`: its verdict}."""
    import vibsand
    from vibsand.scan.runner import run_scene

    assert run_scene(sc, out, progress=False).complete
    ds = vibsand.open(out)
    return {float(x): str(v) for x, v in zip(ds[param].values, ds["verdict"].values)}


@pytest.mark.heavy
def test_the_low_gamma_oscillon_scene_survives_above_its_fold_and_not_below(tmp_path):
    """radial-oscillon-low: the built-in exact state at Gamma = 2.5541 stays an oscillon over 200 periods
    (float32, noise 0.001), and 0.03 below its fold at 2.5241 it decays to flat."""
    got = _verdicts_by(load_scene("radial-oscillon-low"), tmp_path / "low.h5", "gamma")
    assert got == {2.5540588038876355: "oscillon", 2.4941: "flat"}, got


@pytest.mark.heavy
def test_the_alpha_fold_scene_survives_above_the_fold_in_alpha_and_decays_below(tmp_path):
    """radial-oscillon-alpha: the branch state nearest the fold in alpha (0.9501) stays an oscillon at
    alpha 0.02 above it and decays to flat 0.02 below it (the first 150 of its 500 periods: the
    amplitude below is 1e-6 at period 100)."""
    import dataclasses

    sc = load_scene("radial-oscillon-alpha")
    assert sc.state.params["alpha"] == pytest.approx(0.950157, abs=1e-6)
    got = _verdicts_by(dataclasses.replace(sc, periods=150), tmp_path / "alpha.h5", "alpha")
    assert got == {0.9701484: "oscillon", 0.9301484: "flat"}, got


def test_alpha_on_a_planar_member_names_that_member_s_own_index():
    """A table of radial and planar members: alpha != 1 on the planar one is refused naming its index in the
    scene (member 2), not its index among the planar members (0)."""
    txt = ('name = "mix"\nperiods = 4\n[model]\ncells = 16\n[parameters]\nlength = 20.0\n[parameters.table]\n'
           'geometry = ["radial", "radial", "planar"]\nalpha = [0.5, 0.7, 0.8]\n')
    with pytest.raises(InputError) as e:
        parse_scene(txt)
    assert e.value.field == "parameters.table.alpha" and "(member 2)" in str(e.value), str(e.value)


def test_the_region_scene_s_seeds_cross_the_landing_at_phase_zero_and_still_find_the_branch(tmp_path):
    """Near Gamma 2.975 the ball lands at phase 0. The member of radial-region's whole-curve map at (2.9707,
    13.5276), 0.006 above the fold (2.9648), takes the seed at (2.9782, 13.5263), beyond that landing: stored
    at phase 0 it decayed (the one row of 111 off by more than a grid step); stored at mid-flight and carried
    to phase 0 under the member's own Gamma, it stays an oscillon, and the member at 2.9611 below the fold
    decays."""
    from importlib.resources import files

    import tomllib

    from vibsand.scan.runner import run_scene

    d = tomllib.loads(files("vibsand").joinpath("scenes/radial-region.toml").read_text())
    assert {s.phase for s in load_scene("radial-region").state.states} == {0.5}
    d["parameters"]["grid"] = {"gamma": [2.9611024, 2.9707087]}
    d["parameters"]["B1"] = 11.5 + 103 * 2.5 / 127
    d["numerics"]["threads"] = 1
    d["name"] = "landing-row"
    s = run_scene(parse_scene(scene_text(d)), tmp_path / "row.h5", progress=False)
    assert s.complete
    import vibsand

    ds = vibsand.open(tmp_path / "row.h5")
    got = dict(zip(np.round(ds.gamma.values, 4), ds.verdict.values))
    assert got == {2.9611: "flat", 2.9707: "oscillon"}, got
