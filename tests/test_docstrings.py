"""Every public function and method of vibsand/ carries a docstring (the count was ratcheted to 0)."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "vibsand"
#: public functions and methods of vibsand/ without a docstring: none
MAX_MISSING = 0


def undocumented() -> list:
    """'path:line name' of every public function or method (of a public class) in vibsand/ without a docstring."""
    out = []
    for path in sorted(ROOT.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        todo = [(tree.body, "")]
        while todo:
            body, prefix = todo.pop()
            for node in body:
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not node.name.startswith("_"):
                    if ast.get_docstring(node) is None:
                        out.append(f"{path.relative_to(ROOT.parent)}:{node.lineno} {prefix}{node.name}")
                elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                    todo.append((node.body, node.name + "."))
    return sorted(out)


def test_public_functions_without_a_docstring_do_not_grow():
    missing = undocumented()
    assert len(missing) <= MAX_MISSING, (f"{len(missing)} public functions without a docstring (at most "
                                         f"{MAX_MISSING}); the newest place first:\n" + "\n".join(missing[-20:]))


def test_the_python_interface_is_documented_whole():
    """vibsand.api (what `import vibsand` exports) has no undocumented public function or method."""
    assert [m for m in undocumented() if m.startswith("vibsand/api.py")] == []
