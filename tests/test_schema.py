"""The scene's JSON Schema: the shipped file is what the models generate, the built-in and documented
scenes pass it, it refuses what the parser refuses, and its names come from where they are defined."""
import json
from pathlib import Path

import jsonschema
import pytest

from vibsand.cli.main import main
from vibsand.errors import InputError
from vibsand.scan.scene import SCHEMA_FILE, builtin_names, builtin_path, scene_from_dict, tomllib
from vibsand.scan.schema import scene_json_schema, schema_text
from vibsand.scan.verdict import VERDICTS
from vibsand.sim.params import SPECS
from vibsand.sim.tableau import TIME_ORDERS
from vibsand.vocabulary import EFFECT_NAMES, SCENE_IC_KINDS

ROOT = Path(__file__).resolve().parents[1]
SCENES = [builtin_path(n) for n in builtin_names()] + sorted((ROOT / "docs" / "scenes").glob("*.toml"))


@pytest.fixture(scope="module")
def validator():
    schema = json.loads(SCHEMA_FILE.read_text(encoding="utf-8"))
    jsonschema.Draft7Validator.check_schema(schema)
    return jsonschema.Draft7Validator(schema)


def test_the_shipped_schema_file_is_what_the_models_generate():
    assert SCHEMA_FILE.read_text(encoding="utf-8") == schema_text(), \
        "regenerate it: vibsand run --schema > vibsand/scene.schema.json"


def test_vibsand_run_schema_prints_the_schema(capsys):
    assert main(["run", "--schema"]) == 0
    assert json.loads(capsys.readouterr().out) == scene_json_schema()


@pytest.mark.parametrize("path", SCENES, ids=[p.name for p in SCENES])
def test_builtin_and_documented_scenes_pass_the_json_schema(path, validator):
    d = tomllib.loads(path.read_text(encoding="utf-8"))
    errors = [f"{list(e.absolute_path)}: {e.message}" for e in validator.iter_errors(d)]
    assert not errors, errors


GOOD = {"periods": 10, "model": {"cells": 16, "effects": ["repose"]},
        "parameters": {"gamma": 2.0, "grid": {"omega": [1.5, 2.0], "cells": [16, 32]},
                       "random": {"method": "lhs", "samples": 2, "eta": [1.0, 3.0]}},
        "numerics": {"time_order": 1}, "verdict": {"last": 5}}

# (dotted key, bad value, the field the parser names): each refused by the JSON Schema too
BAD = [
    ("parameters.gamma", 9.5, "parameters.gamma"),
    ("parameters.D1", 0.0, "parameters.D1"),
    ("parameters.bogus", 1.0, "parameters.bogus"),
    ("parameters.grid.omega", [1.5, 200.0], "parameters.grid.omega[1]"),
    ("parameters.grid.gammma", [2.0], "parameters.grid.gammma"),
    ("parameters.random.cells", [8, 16], "parameters.random.cells"),
    ("model.cells", 4, "model.cells"),
    ("model.cells", "32", "model.cells"),
    ("model.effects", ["repose", "bogus"], "model.effects[1]"),
    ("model.geometry", "spherical", "model.geometry"),
    ("numerics.device", "gpu", "numerics.device"),
    ("numerics.time_order", max(TIME_ORDERS) + 1, "numerics.time_order"),
    ("numerics.safety", 0.0, "numerics.safety"),
    ("record.strobe_phase", 1.0, "record.strobe_phase"),
    ("record.snapshots", "yes", "record.snapshots"),
    ("initial.kind", "gaussian", "initial.kind"),
    ("seeds.repeats", 0, "seeds.repeats"),
    ("verdict.last", 3, "verdict.last"),
    ("ramp", {"gamma_min": 9.0, "gamma_max": 3.0, "levels": 3, "dwell": 4}, "ramp.gamma_min"),
    ("refine", {"tolerance": 0.1, "region": ["round"]}, "refine.region[0]"),
    ("refine", {"tolerance": 0.0}, "refine.tolerance"),
    ("colour", "red", "colour"),
    ("name", "a/b", "name"),
]


def _patched(dotted, value):
    import copy

    d = copy.deepcopy(GOOD)
    *path, key = dotted.split(".")
    t = d
    for part in path:
        t = t.setdefault(part, {})
    t[key] = value
    return d


def test_the_good_scene_passes_both(validator):
    assert not list(validator.iter_errors(GOOD))
    assert scene_from_dict(GOOD).numerics.time_order == 1


@pytest.mark.parametrize("dotted,value,field", BAD, ids=[b[0] for b in BAD])
def test_the_json_schema_refuses_what_the_parser_refuses(dotted, value, field, validator):
    d = _patched(dotted, value)
    with pytest.raises(InputError) as e:
        scene_from_dict(d)
    assert e.value.field == field
    assert list(validator.iter_errors(d)), f"the JSON Schema takes {dotted} = {value!r}"


def test_every_time_order_of_the_tableaus_is_a_scene_setting():
    for k in TIME_ORDERS:
        assert scene_from_dict(_patched("numerics.time_order", k)).numerics.time_order == k
    assert scene_from_dict({"periods": 1}).numerics.time_order == 2


def test_the_schema_takes_its_names_from_their_definitions():
    s = scene_json_schema()
    defs = s["definitions"]
    assert defs["NumericsTable"]["properties"]["time_order"]["enum"] == list(TIME_ORDERS)
    assert defs["InitialTable"]["properties"]["kind"]["enum"] == list(SCENE_IC_KINDS)
    assert defs["ModelTable"]["properties"]["effects"]["anyOf"][1]["items"]["enum"] == list(EFFECT_NAMES)
    params = defs["ParametersTable"]["properties"]
    assert [k for k in params if k in SPECS] == list(SPECS)
    for name, spec in SPECS.items():
        p = params[name]
        assert p["default"] == spec.default
        if spec.lo is not None:
            assert p["exclusiveMinimum" if spec.lo_open else "minimum"] == spec.lo
        if spec.hi is not None:
            assert p["exclusiveMaximum" if spec.hi_open else "maximum"] == spec.hi
    region = defs["RefineTable"]["properties"]["region"]["anyOf"][1]["items"]["enum"]
    assert region == list(VERDICTS)
