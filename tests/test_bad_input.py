"""Bad input: every command-line option of every subcommand and the scene fields the scene tests do not
cover, each refused before any compute with exit code 2 and one line naming the field and the value; and a
property test that throws malformed and extreme scene files at `vibsand run` itself.

The parser-level property tests live in tests/test_scene.py (their garbage strategy `value` is reused
here); this file adds the run: a scene that parses must run to completion (or be refused cleanly by a
run-time check), one that does not must end with its InputError's field. docs/reliability.md ("Bad input")
has the audit table.
"""
import argparse
import datetime
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from support import scene
from test_scene import value as garbage  # the parser tests' recursive garbage (tests/ is on sys.path)

from vibsand.cli.main import build_parser, main
from vibsand.errors import InputError
from vibsand.scan.scene import load_scene, scene_text
from vibsand.sim.params import SPECS as _SPECS

GOOD_SCENE = scene(name="bad-input", periods=4, model__cells=16, record=None, verdict__last=4,
                   parameters={"v0": 0.5, "D1": 0.3, "D2": 0.3, "length": 10.0, "grid": {"omega": [1.5, 2.0]}},
                   numerics={"periods_per_launch": 2, "threads": 1})
GOOD = scene_text(GOOD_SCENE)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad-input")
    (d / "scene.toml").write_text(GOOD)
    (d / "text.txt").write_text("not a scene, not HDF5\n")
    (d / "binary.toml").write_bytes(b"\xff\xfe\x00\x01garbage")
    (d / "dir.png").mkdir()
    with h5py.File(d / "foreign.h5", "w") as f:
        f["x"] = np.arange(3)
    assert main(["run", str(d / "scene.toml"), "-o", str(d / "done.h5"), "--no-progress"]) == 0
    assert main(["run", str(d / "scene.toml"), "-o", str(d / "unstarted.h5"), "--no-progress",
                 "--max-batches", "0"]) == 0
    return d


def cli(argv, capsys):
    """(exit code, stdout, stderr lines) of vibsand.cli.main.main in this process, argparse exits included."""
    try:
        rc = main(argv)
    except SystemExit as e:
        rc = e.code
    out, err = capsys.readouterr()
    lines = [x for x in err.splitlines() if x.strip() and not x.startswith("Warp ")]  # Warp's no-CUDA notice
    return rc, out, lines


FIT = ["--B", "0.08", "--D1", "2.1", "--D2", "0.12", "--omega", "1"]
FLQ = ["theory", "floquet", "--q", "0.5", "--v0", "6"]
UNITS = ["units", "--h0-mm", "2.98"]

