"""What a light command loads: `vibsand --help`, `vibsand theory ...` and `import vibsand` start without Warp,
h5py, matplotlib or xarray (numpy is allowed). Each case runs in a fresh interpreter (``python -c``) on this
checkout, then reads its ``sys.modules``: the promise of tests/test_imports.py's docstring, checked by running
the commands rather than by reading their imports."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("warp", "h5py", "matplotlib", "xarray")
COEF = ["--B", "0.08", "--D1", "2.1", "--D2", "0.12", "--omega", "1"]

#: runs the command line's entry point (the `vibsand` console script's vibsand.cli.main:main) with argv,
#: then prints the exit status and the heavy packages imported, as JSON on the last line of stdout
CHILD = """
import json, sys
HEAVY = {heavy!r}
argv = json.loads(sys.argv[1])
if argv is None:
    import vibsand
    rc = 0
else:
    from vibsand.cli.main import main
    try:
        rc = main(argv)
    except SystemExit as e:
        rc = e.code
print()
print(json.dumps({{"rc": rc, "loaded": [m for m in HEAVY if m in sys.modules]}}))
"""


def _loaded(argv) -> dict:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
               MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, "-c", CHILD.format(heavy=HEAVY), json.dumps(argv)], capture_output=True,
                       text=True, timeout=120, env=env, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("argv", [
    None,                                    # import vibsand: the API is exported lazily
    ["--help"],
    ["--version"],
    ["theory", "--help"],
    ["theory", "critical", *COEF],
    ["theory", "critical", *COEF, "--json"],
    ["theory", "neutral", *COEF, "--n", "20"],
    ["theory", "floquet", "--q", "0.5", "--v0", "6", *COEF],
    ["theory", "bounce", "--gamma", "3.2"],
    ["units", "--h0-mm", "2", "--freq-hz", "20"],
], ids=lambda a: "import vibsand" if a is None else " ".join(a[:2]) + (" --json" if a and "--json" in a else ""))
def test_a_light_command_starts_without_warp_h5py_matplotlib_or_xarray(argv):
    out = _loaded(argv)
    assert out["rc"] == 0
    assert out["loaded"] == [], f"{argv} imported {out['loaded']}"


def test_the_check_sees_a_heavy_import():
    """Guards the test above against passing on a child that cannot see what it loads: a command that draws a
    figure imports matplotlib."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        out = _loaded(["theory", "bounce", "--plot", str(Path(d) / "f.png"), "--n", "20"])
    assert out["rc"] == 0 and "matplotlib" in out["loaded"]


@pytest.mark.parametrize("argv", [
    ["run", "no-such-scene.toml", "-o", "x.h5"],
    ["run", "--list"],
    ["plot", "no-such-file.h5"],
], ids=lambda a: " ".join(a[:2]))
def test_a_command_refusing_its_input_exits_2_before_loading_warp(argv):
    """`vibsand run` loads Warp with its first computation, not to read its scene, and `vibsand plot` never: bad
    input ends in its one line (exit 2) as fast as the command line starts (the interface's compute side is lazy).
    (shoot and continue check their --device first, which asks Warp.)"""
    out = _loaded(argv)
    assert out["rc"] == (0 if "--list" in argv else 2)
    assert "warp" not in out["loaded"], f"{argv} imported {out['loaded']}"
