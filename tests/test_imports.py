"""Package structure: no import cycle among crowdgrid modules; ``envs``/``gridworld`` stay free of torch/Ray.

The cycle test parses every module with :mod:`ast` (no import is executed), so it sees imports inside
functions too: a lazy import that closes a cycle still counts.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SUBPACKAGES = ("agents", "envs", "gridworld", "policies")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(("crowdgrid", *parts))


def import_graph() -> dict[str, set[str]]:
    """crowdgrid module -> the crowdgrid modules it imports (anywhere in its body)."""
    paths = {_module_name(p): p for sub in SUBPACKAGES for p in (ROOT / sub).rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in paths.items():
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                candidates = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                candidates = [node.module, *(f"{node.module}.{alias.name}" for alias in node.names)]
            else:
                continue
            targets.update(c for c in candidates if c in paths and c != name)
        graph[name] = targets
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_cycle_finder_sees_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycles():
    assert cycles(import_graph()) == []


def test_imports_flow_one_way():
    """``agents`` imports no env package; ``envs``/``gridworld`` import nothing from ``policies``."""
    graph = import_graph()
    for name, targets in graph.items():
        if name.startswith("crowdgrid.agents"):
            assert not {t for t in targets if not t.startswith("crowdgrid.agents")}, name
        if name.startswith(("crowdgrid.envs", "crowdgrid.gridworld")):
            assert not {t for t in targets if t.startswith("crowdgrid.policies")}, name


@pytest.mark.parametrize("package", ["crowdgrid.envs", "crowdgrid.gridworld"])
def test_env_packages_import_no_torch_or_ray(package):
    code = (
        "import sys, importlib, pkgutil\n"
        f"pkg = importlib.import_module({package!r})\n"
        "for m in pkgutil.iter_modules(pkg.__path__):\n"
        "    if m.name not in ('__main__',):\n"
        "        importlib.import_module(f'{pkg.__name__}.{m.name}')\n"
        "heavy = sorted(k for k in sys.modules if k.split('.')[0] in ('torch', 'ray'))\n"
        "print(','.join(heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"{package} pulls in {out.stdout.strip()}"


def test_env_packages_never_mention_torch_or_ray():
    """Not even inside a function: training code (and its torch/Ray imports) lives in ``policies``."""
    for sub in ("envs", "gridworld", "agents"):
        for path in (ROOT / sub).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    roots = {alias.name.split(".")[0] for alias in node.names}
                elif isinstance(node, ast.ImportFrom) and node.module:
                    roots = {node.module.split(".")[0]}
                else:
                    continue
                assert not roots & {"torch", "ray"}, f"{path.relative_to(ROOT)}:{node.lineno}"