# (argv with {dir} for the fixture's directory, the start of the error line after "vibsand: error: ")
BAD = [
    # --- theory bounce
    (["theory", "bounce"], "gamma = None"),
    (["theory", "bounce", "--gamma", "abc"], "argument --gamma: invalid float value"),
    (["theory", "bounce", "--gamma", "nan"], "gamma = nan"),
    (["theory", "bounce", "--gamma", "inf"], "gamma = inf"),
    (["theory", "bounce", "--gamma", "-1"], "gamma = -1.0"),
    (["theory", "bounce", "--gamma", "8.5"], "gamma = 8.5"),
    (["theory", "bounce", "--plot", "f.jpg"], "plot = 'f.jpg'"),
    (["theory", "bounce", "--plot", "/no/such/dir/f.png"], "plot = '/no/such/dir/f.png'"),
    (["theory", "bounce", "--plot", "{dir}/dir.png"], "plot = '{dir}/dir.png'"),
    (["theory", "bounce", "--plot", "{dir}/f.png", "--gamma-min", "nan"], "gamma_min = nan"),
    (["theory", "bounce", "--plot", "{dir}/f.png", "--gamma-min", "-0.5"], "gamma_min = -0.5"),
    (["theory", "bounce", "--plot", "{dir}/f.png", "--gamma-max", "9"], "gamma_max = 9.0"),
    (["theory", "bounce", "--plot", "{dir}/f.png", "--gamma-min", "3", "--gamma-max", "2"], "gamma_max = 2.0"),
    (["theory", "bounce", "--plot", "{dir}/f.png", "--n", "1"], "n = 1"),
    (["theory", "bounce", "--plot", "{dir}/f.png", "--n", "200001"], "n = 200001"),
    (["theory", "bounce", "--plot", "{dir}/f.png", "--n", "1.5"], "argument --n: invalid int value"),
    (["theory", "bounce", "--gamma", "2.5", "--seed", "x"], "argument --seed: invalid int value"),
    (["theory", "bounce", "--gamma", "2.5", "--max-period", "0"], "max_period = 0"),
    (["theory", "bounce", "--gamma", "2.5", "--max-period", "4097"], "max_period = 4097"),
    (["theory", "bounce", "--gamma", "2.5", "--json", "yes"], "unrecognized arguments: yes"),
    # --- theory critical (the same four coefficients for neutral and floquet)
    (["theory", "critical", "--B", "0.08", "--D1", "2.1", "--D2", "0.12"], "the following arguments are required: --omega"),
    (["theory", "critical", "--B", "-1", "--D1", "2.1", "--D2", "0.12", "--omega", "1"], "B = -1.0"),
    (["theory", "critical", "--B", "nan", "--D1", "2.1", "--D2", "0.12", "--omega", "1"], "B = nan"),
    (["theory", "critical", "--B0", "-1", "--D1", "2.1", "--D2", "0.12", "--omega", "1"], "B = -1.0"),
    (["theory", "neutral", "--B0", "-1", "--D1", "2.1", "--D2", "0.12", "--omega", "1"], "B = -1.0"),
    (FLQ + ["--B0", "inf", "--D1", "2.1", "--D2", "0.12", "--omega", "1"], "B = inf"),
    (["theory", "critical", "--B", "0.08", "--D1", "0", "--D2", "0.12", "--omega", "1"], "D1 = 0.0"),
    (["theory", "critical", "--B", "0.08", "--D1", "inf", "--D2", "0.12", "--omega", "1"], "D1 = inf"),
    (["theory", "critical", "--B", "0.08", "--D1", "2.1", "--D2", "-0.1", "--omega", "1"], "D2 = -0.1"),
    (["theory", "critical", "--B", "0.08", "--D1", "2.1", "--D2", "0.12", "--omega", "0"], "omega = 0.0"),
    (["theory", "critical", "--B", "0.08", "--D1", "2.1", "--D2", "0.12", "--omega", "-2.5"], "omega = -2.5"),
    (["theory", "critical", "--B", "0.08", "--D1", "2.1", "--D2", "1e300", "--omega", "1"], "delta = "),
    (["theory", "neutral", "--B", "0.08", "--D1", "inf", "--D2", "0.12", "--omega", "1"], "D1 = inf"),
    (FLQ + ["--B", "0", "--D1", "2.1", "--D2", "0", "--omega", "1"], "D2 = 0.0"),
    # --- theory neutral
    (["theory", "neutral"] + FIT + ["--q-min", "0"], "q_min = 0.0"),
    (["theory", "neutral"] + FIT + ["--q-min", "nan"], "q_min = nan"),
    (["theory", "neutral"] + FIT + ["--q-min", "-1"], "q_min = -1.0"),
    (["theory", "neutral"] + FIT + ["--q-max", "-1"], "q_max = -1.0"),
    (["theory", "neutral"] + FIT + ["--q-min", "2", "--q-max", "1"], "q_max = 1.0"),
    (["theory", "neutral"] + FIT + ["--q-min", "1e305", "--q-max", "1e306"], "q_min = 1e+305"),
    (["theory", "neutral"] + FIT + ["--n", "1"], "n = 1"),
    (["theory", "neutral"] + FIT + ["--n", "100001"], "n = 100001"),
    (["theory", "neutral"] + FIT + ["--plot", "curve.svg"], "plot = 'curve.svg'"),
    (["theory", "neutral"] + FIT + ["--plot", "/no/such/dir/n.png"], "plot = '/no/such/dir/n.png'"),
    # --- theory floquet
    (["theory", "floquet", "--v0", "6"] + FIT, "the following arguments are required: --q"),
    (["theory", "floquet", "--q", "-1", "--v0", "6"] + FIT, "q = -1.0"),
    (["theory", "floquet", "--q", "nan", "--v0", "6"] + FIT, "q = nan"),
    (["theory", "floquet", "--q", "1e300", "--v0", "6"] + FIT, "q = 1e+300"),
    (["theory", "floquet", "--q", "0.5", "--v0", "-6"] + FIT, "v0 = -6.0"),
    (["theory", "floquet", "--q", "0.5", "--v0", "inf"] + FIT, "v0 = inf"),
    (["theory", "floquet", "--q", "0.5", "--v0", "1e300", "--json"] + FIT, "v0 = 1e+300"),
    (FLQ + FIT + ["--geometry", "sphere"], "geometry = 'sphere'"),
    (FLQ + FIT + ["--simulate", "--device", "tpu"], "--device = 'tpu'"),
    (FLQ + FIT + ["--simulate", "--device", "cuda:9"], "--device = 'cuda:9'"),
    (["theory", "floquet", "--q", "0", "--v0", "6"] + FIT + ["--simulate"], "q = 0.0"),
    (["theory", "floquet", "--q", "100", "--v0", "6"] + FIT + ["--simulate"], "q = 100.0"),
    (FLQ + ["--B", "1e8", "--D1", "2.1", "--D2", "0.12", "--omega", "1", "--simulate"], "B = 100000000.0"),
    (FLQ + ["--B", "0.08", "--D1", "1e6", "--D2", "0.12", "--omega", "1", "--simulate"], "D1 = 1000000.0"),
    (FLQ + ["--B", "0.08", "--D1", "2.1", "--D2", "0.12", "--omega", "1e-6", "--simulate"], "omega = 1e-06"),
    # --- units
    (["units", "--freq-hz", "30"], "the following arguments are required: --h0-mm"),
    (["units", "--h0-mm", "0", "--freq-hz", "30"], "h0_mm = 0.0"),
    (["units", "--h0-mm", "-1", "--freq-hz", "30"], "h0_mm = -1.0"),
    (["units", "--h0-mm", "nan", "--freq-hz", "30"], "h0_mm = nan"),
    (["units", "--h0-mm", "1e-320", "--freq-hz", "30"], "h0_mm = 1e-320"),
    (["units", "--h0-mm", "x", "--freq-hz", "30"], "argument --h0-mm: invalid float value"),
    (UNITS, "freq_hz = None"),
    (UNITS + ["--freq-hz", "0"], "freq_hz = 0.0"),
    (UNITS + ["--freq-hz", "inf"], "freq_hz = inf"),
    (UNITS + ["--freq-hz", "1e101"], "freq_hz = 1e+101"),
    (UNITS + ["--freq-hz", "30", "--wavelength-mm", "0"], "wavelength_mm = 0.0"),
    (UNITS + ["--omega", "1", "--wavelength-mm", "10"], "wavelength_mm = 10.0"),
    (UNITS + ["--omega", "0"], "omega = 0.0"),
    (UNITS + ["--freq-hz", "30", "--omega", "1"], "omega = 1.0"),
    (UNITS + ["--omega", "1", "--q", "-2"], "q = -2.0"),
    (UNITS + ["--freq-hz", "30", "--q", "2"], "q = 2.0"),
    (UNITS + ["--omega", "1", "--q", "2", "--lambda-h0", "3"], "q = 2.0"),
    (UNITS + ["--omega", "1", "--lambda-h0", "inf"], "lambda_h0 = inf"),
    (UNITS + ["--omega", "1", "--lambda-h0", "0"], "lambda_h0 = 0.0"),
    # --- run (scene fields: tests/test_scene.py and SCENE_BAD below)
    (["run", "{dir}/no-such.toml"], "scene = '{dir}/no-such.toml'"),
    (["run", "no-such-builtin"], "scene = 'no-such-builtin'"),
    (["run", "{dir}"], "scene = '{dir}'"),
    (["run", "{dir}/binary.toml"], "scene = '{dir}/binary.toml'"),
    (["run", "{dir}/text.txt"], "scene = '{dir}/text.txt'"),
    (["run", "{dir}/scene.toml", "-o", ""], "--output = ''"),
    (["run", "{dir}/scene.toml", "-o", "{dir}"], "output = '{dir}'"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/no/such/o.h5"], "output = '{dir}/no/such/o.h5'"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/text.txt/o.h5"], "output = '{dir}/text.txt/o.h5'"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/text.txt"], "output = '{dir}/text.txt'"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/foreign.h5"], "output = '{dir}/foreign.h5'"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/o.h5", "--device", "tpu"], "--device = 'tpu'"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/o.h5", "--device", "cuda:7"], "--device = 'cuda:7'"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/o.h5", "--device", ""], "--device = ''"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/o.h5", "--batch-size", "0"], "--batch-size = 0"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/o.h5", "--batch-size", "100001"], "--batch-size = 100001"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/o.h5", "--batch-size", "two"], "argument --batch-size: invalid int"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/o.h5", "--threads", "0"], "--threads = 0"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/o.h5", "--threads", "1025"], "--threads = 1025"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/o.h5", "--max-batches", "-1"], "--max-batches = -1"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/o.h5", "--max-batches", "1e3"], "argument --max-batches: invalid int"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/o.h5", "--workers", "0"], "--workers = '0'"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/o.h5", "--workers", "1025"], "--workers = '1025'"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/o.h5", "--workers", "many"], "--workers = 'many'"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/o.h5", "--workers", "2", "--threads", "2"], "--threads = 2"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/o.h5", "--scheduler", "nowhere"], "--scheduler = 'nowhere'"),
    (["run", "{dir}/scene.toml", "-o", "{dir}/o.h5", "--workers", "2", "--scheduler", "tcp://x:1"], "--workers = 2"),
    (["run", "{dir}/scene.toml", "--check", "--batch-size", "0"], "--batch-size = 0"),
    (["run", "{dir}/scene.toml", "--bogus"], "unrecognized arguments: --bogus"),
    # --- verify
    (["verify", "{dir}/no-such.h5"], "file = '{dir}/no-such.h5': does not exist"),
    (["verify", "{dir}"], "file = '{dir}': is a directory"),
    (["verify", "{dir}/text.txt"], "file = '{dir}/text.txt': is not a readable HDF5 file"),
    (["verify", "{dir}/foreign.h5"], "file = '{dir}/foreign.h5': is not a vibsand output"),
    (["verify", "{dir}/done.h5", "--bogus"], "unrecognized arguments: --bogus"),
    # --- shoot
    (["shoot", "{dir}/no-such.h5"], "FILE.h5 = '{dir}/no-such.h5'"),
    (["shoot", "{dir}/text.txt"], "FILE.h5 = '{dir}/text.txt'"),
    (["shoot", "{dir}/done.h5", "--member", "5"], "--member = 5"),
    (["shoot", "{dir}/done.h5", "--select", "oscillon"], "--select = 'oscillon'"),
    (["shoot", "{dir}/done.h5", "--select", "wobbly"], "--select = 'wobbly'"),
    (["shoot", "{dir}/done.h5", "--periods", "0"], "--periods = 0"),
    (["shoot", "{dir}/done.h5", "--device", "cuda:7"], "--device = 'cuda:7'"),
    (["shoot", "{dir}/done.h5", "--tol", "0"], "--tol = 0.0"),
    (["shoot", "{dir}/done.h5", "--max-iter", "-1"], "--max-iter = -1"),
    (["shoot", "{dir}/done.h5", "-o", "{dir}/text.txt/s.h5"], "-o = '{dir}/text.txt/s.h5'"),
    (["shoot", "{dir}/done.h5", "-o", "{dir}"], "-o = '{dir}'"),
    # --- continue
    (["continue", "{dir}/no-such.h5", "--param", "D1", "--to", "1", "-o", "{dir}/b.h5"], "FILE.h5 = '{dir}/no-such.h5'"),
    (["continue", "{dir}/done.h5", "--member", "9", "--param", "D1", "--to", "1", "-o", "{dir}/b.h5"], "--member = 9"),
    (["continue", "{dir}/done.h5", "--select", "oscillon", "--param", "D1", "--to", "1", "-o", "{dir}/b.h5"],
     "--select = 'oscillon'"),
    (["continue", "{dir}/done.h5", "--periods", "65", "--param", "D1", "--to", "1", "-o", "{dir}/b.h5"],
     "--periods = 65"),
    (["continue", "{dir}/done.h5", "--device", "cuda:7", "--param", "D1", "--to", "1", "-o", "{dir}/b.h5"],
     "--device = 'cuda:7'"),
    (["continue", "{dir}/done.h5", "--param", "length", "--to", "1", "-o", "{dir}/b.h5"], "--param = 'length'"),
    (["continue", "{dir}/done.h5", "--param", "gamma", "--to", "3.9", "-o", "{dir}/b.h5"], "--to = 3.9"),
    (["continue", "{dir}/done.h5", "--param", "D1", "--to", "-1", "-o", "{dir}/b.h5"], "--to = -1.0"),
    (["continue", "{dir}/done.h5", "--param", "D1", "--to", "1", "--step", "0", "-o", "{dir}/b.h5"], "--step = 0.0"),
    (["continue", "{dir}/done.h5", "--param", "D1", "--to", "1", "--max-step", "0.001", "-o", "{dir}/b.h5"],
     "--max-step = 0.001"),
    (["continue", "{dir}/done.h5", "--param", "D1", "--to", "1", "--max-points", "1", "-o", "{dir}/b.h5"],
     "--max-points = 1"),
    (["continue", "{dir}/done.h5", "--param", "D1", "--to", "1", "-o", "{dir}/text.txt/b.h5"],
     "-o = '{dir}/text.txt/b.h5'"),
    (["continue", "{dir}/done.h5", "--param", "D1", "--to", "1"], "-o = 'missing': continue needs -o BRANCH.h5"),
    (["continue", "{dir}/done.h5", "--fold", "saddle", "--param", "gamma"], "argument --fold: invalid choice: 'saddle'"),
    (["continue", "{dir}/done.h5", "--fold", "--param", "gamma", "--param2", "p1", "--to2", "1"],
     "--param2 = 'p1': must be one of gamma"),
    (["continue", "{dir}/done.h5", "--param", "alpha", "--to", "0.5", "-o", "{dir}/alpha.h5"], "--param = 'alpha'"),
    (["continue", "{dir}/done.h5", "--fold", "--param", "gamma", "--param2", "alpha", "--to2", "0.5"],
     "--param2 = 'alpha'"),
    (["continue", "{dir}/done.h5", "--fold", "--param", "gamma", "--param2", "B1", "--to2", "-3"],
     "--to2: B1 = -3.0: allowed range is [0, inf]"),
    (["continue", "{dir}/done.h5", "--fold", "--param", "gamma", "--param2", "B1", "--to2", "13", "--min-step", "0"],
     "--min-step = 0.0"),
    # --- plot
    (["plot", "{dir}/no-such.h5"], "file = '{dir}/no-such.h5'"),
    (["plot", "{dir}"], "file = '{dir}'"),
    (["plot", "{dir}/text.txt"], "file = '{dir}/text.txt'"),
    (["plot", "{dir}/foreign.h5"], "file = '{dir}/foreign.h5'"),
    (["plot", "{dir}/unstarted.h5"], "file = '{dir}/unstarted.h5'"),
    (["plot", "{dir}/done.h5", "-o", "{dir}/text.txt"], "-o = '{dir}/text.txt'"),
    (["plot", "{dir}/done.h5", "-o", "{dir}/text.txt/sub"], "-o = '{dir}/text.txt/sub'"),
    (["plot", "{dir}/done.h5", "--member", "-1"], "--member = -1"),
    (["plot", "{dir}/done.h5", "--member", "2"], "--member = 2"),
    (["plot", "{dir}/done.h5", "--member", "first"], "argument --member: invalid int"),
    (["plot", "{dir}/done.h5", "--x", "bogus"], "--x = 'bogus'"),
    (["plot", "{dir}/done.h5", "--y", "temperature"], "--y = 'temperature'"),
    (["plot", "{dir}/done.h5", "--branch", "{dir}/text.txt"], "--branch = '{dir}/text.txt'"),
    (["plot", "{dir}/done.h5", "--branch", "{dir}/done.h5"], "--branch = '{dir}/done.h5'"),
    # --- reproduce
    (["reproduce", "--out", "{dir}/text.txt"], "--out = '{dir}/text.txt'"),
    (["reproduce", "--out", "{dir}/text.txt/figs"], "--out = '{dir}/text.txt/figs'"),
    (["reproduce", "--out", "/proc/vibsand-figs"], "--out = '/proc/vibsand-figs'"),
    (["reproduce", "--quick", "--fast"], "unrecognized arguments: --fast"),
    # --- no subcommand
    ([], "the following arguments are required: COMMAND"),
    (["simulate"], "argument COMMAND: invalid choice: 'simulate'"),
]


