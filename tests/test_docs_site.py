"""The documentation site (mkdocs.yml: docs/ and the API reference drawn from the docstrings) builds with
warnings as errors: a reference to a name that no longer exists, or a page left out of the site, fails."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("mkdocs")
pytest.importorskip("mkdocstrings_handlers.python")

ROOT = Path(__file__).resolve().parents[1]


def test_the_docs_site_builds_strictly_with_the_api_reference(tmp_path):
    site = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(ROOT / "mkdocs.yml"),
                        "-d", str(site)], capture_output=True, text=True, timeout=600,
                       env=dict(os.environ, NO_MKDOCS_2_WARNING="1"))
    assert r.returncode == 0, r.stderr[-3000:]
    api = (site / "api" / "index.html").read_text(encoding="utf-8")
    for name in ("vibsand.api.run", "vibsand.api.shoot", "vibsand.orbit.fold.fold_curve", "vibsand.sim.solver.Ensemble"):
        assert name in api, name
    import yaml

    def entries(nav):
        for item in nav:
            v = next(iter(item.values())) if isinstance(item, dict) else item
            yield from (entries(v) if isinstance(v, list) else [v])

    nav = set(entries(yaml.safe_load((ROOT / "mkdocs.yml").read_text(encoding="utf-8"))["nav"]))
    pages = {p.name for p in (ROOT / "docs").glob("*.md")}
    assert pages == nav, f"pages not in the nav: {sorted(pages - nav)}; nav entries without a page: {sorted(nav - pages)}"
