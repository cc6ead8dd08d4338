"""The HDF5 layout is spelled in the store only: the package vibsand/io/store/, and vibsand/io/digest.py for the
datasets a member's digest covers (an AST walk, nothing is imported).

Outside them, in vibsand/ and scripts/, no code names a group, dataset or attribute of a vibsand
file: no string literal that is a path into the layout (``"members/verdict"``,
``f"members/params/{name}"``), no h5py object indexed or tested by a literal (``f["obs"]``,
``"final" in f``, ``g.get("h")``), no attribute read or written by a literal (``f.attrs["x"]``),
and no dataset or group created by a literal name. They read through ``vibsand.io.store.ScanFile``
and the store's writers instead (docs/hdf5.md describes the layout).
"""
import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: the store, and the digests below it (vibsand.io.verify checks them without importing the store)
OWNERS = {*(ROOT / "vibsand" / "io" / "store").glob("*.py"), ROOT / "vibsand" / "io" / "digest.py"}
#: a path into the layout: a group of the file, a slash and a name
PATH = re.compile(r"^/?(members|snapshots|final|ramp|shoot|bifurcations|base_params)/[A-Za-z_]{2,}")
H5_CALLS = {"create_dataset", "create_group", "require_dataset", "require_group", "get"}


def _docstrings(tree) -> set:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                out.add(id(first.value))
    return out


def _is_h5py_file(call) -> bool:
    return (isinstance(call, ast.Call) and isinstance(call.func, ast.Attribute) and call.func.attr == "File"
            and isinstance(call.func.value, ast.Name) and call.func.value.id == "h5py")


def _literal(node) -> bool:
    return (isinstance(node, ast.Constant) and isinstance(node.value, str)) or isinstance(node, ast.JoinedStr)


def violations(source: str) -> list:
    """(line, what) for every use of the HDF5 layout by name in `source`."""
    tree = ast.parse(source)
    docs = _docstrings(tree)
    h5 = {"f"}   # names bound to an h5py file or one of its groups or datasets (`f`: the code's name for a file)

    def h5ish(e) -> bool:
        if isinstance(e, ast.Attribute) and e.attr in ("attrs", "f"):
            return True
        if isinstance(e, ast.Name):
            return e.id in h5
        if isinstance(e, ast.Subscript):
            return h5ish(e.value)
        return _is_h5py_file(e)

    for _ in range(3):  # bindings through bindings (g = f["members"]; ds = g["x"])
        for node in ast.walk(tree):
            if isinstance(node, ast.withitem) and isinstance(node.optional_vars, ast.Name) and h5ish(node.context_expr):
                h5.add(node.optional_vars.id)
            if isinstance(node, ast.Assign) and h5ish(node.value):
                h5.update(t.id for t in node.targets if isinstance(t, ast.Name))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            if PATH.match(node.value):
                out.append((node.lineno, f"path literal {node.value!r}"))
        elif isinstance(node, ast.JoinedStr) and node.values and isinstance(node.values[0], ast.Constant):
            if PATH.match(str(node.values[0].value)):
                out.append((node.lineno, f"path f-string {node.values[0].value!r}..."))
        elif isinstance(node, ast.Subscript) and h5ish(node.value) and _literal(node.slice):
            out.append((node.lineno, f"h5py indexed by a literal: {ast.unparse(node)}"))
        elif isinstance(node, ast.Compare) and _literal(node.left) and any(isinstance(o, (ast.In, ast.NotIn))
                                                                       for o in node.ops):
            if any(h5ish(c) for c in node.comparators):
                out.append((node.lineno, f"h5py tested by a literal: {ast.unparse(node)}"))
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in H5_CALLS
              and h5ish(node.func.value) and node.args and _literal(node.args[0])):
            out.append((node.lineno, f"h5py {node.func.attr} by a literal: {ast.unparse(node)}"))
    return out


FILES = sorted(p for p in list((ROOT / "vibsand").rglob("*.py")) + list((ROOT / "scripts").glob("*.py"))
               if p not in OWNERS)


def test_the_walk_sees_the_readers_of_the_file():
    names = {p.name for p in FILES}
    assert {"plot.py", "oscillon.py", "runner.py", "orbit_io.py", "verify.py", "states.py"} <= names


@pytest.mark.parametrize("path", FILES, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_no_module_but_the_store_names_the_hdf5_layout(path):
    bad = violations(path.read_text(encoding="utf-8"))
    assert not bad, f"{path.relative_to(ROOT)}: " + "; ".join(f"line {n}: {w}" for n, w in bad)


def test_the_check_finds_every_kind_of_layout_name():
    src = '''
import h5py

def read(path, store):
    with h5py.File(path, "r") as f:
        g = f["members"]
        a = g["verdict"][...]
        b = f.attrs["scene_name"]
        c = "final" in f
        d = f.attrs.get("device", "")
        e = store.f["obs"]
        x = something("members/verdict")
        y = other(f"members/params/{a}")
    h = h5py.File(path, "w")
    h.create_dataset("values", data=a)

def plot(f, i):
    return f["obs"][i]
'''
    got = violations(src)
    lines = sorted({n for n, _ in got})
    assert lines == [6, 7, 8, 9, 10, 11, 12, 13, 15, 18], got


def test_the_check_passes_code_that_reads_through_the_store():
    src = '''
"""Docs may name members/verdict."""
from vibsand.io.store import ScanFile

def read(path, res, rate):
    with ScanFile.open(path) as sf:
        v = sf.verdicts()
        n = sf.scene_name
    res["obs"] = 1
    return f"{rate} members/s", res["obs"], {"members": 2}["members"]
'''
    assert violations(src) == []