def _fill(x, d):
    return x.replace("{dir}", str(d))


def _listing(d):
    return sorted(str(p.relative_to(d)) for p in d.rglob("*"))


@pytest.mark.parametrize("argv,start", BAD, ids=[" ".join(a)[:60] or "(none)" for a, _ in BAD])
def test_bad_option_exits_2_with_one_line_naming_it_before_any_compute(argv, start, files, capsys, monkeypatch):
    import vibsand.sim.solver

    monkeypatch.setattr(vibsand.sim.solver.Ensemble, "__init__", lambda *a, **k: pytest.fail("an ensemble was built"))
    argv = [_fill(a, files) for a in argv]
    before = _listing(files)
    rc, out, lines = cli(argv, capsys)
    assert rc == 2, (rc, out, lines)
    assert len(lines) == 1, lines
    assert lines[0].startswith("vibsand: error: " + _fill(start, files)), lines[0]
    assert _listing(files) == before            # nothing written: no output, no plot, no temporary file


def _options():
    """(subcommand path, option string) of every option that takes a value, from the parser itself."""
    out = []

    def walk(p, path):
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for name, sp in a.choices.items():
                    walk(sp, path + [name])
            elif a.option_strings and a.nargs != 0:
                out.append((" ".join(path), a.option_strings[-1]))
            elif not a.option_strings and not isinstance(a, argparse._SubParsersAction):
                out.append((" ".join(path), a.dest))
    walk(build_parser(), [])
    return out


