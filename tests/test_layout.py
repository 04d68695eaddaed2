"""The package layout: stages import only the stages below them, no import cycle, and the library
never imports the shipped controllers' package."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "pneumarm"

# Lowest first. A module may import, at module level, only from its own stage or a lower one.
STAGES = ("errors", "_validate", "_hook", "physics", "actuator", "model", "control", "motion", "simulation",
          "experiment", "study", "adapters", "cli", "__main__", "testing", "__init__")
# The one sanctioned upward reach, made inside a function: an experiment writes its plots and
# opens its recorded run in the viewer only when asked to.
LAZY_UPWARD = {("experiment", "adapters")}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" and len(parts) > 1 else parts)


MODULES = {_module_name(p): p for p in PACKAGE.rglob("*.py")}


def _stage(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: Path) -> list[tuple[str, bool]]:
    """(imported pneumarm module, made at module level) for every import in ``path``."""
    found: list[tuple[str, bool]] = []

    def visit(nodes: list[ast.stmt], top: bool) -> None:
        for node in nodes:
            if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
                continue  # annotations only
            if isinstance(node, ast.Import):
                found.extend((alias.name, top) for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                for alias in node.names:
                    full = f"{node.module}.{alias.name}"
                    if alias.name != "__version__":
                        found.append((full if full in MODULES else node.module, top))
            for child in ast.iter_child_nodes(node):
                if isinstance(child, ast.stmt):
                    visit([child], top and not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                                  ast.ClassDef, ast.Lambda)))

    visit(ast.parse(path.read_text()).body, True)
    return found


def test_every_stage_is_known() -> None:
    assert {_stage(m) for m in MODULES} <= set(STAGES)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_stages_import_only_downwards(module: str) -> None:
    here = STAGES.index(_stage(module))
    for imported, top in _imports(MODULES[module]):
        if not imported.startswith("pneumarm.") or imported == "pneumarm":
            continue
        there = _stage(imported)
        if STAGES.index(there) > here and not (not top and (_stage(module), there) in LAZY_UPWARD):
            pytest.fail(f"{module} imports {imported}: stage {there!r} is above {_stage(module)!r}")


def test_no_module_level_import_cycle() -> None:
    graph = {m: {i for i, top in _imports(p) if top and i in MODULES and i != m} for m, p in MODULES.items()}
    # A package's __init__ importing its own modules is how Python loads it, not a cycle.
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycle = stack[stack.index(nxt):] + [nxt]
                if not all(m == "pneumarm" or MODULES[m].name == "__init__.py" for m in cycle[:-1]):
                    pytest.fail("import cycle: " + " -> ".join(cycle))
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module)


def test_library_never_imports_the_shipped_controllers() -> None:
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text())
        names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        assert not names & {"controllers", "pneumarm_controllers"}, module
