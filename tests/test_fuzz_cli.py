"""Fuzzing: arbitrary argument vectors at every subcommand, and arbitrary nested TOML documents at the scene
parser. No traceback, ever: a command ends with exit 0, or with one `vibsand: error:` line (exit 2 for bad
input, exit 1 for I/O), or argparse's own one-line error; the parser returns a Scene or raises InputError.

The budgets are fixed for the quick subset (VIBSAND_FUZZ_ARGS, VIBSAND_FUZZ_SCENES raise them); nothing is
computed: the solver, a run, a shoot and a continuation are replaced by a stand-in that stops the command, so
an example costs milliseconds. docs/reliability.md ("Fuzzing") has the measured campaign.
"""
import contextlib
import io
import os

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import text

from vibsand.cli.main import build_parser, main
from vibsand.errors import InputError
from vibsand.scan.scene import parse_scene, scene_text


class Computed(Exception):
    """Raised by the stand-ins: the command got past its checks and would compute."""


def _options():
    """{subcommand path: [option strings]} of the parser itself."""
    import argparse

    out = {}

    def walk(p, path):
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for name, sp in a.choices.items():
                    walk(sp, path + [name])
            elif a.option_strings:
                out.setdefault(tuple(path), []).extend(a.option_strings)
    walk(build_parser(), [])
    return {k: v for k, v in out.items() if k}


OPTIONS = _options()
COMMANDS = sorted(OPTIONS)
FILES = ["scene.toml", "run.h5", "fifo", "dir", "missing.h5", "text.txt", "/dev/null", "/dev/zero", "radial-oscillon",
         "default", "", " ", "-", "--", "a\nb", "x" * 300, "run.h5.lock", "dir/", "../run.h5"]
VALUES = st.one_of(
    st.sampled_from(["0", "1", "-1", "2", "1e300", "-1e300", "nan", "inf", "-inf", "1e-320", "0.5", "3.2", "abc",
                     "cpu", "cuda:0", "tpu", "gamma", "omega", "length", "oscillon", "1,2", "1:2", "2x3", "%s", "\x00"]),
    st.sampled_from(FILES),
    st.text(max_size=12),
    st.integers(-10**6, 10**6).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)


@st.composite
def argv(draw):
    cmd = list(draw(st.sampled_from(COMMANDS)))
    opts = OPTIONS[tuple(cmd)]
    out = list(cmd)
    for _ in range(draw(st.integers(0, 6))):
        kind = draw(st.sampled_from(["opt", "opt", "opt value", "value", "file"]))
        if kind == "opt":
            out.append(draw(st.sampled_from(opts)))
        elif kind == "opt value":
            out += [draw(st.sampled_from(opts)), draw(VALUES)]
        elif kind == "file":
            out.append(draw(st.sampled_from(FILES)))
        else:
            out.append(draw(VALUES))
    return out


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    (d / "scene.toml").write_text(text(name="fuzz", periods=4, model__cells=16, record=None, verdict__last=4,
                                       numerics={"threads": 1}))
    (d / "text.txt").write_text("not a scene\n")
    (d / "dir").mkdir()
    os.mkfifo(d / "fifo")
    with h5py.File(d / "run.h5", "w") as f:   # a foreign HDF5 file where a run's output is expected
        f["x"] = np.arange(3)
    return d


@pytest.fixture
def no_compute(monkeypatch):
    import vibsand.orbit.branch
    import vibsand.orbit.shoot
    import vibsand.scan.runner
    import vibsand.sim.solver

    def stop(*a, **k):
        raise Computed()

    monkeypatch.setattr(vibsand.sim.solver.Ensemble, "__init__", stop)
    monkeypatch.setattr(vibsand.scan.runner, "run_scene", stop)
    monkeypatch.setattr(vibsand.orbit.shoot, "newton", stop)
    monkeypatch.setattr(vibsand.orbit.branch, "continue_branch", stop)
    import vibsand.scan.reproduce as rp

    for name in dir(rp):
        if name.startswith("fig") or name in ("hysteresis",):
            monkeypatch.setattr(rp, name, stop)


def _call(args):
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            rc = main(args)
        except SystemExit as e:   # argparse (--help, --version, its one-line errors)
            rc = e.code
        except Computed:
            rc = "computed"
    return rc, err.getvalue()


def test_the_argument_fuzzer_reaches_every_subcommand():
    assert {c[0] for c in COMMANDS} >= {"run", "plot", "shoot", "continue", "verify", "theory", "units", "reproduce"}


@pytest.mark.heavy
def test_arbitrary_argument_vectors_never_end_in_a_traceback(folder, no_compute, monkeypatch):
    monkeypatch.chdir(folder)
    seen = []

    @settings(max_examples=int(os.environ.get("VIBSAND_FUZZ_ARGS", "300")), deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
    @given(argv())
    def one(args):
        before = sorted(os.listdir(folder))
        rc, err = _call(args)
        seen.append(rc)
        assert "Traceback" not in err, (args, err[-3000:])
        assert rc in (0, 1, 2, "computed", None), (args, rc, err)
        if rc in (1, 2):
            lines = [x for x in err.splitlines() if x.strip() and not x.startswith("Warp ")]
            assert len(lines) == 1 and lines[0].startswith("vibsand: error: "), (args, lines)
        if rc == 2:
            assert sorted(os.listdir(folder)) == before, args   # a refused command writes nothing

    one()
    names = [str(x) for x in seen]
    counts = {k: names.count(k) for k in sorted(set(names))}
    print(f"{len(seen)} argument vectors: {counts}")


KEYS = st.sampled_from(["name", "periods", "model", "parameters", "grid", "table", "initial", "record", "numerics",
                        "verdict", "ramp", "refine", "cells", "effects", "gamma", "omega", "x", "a", "b", "kind"])
LEAVES = st.one_of(st.integers(-10**9, 10**9), st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
                   st.text(max_size=8))
DOCS = st.recursive(LEAVES, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                    st.dictionaries(KEYS, inner, max_size=3)), max_leaves=40)


@pytest.mark.heavy
@settings(max_examples=int(os.environ.get("VIBSAND_FUZZ_SCENES", "300")), deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(KEYS, DOCS, max_size=5), st.integers(0, 40))
def test_arbitrary_nested_toml_documents_give_a_scene_or_an_input_error(d, depth):
    """Random documents from a strategy of keys, types and nestings, wrapped `depth` tables deep: the parser
    returns a Scene or raises InputError (the depth limit included), never anything else."""
    for _ in range(depth):
        d = {"a": d}
    try:
        src = scene_text(d)
    except (TypeError, ValueError):   # a value TOML cannot hold (scene_text's own refusal, not the parser's)
        return
    try:
        parse_scene(src)
    except InputError:
        pass