def test_every_option_of_every_subcommand_has_a_bad_input_row():
    covered = set()
    for argv, _ in BAD:
        path = " ".join(argv[:2]) if argv[:1] == ["theory"] else " ".join(argv[:1])
        covered |= {(path, {"-o": "--output"}.get(a, a)) for a in argv if a.startswith("-")}
        if argv[:1] in (["run"], ["plot"], ["verify"], ["shoot"], ["continue"]) and len(argv) > 1 \
                and not argv[1].startswith("-"):
            covered.add((path, {"run": "scene", "plot": "file", "verify": "file", "shoot": "file",
                                "continue": "file"}[argv[0]]))
    missing = [po for po in _options() if po not in covered]
    assert not missing, missing


@pytest.mark.parametrize("argv", [
    ["theory", "bounce", "--gamma", "x"],
    ["theory", "neutral"] + FIT + ["--plot", "/no/such/dir/n.png"],
    ["theory", "floquet", "--q", "0.5", "--v0", "1e300", "--json"] + FIT,
    ["units", "--h0-mm", "1e-320", "--freq-hz", "30"],
    ["plot", "/"],
    ["reproduce", "--out", "/proc/vibsand-figs"],
    ["run", "{dir}/scene.toml", "-o", ""],
])
def test_bad_options_in_a_subprocess_have_one_line_and_no_traceback(argv, files):
    argv = [_fill(a, files) for a in argv]
    r = subprocess.run([sys.executable, "-m", "vibsand", *argv], capture_output=True, text=True, timeout=120,
                       cwd=files)
    lines = [x for x in r.stderr.splitlines() if x.strip() and not x.startswith("Warp ")]
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("vibsand: error: "), r.stderr
    assert r.stdout == ""


