"""Dependencies point one way: an AST walk over vibsand/ and kernels/ (no module is imported).

* no library module imports a command-line module (vibsand/cli/), at any level;
* the store needs no solver: nothing it imports, at any level and transitively, is the
  solver, the runner or a kernel factory;
* the module-level imports among vibsand's modules have no cycle, and none is closed by the imports
  inside functions either;
* Warp's private API (``warp._src``, a module's loaded executables and cache identifier) is
  read in vibsand/sim/warp_setup.py only, by the library and the scripts alike.

A module loaded by name counts as an import inside a function, wherever the name is written: the lazy modules
of vibsand/_lazy.py (``runner = lazy("vibsand.scan.runner")`` in the command line's table, vibsand/cli/libs.py,
and the solver's kernel side), imported when a function first reads them, and
``importlib.import_module("vibsand.api")`` (the package's lazy export), so the circle rule follows them too; such a
name must be a string literal naming a vibsand module.

Function-level imports stay allowed where they are deliberate (each says why); that ``vibsand --help`` and
``vibsand theory`` start without Warp, h5py, matplotlib or xarray is checked by running them
(tests/test_cli_startup.py).
"""
import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _modules() -> dict:
    """dotted name -> path, kernels/ as vibsand.kernels (how it is installed)."""
    out = {}
    for pkg, folder in (("vibsand", ROOT / "vibsand"), ("vibsand.kernels", ROOT / "kernels")):
        for p in sorted(folder.rglob("*.py")):
            parts = [pkg, *p.relative_to(folder).with_suffix("").parts]
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    return out


MODULES = _modules()


#: calls that load a module by name: vibsand._lazy.lazy("...") and importlib.import_module("...")
LOADERS = ("lazy", "import_module")


def _loaded_by_name(node) -> str | None:
    """The module a ``lazy("...")`` or ``import_module("...")`` call names (its literal argument), else None; a call
    of either with another argument is the empty string (test_a_module_loaded_by_name_is_named_by_a_literal)."""
    if not isinstance(node, ast.Call) or not node.args:
        return None
    f = node.func
    if (f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None) not in LOADERS:
        return None
    a = node.args[0]
    return a.value if isinstance(a, ast.Constant) and isinstance(a.value, str) else ""


