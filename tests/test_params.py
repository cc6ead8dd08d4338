"""vibsand.sim.params: docs/model.md's parameter table is the one SPECS generates."""
from __future__ import annotations

import re
from pathlib import Path

from vibsand.sim.params import SPECS, SYMBOLS, markdown_table

ROOT = Path(__file__).resolve().parents[1]


def test_model_md_parameter_table_is_generated_from_specs():
    text = (ROOT / "docs" / "model.md").read_text(encoding="utf-8")
    m = re.search(r"<!-- BEGIN parameter table[^>]*-->\n(.*?)\n<!-- END parameter table -->", text, re.S)
    assert m, "docs/model.md has no BEGIN/END parameter table markers"
    assert m.group(1).strip() == markdown_table().strip(), \
        "docs/model.md's parameter table differs from SPECS: regenerate it with vibsand.sim.params.markdown_table()"


def test_parameter_table_has_a_row_with_symbol_unit_and_default_for_every_spec():
    rows = markdown_table().splitlines()[2:]
    assert [r.split("|")[1].strip(" `") for r in rows] == list(SPECS)
    assert set(SYMBOLS) == set(SPECS)
    for row, spec in zip(rows, SPECS.values()):
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[3] == spec.unit and float(cells[4]) == spec.default