def test_extreme_but_valid_theory_input_answers_without_warnings(capsys):
    rc, out, lines = cli(["theory", "neutral"] + FIT + ["--q-min", "1e-300", "--q-max", "1e300", "--n", "50"], capsys)
    assert rc == 0 and not lines and "unreachable" in out
    rc, out, lines = cli(["theory", "critical", "--B", "1e300", "--D1", "2.1", "--D2", "0.12", "--omega", "1"], capsys)
    assert rc == 0 and not lines and "Gamma_c             = unreachable" in out
    rc, out, lines = cli(["units", "--h0-mm", "1e-100", "--freq-hz", "1e100", "--json"], capsys)
    assert rc == 0 and not lines and all(math.isfinite(v) for v in json.loads(out).values())


# ------------------------------------------------------------ scene fields the scene tests do not try
DEL = None   # support.scene removes a key given None
SCENE_BAD = [  # ({dotted key: value, DEL to remove}, start of the error line)
    ({"name": "a/b"}, "name = 'a/b'"),
    ({"name": "../up"}, "name = '../up'"),
    ({"name": ".hidden"}, "name = '.hidden'"),
    ({"name": " padded"}, "name = ' padded'"),
    ({"name": "nul\x00byte"}, "name = 'nul\\x00byte'"),
    ({"name": "line\nbreak"}, "name = 'line\\nbreak'"),
    ({"periods": 10**8, "verdict.last": DEL}, "periods = 100000000"),        # 8.8 GB of observables per member
    ({"periods": 10**8 + 1}, "periods = 100000001"),                         # beyond the schema's 1e8
    ({"periods": 2000, "model.cells": 2**20, "record.snapshots": True}, "record.snapshot_every = 1"),  # 34 GB
    ({"numerics.device": "cuda:7"}, "numerics.device = 'cuda:7'"),
    ({"numerics.device": "gpu"}, "numerics.device = 'gpu'"),
    ({"numerics.safety": 1.5}, "numerics.safety = 1.5"),
    ({"numerics.periods_per_launch": 0}, "numerics.periods_per_launch = 0"),
    ({"numerics.threads": -1}, "numerics.threads = -1"),
    ({"model.ball_seed": -1}, "model.ball_seed = -1"),
    ({"parameters.length": 0.0}, "parameters.length = 0.0"),
    ({"parameters.omega": 100.5, "parameters.grid": DEL}, "parameters.omega = 100.5"),
    ({"parameters.ic_depth": 1.0}, "parameters.ic_depth = 1.0"),
    ({"parameters.alpha": 0.5}, "parameters.alpha = 0.5"),             # a planar layer has no metric exponent
    ({"parameters.alpha": 1.5, "model.geometry": "radial"}, "parameters.alpha = 1.5"),
    ({"parameters.D1": DEL, "parameters.random": {"method": "lhs", "samples": 3, "D1": [1.0, 0.5]}},
     "parameters.random.D1[1] = 0.5"),
    ({"parameters.v0": DEL, "parameters.table": {"v0": [0.1, 0.2], "B0": [0.3]}}, "parameters.table.B0 = '<1 values>'"),
    ({"seeds.base": 2**31 - 1, "seeds.repeats": 2}, "seeds.base = 2147483647"),
    ({"periods": DEL, "model.drive": "ball", "parameters.grid": DEL, "verdict.last": DEL,
      "ramp": {"gamma_min": 2.0, "gamma_max": 3.0, "levels": 100000, "dwell": 10000}}, "ramp = "),
    ({"refine": {"tolerance": 0.0}}, "refine.tolerance = 0.0"),
    ({"parameters.grid": {"omega": [1.5, 5e-324]}}, "parameters.grid.omega = 5e-324"),   # 2 pi/omega overflows
    ({"parameters.length": 0.001}, "parameters.length = 0.001"),     # ~1e10 time steps per period: refused
    ({"parameters.D1": 1e10}, "parameters.D1 = 10000000000.0"),
    ({"parameters.grid": DEL, "parameters.omega": 1e-8}, "parameters.omega = 1e-08"),
    ({"initial.kind": "state"}, "initial.file = None"),
    ({"initial.kind": "state", "initial.file": "no-such.h5"}, "initial.file = 'no-such.h5'"),
    ({"initial.file": "radial-oscillon"}, "initial.file = 'radial-oscillon'"),
    ({"initial.kind": "state", "initial.file": "radial-oscillon"}, "model.geometry = 'planar'"),
    ({"initial.kind": "state", "initial.file": "radial-oscillon", "initial.member": 3, "model.geometry": "radial"},
     "initial.member = 3"),
    ({"initial.kind": "state", "initial.file": "radial-oscillon", "initial.select": "flat", "model.geometry": "radial"},
     "initial.select = 'flat'"),
]


@pytest.mark.parametrize("patch,start", SCENE_BAD, ids=[s for _, s in SCENE_BAD])
def test_bad_scene_field_exits_2_naming_it(patch, start, tmp_path, capsys, monkeypatch):
    import vibsand.sim.solver

    monkeypatch.setattr(vibsand.sim.solver.Ensemble, "__init__", lambda *a, **k: pytest.fail("an ensemble was built"))
    d = scene(GOOD_SCENE, **{dotted.replace(".", "__"): val for dotted, val in patch.items()})
    sf = tmp_path / "s.toml"
    sf.write_text(scene_text(d))
    rc, out, lines = cli(["run", str(sf), "-o", str(tmp_path / "o.h5"), "--no-progress"], capsys)
    assert rc == 2 and len(lines) == 1, (rc, lines, sf.read_text())
    assert lines[0].startswith("vibsand: error: " + start), lines[0]
    assert os.listdir(tmp_path) == ["s.toml"]     # no output, no temporary file