def _imports(name: str, path: Path):
    """(target, at module level?, line) for every import in the file; targets as dotted names. A module loaded by
    name (``lazy``, ``import_module``) is imported when a function runs: never at module level."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    top = set()
    for node in tree.body:  # a module-level try/if (optional dependency) counts as module level
        top.update(id(n) for n in ast.walk(node)) if isinstance(node, (ast.Try, ast.If)) else top.add(id(node))
    pkg = name if path.stem == "__init__" else name.rsplit(".", 1)[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, id(node) in top, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = pkg.split(".")
                base = ".".join(parts[:len(parts) - (node.level - 1)])
                target = base + ("." + node.module if node.module else "")
            else:
                target = node.module
            for a in node.names:
                sub = f"{target}.{a.name}"
                yield (sub if sub in MODULES else target), id(node) in top, node.lineno
        elif _loaded_by_name(node):
            yield _loaded_by_name(node), False, node.lineno


IMPORTS = {name: list(_imports(name, path)) for name, path in MODULES.items()}


def _is_cli(name: str) -> bool:
    return name == "vibsand.cli" or name.startswith("vibsand.cli.") or name == "vibsand.__main__"


def _internal(target: str) -> str | None:
    """The vibsand module an import target names, or None for a third-party one."""
    while target and target not in MODULES:
        target = target.rpartition(".")[0]
    return target or None


def test_the_walk_sees_the_package():
    """Guards the other tests against passing on an empty walk."""
    assert {"vibsand.sim.solver", "vibsand.io.store", "vibsand.kernels.step", "vibsand.cli.theory"} <= set(MODULES)
    assert {"vibsand.sim", "vibsand.scan", "vibsand.io", "vibsand.viz", "vibsand.cli", "vibsand.theory"} <= set(MODULES)
    assert ("vibsand.vocabulary", True) in {(t, top) for t, top, _ in IMPORTS["vibsand.kernels.step"]}


def test_the_walk_sees_the_modules_loaded_by_name():
    """The command line's lazy modules and the package's lazy export are edges of the walk (inside functions)."""
    assert ("vibsand.scan.runner", False) in {(t, top) for t, top, _ in IMPORTS["vibsand.cli.libs"]}
    assert ("vibsand.api", False) in {(t, top) for t, top, _ in IMPORTS["vibsand.cli.libs"]}
    assert ("vibsand.cli.libs", True) in {(t, top) for t, top, _ in IMPORTS["vibsand.cli.run"]}
    assert ("vibsand.api", False) in {(t, top) for t, top, _ in IMPORTS["vibsand"]}


def test_a_module_loaded_by_name_is_named_by_a_literal():
    """No hidden dependency: every ``lazy(...)`` and ``import_module(...)`` in vibsand/ and kernels/ names a module
    by a string literal, and a vibsand one is a module of the walk."""
    bad = []
    for m, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            target = _loaded_by_name(node)
            if target is None or m in ("vibsand.sim.terms", "vibsand._lazy"):
                continue   # the terms registry imports a term's "module:func"; lazy.py is the loader itself
            if not target or (target.startswith("vibsand") and target not in MODULES):
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: {ast.unparse(node)}")
    assert bad == [], "modules loaded by a name the walk cannot read:\n" + "\n".join(bad)


def test_no_library_module_imports_a_cli_module():
    bad = [f"{MODULES[m].relative_to(ROOT)}:{line} imports {t}"
           for m, imps in IMPORTS.items() if not _is_cli(m)
           for t, _, line in imps if _internal(t) and _is_cli(_internal(t))]
    assert bad == [], "library modules depend on the command line:\n" + "\n".join(bad)


def _closure(start: str, *, module_level_only: bool) -> set:
    seen, todo = set(), [start]
    while todo:
        for t, top, _ in IMPORTS[todo.pop()]:
            m = _internal(t)
            if m and m not in seen and (top or not module_level_only):
                seen.add(m)
                todo.append(m)
    return seen


@pytest.mark.parametrize("solver_side", ["vibsand.sim.solver", "vibsand.scan.runner", "vibsand.kernels.step",
                                         "vibsand.kernels.tiled", "vibsand.kernels.chunked"])
def test_the_store_needs_no_solver(solver_side):
    assert solver_side not in _closure("vibsand.io.store", module_level_only=False)


def _cycles(*, module_level_only: bool) -> list:
    graph = {
        m: {_internal(t) for t, top, _ in imps if (top or not module_level_only) and _internal(t)} - {m}
        for m, imps in IMPORTS.items()
    }
    # a package's __init__ is imported before its submodules: an edge to the package is no edge back
    state, cycles = {}, []

    def visit(m, stack):
        state[m] = 1
        stack.append(m)
        for t in sorted(graph.get(m, ())):
            if t in MODULES and MODULES[t].stem == "__init__" and m.startswith(t + "."):
                continue
            if state.get(t) == 1:
                cycles.append(" -> ".join(stack[stack.index(t):] + [t]))
            elif not state.get(t):
                visit(t, stack)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if not state.get(m):
            visit(m, [])
    return cycles


def test_module_level_imports_have_no_cycle():
    cycles = _cycles(module_level_only=True)
    assert cycles == [], "module-level import cycles:\n" + "\n".join(cycles)


#: circles allowed when imports inside functions count too: none. The last, the store <-> its verifier <-> its
#: writer, is gone: the store is a package (vibsand.io.store) above both, and what they shared sits below all three
#: (vibsand.io.errors: StoreError and the reasons; vibsand.io.digest: the digests); the plots' circle, plot ->
def test_imports_inside_functions_close_no_circle():
    """Counting function-level imports and lazy loads too, there is no import circle at all (the store, its verifier
    and its writer closed the last one: they now share vibsand.io.errors and vibsand.io.digest below them)."""
    circles = _cycles(module_level_only=False)
    assert circles == [], "import circles:\n" + "\n".join(circles)


#: imports of vibsand's own modules inside functions, lazy loads (``lazy("...")``, ``import_module("...")``)
#: included, at most: 1 import statement (vibsand.viz.oscillon's folder of the built-in scenes, a layer up) and 26
#: lazy loads (the command line's table of lazy modules, the interface's compute side, the solver's kernel side,
#: the package's lazy export); about 200 before
MAX_INSIDE_FUNCTIONS = 27


def test_imports_of_vibsand_s_own_modules_inside_functions_stay_few():
    inside = sorted({(str(MODULES[m].relative_to(ROOT)), line) for m, imps in IMPORTS.items()
                     for t, top, line in imps if not top and _internal(t)})
    assert len(inside) <= MAX_INSIDE_FUNCTIONS, (f"{len(inside)} imports of vibsand's modules inside functions (at "
                                                 f"most {MAX_INSIDE_FUNCTIONS}):\n" + "\n".join(map(str, inside)))


_PRIVATE_WARP = re.compile(r"warp\._src|\bwp\.context\b|\bwarp\.context\b|\.execs\b|get_module_identifier")


@pytest.mark.parametrize("folder", ["vibsand", "kernels", "scripts"])
def test_warp_private_api_only_in_warp_setup(folder):
    bad = []
    for p in sorted((ROOT / folder).rglob("*.py")):
        if p == ROOT / "vibsand" / "sim" / "warp_setup.py":
            continue
        for k, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1):
            code = line.split("#", 1)[0]
            if _PRIVATE_WARP.search(code):
                bad.append(f"{p.relative_to(ROOT)}:{k}: {line.strip()}")
    assert bad == [], "Warp's private API outside vibsand/sim/warp_setup.py:\n" + "\n".join(bad)


def test_warp_setup_is_where_the_private_api_is_read():
    """The adapter really holds what the other modules no longer touch."""
    src = (ROOT / "vibsand" / "sim" / "warp_setup.py").read_text(encoding="utf-8")
    assert "warp._src" in src and "get_module_identifier" in src


def test_no_module_reaches_into_another_for_its_warp():
    """Warp is started through warp_setup.warp, not through another module's private alias."""
    bad = []
    for _m, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module != "warp_setup":
                bad += [f"{path.relative_to(ROOT)}:{node.lineno} imports {node.module}.{a.name}"
                        for a in node.names if a.name in ("_warp", "_wp")]
    assert bad == [], "\n".join(bad)


