"""`ruff check` ([tool.ruff.lint] in pyproject.toml: pyflakes, syntax errors, isort, pyupgrade, bugbear) passes over the tree."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("ruff")
ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_no_unused_or_undefined_name():
    r = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", "vibsand", "kernels", "tests", "scripts"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-1000:]