def test_builtin_scenes_pass_the_run_time_checks():
    from vibsand.scan.runner import check_cost, check_memory, steps_per_period
    from vibsand.scan.scene import builtin_names

    for name in builtin_names():
        sc = load_scene(name)
        check_memory(sc)
        check_cost(sc)
        assert steps_per_period(sc).max() < 1e4, name   # four orders of magnitude below the limit


# ------------------------------------------------------- property test: malformed scenes at the run
BASE = {
    "name": "fuzz", "periods": 2,
    "model": {"cells": 16, "effects": ["saturation", "advection"], "drive": "delta"},
    "parameters": {"v0": 0.5, "D1": 0.3, "D2": 0.3, "length": 10.0, "grid": {"omega": [1.5, 2.0]}},
    "initial": {"noise": 0.01},
    "record": {"snapshots": True},
    "numerics": {"periods_per_launch": 1, "batch_size": 1, "threads": 1},
}
# every key of the schema (docs/scenes.md), by table
SCHEMA = {
    "": ["name", "description", "periods"],
    "model": ["geometry", "boundary", "cells", "effects", "drive", "ball_seed"],
    "parameters": ["gamma", "omega", "D1", "D2", "B0", "B1", "kappa", "eta", "v_f", "p1", "p2", "length", "v0",
                   "ic_amp", "ic_width", "ic_depth", "ic_center", "noise"],
    "parameters.grid": ["omega", "v0", "cells", "length", "noise", "gamma"],
    "parameters.table": ["D1", "B0", "cells", "ic_amp"],
    "parameters.random": ["method", "samples", "seed", "D2", "length"],
    "seeds": ["base", "repeats", "mode"],
    "initial": ["kind", "ic_amp", "ic_width", "ic_depth", "ic_center", "noise"],
    "record": ["strobe_phase", "snapshots", "snapshot_every", "final_state"],
    "numerics": ["precision", "safety", "device", "periods_per_launch", "batch_size", "threads"],
    "verdict": ["last", "flat_amp", "excite_threshold", "extent_fraction", "period2_ratio", "d1_min", "steady_tol",
                "localized_amp"],
    "ramp": ["mode", "gamma_min", "gamma_max", "step", "levels", "dwell", "rate", "update_every", "down",
             "reinject_noise"],
    "refine": ["parameters", "tolerance", "rounds", "region", "max_members"],
}
# settings that select a kernel: only their base value or invalid ones (a new valid one compiles for seconds)
STRUCTURAL_BAD = {
    "geometry": ["spherical", "", 1], "boundary": ["open", "wall ", True], "effects": [["repose", "repose"],
    ["bogus"], "some", ["contact"], 3], "precision": ["float16", "double"], "kind": ["gaussian", None],
    "drive": ["ball", "kick", 0],
}
EXTREME = [0, 1, 2, 3, -1, 4, 16, 0.0, -0.0, 0.5, 1.0000001, 0.9999999, 1e-300, 5e-324, 1e-12, 1e12, 1e300,
           1.7976931348623157e308, -1e300, math.nan, math.inf, -math.inf, 7, 8.0, 8.000001, 100.0, 100.000001,
           1000.0, 1e6, 2**31 - 1, 2**31, 2**63 - 1, -(2**63), 10**8, 10**8 + 1, 2**20, 2**20 + 1]
WRONG = ["", "x", "1", "all", "none", True, False, [], [1, 2], [0.5, math.nan], [[1]], {}, {"start": 1, "stop": 2},
         {"start": 0.1, "stop": 2, "num": 3, "log": True}, {"lo": 1, "hi": 0}, datetime.datetime(2024, 1, 1)]


# the allowed ranges of the other numeric fields (docs/scenes.md), for values at and just beyond their ends
BOUNDS = {"cells": (8, 2**20), "periods": (1, 10**8), "ball_seed": (0, 2**31 - 1), "safety": (0.0, 1.0),
          "strobe_phase": (0.0, 1.0), "snapshot_every": (1, 10**8), "periods_per_launch": (1, 10**5),
          "batch_size": (1, 10**5), "threads": (0, 1024), "last": (4, 10**7), "base": (0, 2**31 - 1),
          "repeats": (1, 2 * 10**6), "samples": (1, 2 * 10**6), "seed": (0, 2**63 - 1), "dwell": (1, 10**7),
          "levels": (2, 10**5), "rounds": (1, 4 * 10**5), "max_members": (1, 2 * 10**6)}


def _ends(key):
    if key in _SPECS:
        sp = _SPECS[key]
        lo = 0.0 if sp.lo is None else sp.lo
        inside_lo = math.nextafter(lo, math.inf) if sp.lo_open else lo
        hi = 1e300 if sp.hi is None else sp.hi
        inside_hi = math.nextafter(hi, -math.inf) if sp.hi_open else hi
        return [inside_lo, inside_hi, math.nextafter(inside_lo, -math.inf), math.nextafter(inside_hi, math.inf),
                5e-324, 1e-300, sp.default]
    if key in BOUNDS:
        lo, hi = BOUNDS[key]
        if isinstance(lo, float):
            return [lo, hi, math.nextafter(lo, math.inf), math.nextafter(hi, -math.inf), -1e-300, 1.0000000000000002]
        return [lo, hi, lo - 1, hi + 1, float(lo), lo + 0.5]
    return [0, 1, -1]


def _inside(key):
    return [x for x in _ends(key)[:2] + _ends(key)[-1:]]


def leaf_for(key, valid=False):
    if valid and key not in STRUCTURAL_BAD:      # the ends of the allowed range: a scene that should run
        return st.sampled_from(_inside(key))
    if key in STRUCTURAL_BAD:
        return st.sampled_from(STRUCTURAL_BAD[key])
    return st.one_of(st.sampled_from(_ends(key)), st.sampled_from(_ends(key)), st.sampled_from(EXTREME),
                     st.sampled_from(WRONG), garbage, st.lists(st.sampled_from(_ends(key) + EXTREME[:8]), min_size=1,
                                                               max_size=3))


