"""The README's commands are what CI runs, and the README stays a short page about the software."""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def readme_commands() -> list:
    """The lines of the first ```bash block between the README's BEGIN/END commands markers."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    m = re.search(r"<!-- BEGIN commands.*?-->\s*```bash\n(.*?)\n```\s*<!-- END commands -->", text, re.S)
    assert m, "README.md has no ```bash block between <!-- BEGIN commands --> and <!-- END commands -->"
    return m.group(1).splitlines()


def test_ci_runs_exactly_the_readme_commands():
    out = subprocess.run(["bash", str(ROOT / ".ci" / "run"), "--print"], capture_output=True, text=True, check=True)
    assert out.stdout.splitlines() == readme_commands()


def test_readme_commands_install_test_extra_then_run_and_plot_the_default_scene_then_test():
    install_run_plot, test = readme_commands()
    assert install_run_plot == ('python3 -m pip install -e ".[test]" && vibsand run -o vibsand-default.h5 '
                                "&& vibsand plot vibsand-default.h5")
    assert test == "python3 -m pytest -q"


def test_readme_is_at_most_150_lines():
    n = len((ROOT / "README.md").read_text(encoding="utf-8").splitlines())
    assert n <= 150, n


def test_readme_and_docs_name_nothing_of_the_environment_they_were_built_in():
    pat = re.compile(r"\blent\b|workplace|\.\./shared|\btargets?\b|(?-i:(?<![/\w])MODEL\.md)", re.I)
    bad = []
    for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        for k, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1):
            if pat.search(line):
                bad.append(f"{p.relative_to(ROOT)}:{k}: {line.strip()[:100]}")
    assert not bad, "\n".join(bad)


def test_ci_run_stops_at_the_first_command_that_fails(tmp_path):
    """A failure anywhere in the install-and-run line ends .ci/run with it: the test line never runs."""
    script = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    first, second = readme_commands()
    script = script.replace(first, "true && false && touch ran-first").replace(second, "touch ran-second")
    (tmp_path / ".ci").mkdir()
    (tmp_path / ".ci" / "run").write_text(script, encoding="utf-8")
    out = subprocess.run(["bash", str(tmp_path / ".ci" / "run")], cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode != 0
    assert not (tmp_path / "ran-first").exists() and not (tmp_path / "ran-second").exists()