# the layers of docs/architecture.md, lowest first; kernels and sim share one: the kernels read
# sim's Warp-free definitions (params, tableau, terms) and the solver reaches the kernels through lazy modules
LAYERS = {"_version": 0, "_lazy": 0, "errors": 0, "vocabulary": 1, "theory": 2, "sim": 3, "kernels": 3, "io": 4,
          "viz": 5, "scan": 6, "orbit": 7, "api": 8, "cli": 9, "__main__": 10, "": 10}
# "": the package itself, whose __init__ exports the Python interface (vibsand.api): no module imports it


def _layer(module: str) -> int:
    parts = module.split(".")
    return LAYERS[parts[1] if len(parts) > 1 else ""]


def test_module_level_imports_point_down_the_layers():
    code_packages = {p.parent.name for p in (ROOT / "vibsand").glob("*/*.py")} - {"scenes", "builtin_states"}
    assert set(LAYERS) - {"", "__main__", "errors", "vocabulary", "_version", "_lazy", "api"} == \
        code_packages | {"kernels"}
    bad = [f"{MODULES[m].relative_to(ROOT)}:{line} imports {_internal(t)}"
           for m, imps in IMPORTS.items() for t, top, line in imps
           if top and _internal(t) and _layer(_internal(t)) > _layer(m)]
    assert bad == [], "module-level imports that climb a layer:\n" + "\n".join(bad)