@st.composite
def mutated(draw):
    import copy

    d = copy.deepcopy(BASE)
    valid = draw(st.booleans())
    event("values: " + ("ends of the allowed ranges" if valid else "anything"))
    for _ in range(draw(st.integers(1, 3))):
        table = draw(st.sampled_from(sorted(SCHEMA)))
        keys = SCHEMA[table] if valid else SCHEMA[table] + ["bogus_key"]
        if valid:
            keys = [k for k in keys if k not in STRUCTURAL_BAD and (k in BOUNDS or k in _SPECS)]
            if not keys or table in ("ramp", "refine", "parameters.random", "parameters.table"):
                continue
        key = draw(st.sampled_from(keys))
        parent = d
        for part in [p for p in table.split(".") if p]:
            nxt = parent.get(part)
            if not isinstance(nxt, dict):
                nxt = parent[part] = {}
            parent = nxt
        op = "set" if valid else draw(st.sampled_from(["set", "set", "set", "del", "table"]))
        if op == "set":
            parent[key] = copy.deepcopy(draw(leaf_for(key, valid)))   # never share the pools' lists and dicts
        elif op == "del":
            parent.pop(key, None)
        elif table:                                # the whole table replaced by a value
            head, _, last = table.rpartition(".")
            holder = d
            for part in [p for p in head.split(".") if p]:
                holder = holder[part]
            holder[last] = copy.deepcopy(draw(leaf_for(last)))
    return d


@st.composite
def scene_bytes(draw):
    text = scene_text(draw(mutated())).encode("ascii")
    how = draw(st.sampled_from(["as is"] * 12 + ["truncate", "garble", "not utf-8", "duplicate a line"]))
    if how == "truncate":
        text = text[: draw(st.integers(0, len(text)))]
    elif how == "garble":
        i = draw(st.integers(0, len(text)))
        text = text[:i] + draw(st.sampled_from([b"=", b"[", b"]", b'"', b"\n[model]\n", b"{", b"\\", b"\x00"])) + text[i:]
    elif how == "not utf-8":
        i = draw(st.integers(0, len(text)))
        text = text[:i] + b"\xff\xfe" + text[i:]
    elif how == "duplicate a line":
        lines = text.split(b"\n")
        lines.append(lines[draw(st.integers(0, len(lines) - 1))])
        text = b"\n".join(lines)
    event(f"text: {how}")
    return text


BUDGET = 3e6  # cell-steps of a fuzzed run (~0.3 s on the 2-core CPU); costlier scenes are only --check'ed


def run_cost(sc) -> float:
    """Cell-steps the run will take, from the flat layer's stability rate (kernels/step.py). Members whose
    first step is under the 1e-12 T floor are frozen at once (cheap); the others step at dt ~ safety/rate."""
    p = sc.members.params
    n = np.asarray(sc.members.structural["cells"], dtype=float)
    with np.errstate(all="ignore"):
        inv_dx = n / p["length"]
        kick = np.where(np.asarray(sc.members.structural["drive"]) == "ball", 15.0 / p["omega"], p["v0"])
        rate = 2 * np.maximum(p["D1"], p["D2"]) * inv_dx**2 + (kick + p["ic_amp"] + 1.0) * inv_dx + p["B0"]
        steps = 2 * np.pi / p["omega"] * rate / sc.numerics.safety
    frozen = steps > 1e13
    return float(np.where(frozen, 0.0, 4 * steps * n).sum() * sc.periods + sc.size * sc.periods * 1e3)


