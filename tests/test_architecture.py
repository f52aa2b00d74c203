"""The import graph: layers a newcomer can name from the path, no upward arrow, no circle.

Every import counts, module-level or inside a function (a function-level import hides an arrow
from a reader, not from this test). ``importlib.import_module`` with a literal project module is
counted too.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: Layer of each package, bottom (0) to top. A module may import its own package or a package of a
#: strictly lower layer; two packages of one layer never import each other.
LAYERS: dict[str, int] = {
    "bus": 0,  # wire: messages, codec, topics, session configs, the one ExitReason (numpy only)
    "specs": 0,  # the one field helper, seed Table 1, PX4's shared parameters (standard library)
    "plant": 1,  # pure cores: no zenoh, no clock
    "controller": 1,
    "metrics": 1,
    "scenarios": 2,  # the scenario record and its schema
    "flight": 2,  # target drivers: MAVLink / MAVSDK adapters, emulators, PX4's control maths
    "dashboards": 2,  # Rerun blueprint, recordings, viewer
    "gimbal_rig": 3,  # the rig driver reuses flight's MAVLink vehicle and PX4 emulation
    "sides": 4,  # the two sides of a run (simulated), the lockstep runner
    "targets": 5,  # hardware plant sides (rig, flight) and their emulator launcher
    "nodes": 6,  # the Zenoh processes and their transport
    "bench": 7,  # CLI, orchestration, reports
}
PURE = ("bus", "specs", "plant", "controller", "metrics")
FORBIDDEN_IN_PURE = ("zenoh", "rerun", "mavsdk", "pymavlink")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _resolve(importer: str, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = importer.split(".")[: -node.level] if not importer.endswith("__init__") else importer.split(".")
    return ".".join([*base, node.module] if node.module else base)


def _is_module(name: str) -> bool:
    p = ROOT.joinpath(*name.split("."))
    return p.with_suffix(".py").exists() or (p / "__init__.py").exists()


def _imports() -> dict[str, set[str]]:
    """module -> every module (project or third party) it imports, at any depth."""
    graph: dict[str, set[str]] = defaultdict(set)
    for pkg in LAYERS:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            mod = _module_name(path)
            graph[mod]
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.Import):
                    graph[mod].update(a.name for a in node.names)
                elif isinstance(node, ast.ImportFrom):
                    target = _resolve(mod, node)
                    # `from pkg import module` imports the module, `from mod import name` the module
                    graph[mod].update(
                        f"{target}.{a.name}" if _is_module(f"{target}.{a.name}") else target
                        for a in node.names
                    )
                elif (
                    isinstance(node, ast.Call)
                    and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "import_module"
                    and node.args
                    and isinstance(node.args[0], ast.Constant)
                    and isinstance(node.args[0].value, str)
                ):
                    graph[mod].add(node.args[0].value)
    return graph


GRAPH = _imports()
PROJECT = set(GRAPH)


def _project_edges() -> dict[str, set[str]]:
    """Project-internal edges; a module's import of its own package's ``__init__`` is not one (Python
    runs the package's ``__init__`` before any of its modules anyway)."""
    return {m: {t for t in ts if t in PROJECT and t != m and t != m.split(".")[0]} for m, ts in GRAPH.items()}


def test_every_package_of_the_project_has_a_layer() -> None:
    top = {p.name for p in ROOT.iterdir() if (p / "__init__.py").exists()} - {"tests", "benchmarks"}
    assert top <= set(LAYERS), f"packages without a layer: {sorted(top - set(LAYERS))}"


def test_no_module_imports_a_higher_or_sibling_layer() -> None:
    bad = []
    for mod, targets in _project_edges().items():
        src = mod.split(".")[0]
        for t in targets:
            dst = t.split(".")[0]
            if dst != src and LAYERS[dst] >= LAYERS[src]:
                bad.append(f"{mod} -> {t} (layer {LAYERS[src]} -> {LAYERS[dst]})")
    assert not bad, "imports against the layers:\n" + "\n".join(sorted(bad))


def test_the_module_import_graph_has_no_circle() -> None:
    edges = _project_edges()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    circles: list[list[str]] = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                circles.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    assert not circles, f"import circles: {circles}"


@pytest.mark.parametrize("pkg", PURE)
def test_pure_cores_import_no_transport_viewer_or_bench(pkg: str) -> None:
    bad = sorted(
        f"{m} -> {t}"
        for m, ts in GRAPH.items()
        if m.split(".")[0] == pkg
        for t in ts
        if t.split(".")[0] in FORBIDDEN_IN_PURE or (t in PROJECT and LAYERS[t.split(".")[0]] > LAYERS[pkg])
    )
    assert not bad, bad


def test_bench_holds_under_a_quarter_of_the_lines() -> None:
    def lines(pkg: str) -> int:
        return sum(len(p.read_text(encoding="utf-8").splitlines()) for p in (ROOT / pkg).rglob("*.py"))

    total = sum(lines(p) for p in LAYERS)
    assert lines("bench") / total < 1 / 4


def _function_level_imports(path: Path) -> list[tuple[int, int]]:
    """(first line, last line) of every import statement inside a function of ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found: set[tuple[int, int]] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            for ch in ast.walk(node):
                if isinstance(ch, ast.Import | ast.ImportFrom):
                    found.add((ch.lineno, ch.end_lineno or ch.lineno))
    return sorted(found)


def test_every_function_level_import_says_why_it_is_lazy() -> None:
    """An import inside a function hides an arrow from the reader: it must give its cost reason as a
    ``# lazy: ...`` comment on its line or just above its group of consecutive imports."""
    missing = []
    for pkg in LAYERS:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            lines = path.read_text(encoding="utf-8").splitlines()
            stmts = _function_level_imports(path)
            ends = {end: start for start, end in stmts}
            for start, _ in stmts:
                first = start
                while first - 1 in ends:  # walk up the group of consecutive import statements
                    first = ends[first - 1]
                window = lines[first - 2 : start] if first >= 2 else lines[:start]
                if not any("# lazy:" in ln for ln in window):
                    missing.append(f"{path.relative_to(ROOT)}:{start}: {lines[start - 1].strip()}")
    assert not missing, "function-level imports without a '# lazy: <reason>' comment:\n" + "\n".join(missing)
