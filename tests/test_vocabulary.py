"""vibsand.vocabulary: every registered effect reaches the kernels, the NumPy reference, the
scene schema and docs/model.md's effect table, and the names defined there are the ones the
rest of the package uses (no second copy)."""
import inspect
import re
from pathlib import Path

import numpy as np
import pytest

from vibsand import vocabulary
from vibsand.errors import InputError
from vibsand.sim.params import IC_PARAMS, PARAM_COLUMNS, SPECS
from vibsand.vocabulary import EFFECT_NAMES, EVENT_KINDS, IC_KINDS

ROOT = Path(__file__).resolve().parents[1]


def _docs_effect_table() -> dict:
    """effect name -> kernel file named in docs/model.md's effect table."""
    text = (ROOT / "docs" / "model.md").read_text(encoding="utf-8")
    return dict(re.findall(r"^\| `(\w+)`[^\n]*\| `(kernels/\w+\.py)` \|$", text, flags=re.M))


def test_docs_effect_table_lists_exactly_the_registered_effects():
    assert sorted(_docs_effect_table()) == sorted(EFFECT_NAMES)


@pytest.mark.parametrize("name", EFFECT_NAMES)
def test_effect_has_its_kernel_module_and_a_compile_time_switch(name):
    from vibsand.kernels import step

    module = _docs_effect_table()[name]
    assert (ROOT / module).is_file(), f"docs/model.md names {module} for {name}, which does not exist"
    src = inspect.getsource(step)
    stem = Path(module).stem
    assert re.search(rf"^from \.{stem} import ", src, flags=re.M), f"kernels/step.py does not import {module}"
    assert name in step.FLAG_NAMES and hasattr(step.Flags(), name)
    body = inspect.getsource(step.build_terms)
    assert re.search(rf"wp\.static\([^)]*\b{name}\b", body), f"build_terms never switches on {name}"


def _reference_outputs(effects):
    from vibsand.sim.reference import ReferenceLayer

    n = 32
    params = {k: s.default for k, s in SPECS.items()}
    params["eta"] = 6.0
    lay = ReferenceLayer(params, effects, n)
    x = np.arange(n) * lay.dx
    h = 1.0 + 0.4 * np.sin(2 * np.pi * x / params["length"])
    v = 0.3 * np.cos(2 * np.pi * x / params["length"])
    t = 0.7
    flux, rv, rate = lay.rhs(h, v, lay.gamma(t, True))
    return np.concatenate([flux, rv, np.atleast_1d(rate), lay.kick(h, v, 0.5)])


@pytest.mark.parametrize("name", EFFECT_NAMES)
def test_turning_an_effect_off_changes_the_numpy_reference(name):
    from vibsand.sim.solver import Effects

    on = _reference_outputs(Effects.from_names(EFFECT_NAMES))
    off = _reference_outputs(Effects.from_names([e for e in EFFECT_NAMES if e != name]))
    assert not np.array_equal(on, off), f"the reference ignores {name}"


@pytest.mark.parametrize("name", EFFECT_NAMES)
def test_scene_schema_accepts_each_registered_effect(name):
    from vibsand.scan.scene import parse_scene

    sc = parse_scene(f'name = "one"\nperiods = 4\n[model]\ncells = 16\neffects = ["{name}"]\n')
    assert sc.members.structural["effects"][0] == (name,)


def test_scene_schema_refuses_an_unregistered_effect_naming_the_known_ones():
    from vibsand.scan.scene import parse_scene

    with pytest.raises(InputError) as e:
        parse_scene('name = "one"\nperiods = 4\n[model]\ncells = 16\neffects = ["gravity"]\n')
    assert e.value.field == "model.effects[0]"
    assert all(n in e.value.allowed for n in EFFECT_NAMES)


def test_the_package_uses_the_one_definition():
    from vibsand.io.store import layout as store
    from vibsand.kernels import step
    from vibsand.scan import schema
    from vibsand.sim import solver
    from vibsand.theory import drive

    assert solver.EFFECT_NAMES is schema.EFFECT_NAMES is store.EFFECT_NAMES is EFFECT_NAMES
    assert solver.IC_KINDS is IC_KINDS
    assert (drive.EV_KICK, drive.EV_TAKEOFF, drive.EV_STROBE) == tuple(EVENT_KINDS.values())
    assert step.PARAM_NAMES is PARAM_COLUMNS
    assert step.EV_KICK_C == vocabulary.EV_KICK and step.IC_GIVEN_C == vocabulary.IC_GIVEN


def test_parameter_columns_are_the_specs_and_the_ic_kind():
    assert sorted(PARAM_COLUMNS) == sorted([*SPECS, "ic_kind"])
    # the kernels read the IC parameters after the kind; the physical ones keep SPECS' order
    assert [c for c in PARAM_COLUMNS if c != "ic_kind"] == list(SPECS)
    assert PARAM_COLUMNS.index("ic_kind") == PARAM_COLUMNS.index("ic_amp") - 1
    assert tuple(SPECS)[-len(IC_PARAMS):] == IC_PARAMS == PARAM_COLUMNS[-len(IC_PARAMS):]


def test_the_ic_parameters_are_defined_once():
    from vibsand.scan import scene
    from vibsand.viz import oscillon as plot_oscillon

    assert scene.IC_PARAMS is plot_oscillon.IC_NAMES is IC_PARAMS


def test_every_drive_event_kind_is_generated():
    """No kernel branch for an event kind nothing generates (the old kind 4, EV_LAND)."""
    from vibsand.theory.drive import ball_schedule, delta_schedule, window_events

    seen = set()
    sched = ball_schedule(np.array([3.0]), np.array([1.6]))
    seen |= set(np.unique(window_events(sched, 0, 3, takeoffs=True).kind).tolist())
    seen |= set(np.unique(window_events(delta_schedule(np.array([1.6]), np.array([0.5])), 0, 3).kind).tolist())
    assert seen == set(EVENT_KINDS.values())
    for path in ("kernels/step.py", "kernels/integrator.py", "kernels/walk.py", "kernels/tiled.py", "kernels/chunked.py"):
        src = (ROOT / path).read_text(encoding="utf-8")
        assert not re.search(r"kind == \d", src), f"{path} compares an event or IC kind against a literal"


@pytest.mark.parametrize("spelled,recorded", [("cpu", "cpu"), ("cuda", "cuda:0"), ("cuda:3", "cuda:3")])
def test_device_spelling_is_one_rule(spelled, recorded):
    assert vocabulary.check_device_spelling("numerics.device", spelled) == spelled
    assert vocabulary.normalize_device(spelled) == recorded


@pytest.mark.parametrize("bad", ["gpu", "cuda:", "cuda:x", "CPU"])
def test_a_misspelled_device_names_the_allowed_spellings(bad):
    for check in (lambda: vocabulary.check_device_spelling("numerics.device", bad),
                  lambda: vocabulary.normalize_device(bad, "numerics.device")):
        with pytest.raises(InputError) as e:
            check()
        assert (e.value.field, e.value.allowed) == ("numerics.device", 'must be "cpu", "cuda" or "cuda:N"')