@settings(max_examples=int(os.environ.get("VIBSAND_FUZZ_EXAMPLES", "250")), deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@pytest.mark.heavy
@given(scene_bytes())
def test_malformed_and_extreme_scene_files_at_vibsand_run(raw):
    """Only three outcomes: a completed run (exit 0), a clean InputError naming its field (exit 2, one line,
    nothing written), or a clean I/O error (exit 1, one line). Any exception fails the test."""
    import contextlib
    import io

    with tempfile.TemporaryDirectory() as td:
        sf, out = Path(td) / "fuzz.toml", Path(td) / "out.h5"
        sf.write_bytes(raw)
        try:
            sc, expected = load_scene(str(sf)), None
        except InputError as e:
            sc, expected = None, e
        check = sc is not None and run_cost(sc) > BUDGET
        event("parse: " + ("InputError" if expected else "ok, --check only" if check else "ok, run"))
        argv = ["run", str(sf), "-o", str(out), "--no-progress"] + (["--check"] if check else [])
        err, so = io.StringIO(), io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(so):
            try:
                rc = main(argv)
            except SystemExit as e:
                rc = e.code
        lines = [x for x in err.getvalue().splitlines() if x.strip() and not x.startswith("Warp ")]
        if rc == 0:
            assert expected is None
            if not check:
                with h5py.File(out, "r") as f:
                    assert f.attrs["complete"] == 1 and f["members/done"][...].all()
                    assert f["members/verdict"][...].min() >= 0
        elif rc == 2:
            assert len(lines) == 1 and lines[0].startswith("vibsand: error: ") and " = " in lines[0], lines
            if expected is not None:  # (the printed line has its whitespace runs collapsed to one space)
                head = " ".join(f"vibsand: error: {expected.field} =".split())
                assert " ".join(lines[0].split()).startswith(head), (lines[0], expected)
            assert not out.exists()
            event("exit 2: " + lines[0].split(" = ")[0][len("vibsand: error: "):].split("[")[0].split(".")[0])
        elif rc == 1:
            assert len(lines) == 1 and lines[0].startswith("vibsand: error: "), lines
        else:
            pytest.fail(f"exit code {rc}: {lines}")


# ------------------------------------------------------------------- inputs are checked like outputs
# Only regular files are read (links followed): a FIFO, a device or a socket is refused before anything
# opens it (before: a FIFO hung every command for ever, /dev/zero as a scene read until memory ran out); a
# scene is at most vibsand.io.outpath.SCENE_MAX_BYTES and nests at most vibsand.scan.scene.MAX_DEPTH levels
# (before: 1000 levels in 2 KB gave a 3,002-line RecursionError); a vibsand file with a group or dataset
# removed is named "not a complete vibsand file: missing /members/params" (before: KeyError tracebacks).
def _vibsand(*args, timeout=90, cwd=None):
    """`python -m vibsand ARGS` in a child with a deadline: a command that opened a FIFO would hang, not fail."""
    return subprocess.run([sys.executable, "-m", "vibsand", *args], capture_output=True, text=True, timeout=timeout,
                          cwd=cwd)


def _one_line(r) -> str:
    lines = [x for x in r.stderr.splitlines() if x.strip() and not x.startswith("Warp ")]
    assert len(lines) == 1 and lines[0].startswith("vibsand: error: ") and "Traceback" not in r.stderr, r.stderr
    return lines[0]


@pytest.mark.heavy
def test_a_fifo_or_a_device_as_any_input_is_refused_at_once(files, tmp_path):
    fifo = tmp_path / "p"
    os.mkfifo(fifo)
    state_scene = tmp_path / "state.toml"
    state_scene.write_text(scene_text(scene(GOOD_SCENE, initial={"kind": "state", "file": str(fifo)})))
    cases = [
        (["run", str(fifo), "-o", str(tmp_path / "o.h5")], "scene = ", "is a FIFO (named pipe)"),
        (["run", "/dev/zero", "-o", str(tmp_path / "o.h5")], "scene = '/dev/zero'", "is a character device"),
        (["run", str(state_scene), "-o", str(tmp_path / "o.h5")], "initial.file = ", "is a FIFO"),
        (["shoot", str(fifo)], "FILE.h5 = ", "is a FIFO"),
        (["continue", str(fifo), "--param", "gamma", "--to", "3", "-o", str(tmp_path / "b.h5")], "FILE.h5 = ",
         "is a FIFO"),
        (["plot", str(fifo), "-o", str(tmp_path / "pl")], "file = ", "is a FIFO"),
        (["plot", str(files / "done.h5"), "--branch", str(fifo), "-o", str(tmp_path / "pl")], "", "is a FIFO"),
        (["verify", str(fifo)], "file = ", "is a FIFO"),
        (["shoot", "/dev/zero"], "FILE.h5 = '/dev/zero'", "is a character device"),
    ]
    for argv, head, what in cases:
        r = _vibsand(*argv)
        assert r.returncode == 2, (argv, r.returncode, r.stderr[-2000:])
        line = _one_line(r)
        assert line.startswith("vibsand: error: " + head) and what in line and "not a regular file" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p", "state.toml"]


def test_a_scene_beyond_the_size_cap_is_refused_without_reading_it_all(tmp_path, capsys, monkeypatch):
    import vibsand.io.outpath as outpath

    big = tmp_path / "big.toml"
    big.write_text(GOOD + "#" * (outpath.SCENE_MAX_BYTES - len(GOOD)) + "\n")
    rc, _, lines = cli(["run", str(big), "--check"], capsys)
    assert rc == 2 and len(lines) == 1
    assert lines[0] == f"vibsand: error: scene = '{big}': is {big.stat().st_size} bytes; at most " \
                       f"{outpath.SCENE_MAX_BYTES} are read"
    monkeypatch.setattr(outpath, "SCENE_MAX_BYTES", len(GOOD) + 1)
    ok = tmp_path / "ok.toml"
    ok.write_text(GOOD)
    assert cli(["run", str(ok), "--check"], capsys)[0] == 0


@pytest.mark.parametrize("text, what", [
    ("a = " + "[" * 1000 + "]" * 1000 + "\n", "too deeply"),                          # 2 KB, 1000 levels
    ("a = " + "[" * 40 + "]" * 40 + "\n", "more than 16 levels deep"),
    ("x = " + "{a = " * 30 + "1" + "}" * 30 + "\n", "more than 16 levels deep"),
    ("[" + ".".join(["t"] * 50) + "]\nx = 1\n", "more than 16 levels deep"),
], ids=["arrays-1000", "arrays-40", "inline-tables-30", "dotted-table-50"])
def test_a_scene_nested_too_deeply_is_one_line(text, what, tmp_path, capsys):
    p = tmp_path / "deep.toml"
    p.write_text(text)
    rc, _, lines = cli(["run", str(p), "--check"], capsys)
    assert rc == 2 and len(lines) == 1, lines
    assert lines[0].startswith(f"vibsand: error: scene = '{p}': nests tables or arrays") and what in lines[0], lines


@pytest.mark.heavy
@pytest.mark.parametrize("gone", ["members/params", "members/done", "members/verdict", "members", "obs",
                                  "final/h", "members/cells"])
def test_a_vibsand_file_with_a_part_removed_is_named_not_a_traceback(gone, files, tmp_path, capsys):
    p = tmp_path / "cut.h5"
    p.write_bytes((files / "done.h5").read_bytes())
    with h5py.File(p, "r+") as f:
        del f[gone]
    want = f"is not a complete vibsand file: missing /{gone}"
    for argv, field in ((["shoot", str(p), "--max-iter", "0", "--periods", "1", "-q"], "FILE.h5"),
                        (["plot", str(p), "-o", str(tmp_path / "pl")], "file")):
        rc, _, lines = cli(argv, capsys)
        assert rc == 2 and len(lines) == 1, (argv, lines)
        assert lines[0].startswith(f"vibsand: error: {field} = '{p}': {want}"), lines[0]
    rc, out, lines = cli(["verify", str(p)], capsys)
    assert rc == 1 and lines == [] and out.splitlines()[0].startswith(f"{p}: not a complete vibsand file: missing "
                                                                      f"/{gone}"), (out, lines)
    assert not (tmp_path / "pl").exists()
