"""The package as a whole (``src/partcb``): its imports run one way, no cycles, no
private name crossing a module border, no module over the size limit, no back end
imported outside ``partcb.linalg``.

Every ``import`` in every module of ``src/partcb`` is read with `ast` (module level and
inside functions alike: a lazy import is still a dependency).
"""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "partcb"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _is_package(name: str) -> bool:
    return MODULES.get(name, Path()).name == "__init__.py"


def _imports(name: str) -> list[tuple[str, str | None, int]]:
    """``(target module, imported attribute or None, line)`` of each partcb import."""
    path = MODULES[name]
    here = name if _is_package(name) else name.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(a.name, None, node.lineno) for a in node.names if a.name in MODULES]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target not in MODULES:
                continue
            for a in node.names:
                sub = f"{target}.{a.name}"
                if sub in MODULES:  # "from . import linalg": the module itself
                    out.append((sub, None, node.lineno))
                else:
                    out.append((target, a.name, node.lineno))
    return out


GRAPH = {m: _imports(m) for m in MODULES}


def test_the_package_has_modules():
    assert {"partcb.rom", "partcb.methods", "partcb.errors", "partcb.io"} <= set(MODULES)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_private_name_crosses_a_module_border(name):
    bad = [
        f"{MODULES[name].relative_to(SRC)}:{line}: {attr} from {target}"
        for target, attr, line in GRAPH[name]
        if attr is not None
        and attr.startswith("_")
        and not attr.startswith("__")
        and target != name
    ]
    assert not bad, "private names imported across modules:\n" + "\n".join(bad)


def test_no_import_cycle():
    edges = {m: sorted({t for t, _, _ in GRAPH[m] if t != m}) for m in MODULES}
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for t in edges[m]:
            if state.get(t) == 1:
                return stack[stack.index(t) :] + [t]
            if t not in state and (cycle := visit(t)):
                return cycle
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(MODULES):
        if m not in state and (cycle := visit(m)):
            pytest.fail("import cycle: " + " -> ".join(cycle))


def test_the_cycle_check_sees_a_cycle(monkeypatch):
    # the check itself: a fake back edge must be reported
    monkeypatch.setitem(GRAPH, "partcb.errors", [("partcb.cli", None, 1)])
    with pytest.raises(pytest.fail.Exception, match="import cycle"):
        test_no_import_cycle()


#: Modules known to be over the size limit, still to be cut into rooms (a new module, or
#: one that is not listed here, must keep to the limit).
OVERSIZED: set[str] = set()

#: Most lines a module of the package may have ("one concept per module").
MAX_LINES = 500


@pytest.mark.parametrize("name", sorted(set(MODULES) - OVERSIZED))
def test_no_module_is_over_the_size_limit(name):
    n = len(MODULES[name].read_text().splitlines())
    assert n <= MAX_LINES, f"{MODULES[name].relative_to(SRC)} has {n} lines (limit {MAX_LINES})"


def test_the_oversized_list_names_existing_modules():
    assert set(OVERSIZED) <= set(MODULES)


#: The factorization back ends: one module each, imported only inside `partcb.linalg`.
BACKEND_MODULES = {f"partcb.linalg.{b}" for b in ("superlu", "pardiso", "cholmod", "mumps")}


def test_back_end_modules_exist():
    assert BACKEND_MODULES <= set(MODULES)


@pytest.mark.parametrize("name", sorted(MODULES))
def test_no_back_end_module_is_imported_outside_linalg(name):
    if name.startswith("partcb.linalg"):
        return
    bad = [
        f"{MODULES[name].relative_to(SRC)}:{line}: {target}"
        for target, _, line in GRAPH[name]
        if target in BACKEND_MODULES
    ]
    assert not bad, "back-end modules imported outside partcb.linalg:\n" + "\n".join(bad)


def test_the_back_end_check_sees_an_import(monkeypatch):
    monkeypatch.setitem(GRAPH, "partcb.rom", [("partcb.linalg.pardiso", None, 1)])
    with pytest.raises(AssertionError, match="linalg/pardiso|partcb.linalg.pardiso"):
        test_no_back_end_module_is_imported_outside_linalg("partcb.rom")
