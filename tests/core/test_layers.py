"""The core's layers import one way (issue 20): no import circle inside stt_offboard.core,
nothing from the layers above it, and the tube's layers in their order (core/tube_layout.py).

Why: a circle forces function-level imports to dodge it and hides which module owns a rule;
a core that imports the runtime, link or mission layers is no longer pure. The graph is read
from the source with ``ast`` (every ``import`` anywhere in a file: module level, inside
functions and methods, under ``if``), so a lazy import cannot hide an edge.
"""

from __future__ import annotations

import ast
from pathlib import Path

CORE_DIR = Path(__file__).resolve().parents[2] / "stt_offboard" / "core"
PACKAGE = "stt_offboard"
CORE = "stt_offboard.core"
# the layers above the core: it must import none of them (nor anything else of the package)
ABOVE_CORE = ("runtime", "link", "mission", "supervisor", "sim", "fake_px4")
# The tube's layers, bottom first (core/tube_layout.py's docstring): each may import only
# the layers to its left and the modules under them all, which import none of the layers.
TUBE_LAYERS = ("tube_layout", "tube_geometry", "tube_obstacles", "tube_dynamics",
               "tube_certificate", "tube_kernel", "tube")
# Under the layers: types, the kernel decorator, the tube's constants, plus two that hold
# what the layers read of the task (tube_layout: workspace._EPS_CAP_M and Walls; tube.py:
# validation's entry checks, workspace's exact certificate facts). They import only each
# other (today: only types).
UNDER_TUBE = ("types", "_jit", "tube_constants", "workspace", "validation")


def _module_name(path: Path) -> str:
    return CORE if path.stem == "__init__" else f"{CORE}.{path.stem}"


def _imported(node: ast.Import | ast.ImportFrom) -> list[str]:
    """Absolute names of the modules an import statement may load (``from pkg import x``:
    ``pkg.x`` as well as ``pkg``, since x may be a submodule)."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    if node.level:  # relative: resolved against this module's package (the core)
        base_parts = CORE.split(".")[: len(CORE.split(".")) - node.level + 1]
        base = ".".join(base_parts + ([node.module] if node.module else []))
    else:
        base = node.module or ""
    return [base] + [f"{base}.{alias.name}" for alias in node.names]


def import_graph(core_dir: Path = CORE_DIR) -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """(edges inside the core: module → core modules it imports, the other stt_offboard
    modules each core module imports)."""
    files = sorted(core_dir.glob("*.py"))
    modules = {_module_name(p) for p in files}
    inner: dict[str, set[str]] = {}
    outer: dict[str, set[str]] = {}
    for path in files:
        here = _module_name(path)
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        inner[here], outer[here] = set(), set()
        for node in ast.walk(tree):
            if not isinstance(node, ast.Import | ast.ImportFrom):
                continue
            for name in _imported(node):
                if name in modules and name != CORE and name != here:
                    inner[here].add(name)
                elif name.startswith(PACKAGE + ".") and not (
                        name == CORE or name.startswith(CORE + ".")):
                    outer[here].add(name)
    return inner, outer


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle as [a, b, ..., a], or None (depth-first search, white/grey/black)."""
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*path[path.index(nxt):], nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state:
            found = visit(start)
            if found:
                return found
    return None


def layer_violations(graph: dict[str, set[str]], layers: tuple[str, ...] = TUBE_LAYERS,
                     under: tuple[str, ...] = UNDER_TUBE) -> list[str]:
    """Every edge that breaks the order, as "a -> b (why)": a layer importing a layer to its
    right or a core module that is neither a layer to its left nor under them all;
    a module under the layers importing anything but another such module. ``graph``: core
    edges as import_graph gives them (full module names)."""
    bad = []
    for i, layer in enumerate(layers):
        allowed = set(layers[:i]) | set(under)
        for dep in sorted(graph.get(f"{CORE}.{layer}", ())):
            short = dep.removeprefix(CORE + ".")
            if short not in allowed:
                why = ("a layer to its right" if short in layers else
                       "not under the tube's layers")
                bad.append(f"{layer} -> {short} ({why})")
    for low in under:
        for dep in sorted(graph.get(f"{CORE}.{low}", ())):
            short = dep.removeprefix(CORE + ".")
            if short not in under:
                bad.append(f"{low} -> {short} (under the layers, imports above them)")
    return bad


def test_the_layer_checker_catches_a_reversed_import(tmp_path: Path) -> None:
    """The checker itself, on synthetic module graphs: the real order passes; a reversed
    edge, a layer reaching past the base, or a base module reaching up is reported."""
    def g(edges: dict[str, list[str]]) -> dict[str, set[str]]:
        return {f"{CORE}.{a}": {f"{CORE}.{b}" for b in bs} for a, bs in edges.items()}

    good = {"tube_layout": ["tube_constants", "workspace"],
            "tube_geometry": ["_jit", "tube_layout"],
            "tube_certificate": ["tube_dynamics", "tube_obstacles", "tube_layout"],
            "tube": ["tube_kernel", "validation", "types"],
            "workspace": ["types"]}
    assert layer_violations(g(good)) == []
    assert layer_violations(g({**good, "tube_geometry": ["tube_layout", "tube_dynamics"]})) == [
        "tube_geometry -> tube_dynamics (a layer to its right)"]
    assert layer_violations(g({**good, "tube_kernel": ["tube", "funnel"]})) == [
        "tube_kernel -> funnel (not under the tube's layers)",
        "tube_kernel -> tube (a layer to its right)"]
    assert layer_violations(g({**good, "workspace": ["types", "tube_layout"]})) == [
        "workspace -> tube_layout (under the layers, imports above them)"]
    # from source files, through import_graph: a lazy import of a higher layer is found too
    (tmp_path / "tube_layout.py").write_text("import numpy\n")
    (tmp_path / "tube_geometry.py").write_text(
        "from stt_offboard.core.tube_layout import P_LEN\n"
        "def f():\n    from stt_offboard.core import tube_obstacles\n    return tube_obstacles\n")
    (tmp_path / "tube_obstacles.py").write_text("from stt_offboard.core import tube_geometry\n")
    inner, _ = import_graph(tmp_path)
    assert layer_violations(inner) == ["tube_geometry -> tube_obstacles (a layer to its right)"]


def test_the_tube_layers_import_in_order() -> None:
    inner, _ = import_graph()
    for m in (*TUBE_LAYERS, *UNDER_TUBE):  # every named module exists (a rename shows here)
        assert f"{CORE}.{m}" in inner, m
    assert f"{CORE}.tube_layout" in inner[f"{CORE}.tube_geometry"]  # the graph has edges
    bad = layer_violations(inner)
    assert not bad, "stt_offboard/core tube layers out of order: " + "; ".join(bad)


def test_the_parser_sees_module_and_function_level_imports(tmp_path: Path) -> None:
    """The checker itself: edges at module level, inside functions and methods, ``from core
    import x`` and ``import core.x as y``, relative imports; a planted circle is found."""
    (tmp_path / "__init__.py").write_text("")
    (tmp_path / "a.py").write_text("from stt_offboard.core.b import f\n")
    (tmp_path / "b.py").write_text(
        "def f():\n    from stt_offboard.core import c\n    return c\n")
    (tmp_path / "c.py").write_text(
        "class K:\n    def m(self):\n        import stt_offboard.core.a as A\n        return A\n"
        "from . import d\nimport stt_offboard.runtime.app\n")
    (tmp_path / "d.py").write_text("import numpy\n")
    inner, outer = import_graph(tmp_path)
    assert inner[f"{CORE}.a"] == {f"{CORE}.b"}
    assert inner[f"{CORE}.b"] == {f"{CORE}.c"}
    assert inner[f"{CORE}.c"] == {f"{CORE}.a", f"{CORE}.d"}
    assert outer[f"{CORE}.c"] == {"stt_offboard.runtime.app"}
    assert find_cycle(inner) == [f"{CORE}.a", f"{CORE}.b", f"{CORE}.c", f"{CORE}.a"]
    inner[f"{CORE}.c"].discard(f"{CORE}.a")
    assert find_cycle(inner) is None


def test_core_has_no_import_circle() -> None:
    inner, _ = import_graph()
    assert f"{CORE}.types" in inner[f"{CORE}.tube"]  # the graph is not empty
    cycle = find_cycle(inner)
    assert cycle is None, "import circle in stt_offboard/core: " + " -> ".join(cycle or [])


def test_core_imports_nothing_above_it() -> None:
    _, outer = import_graph()
    bad = {m: sorted(names) for m, names in outer.items() if names}
    assert not bad, (f"stt_offboard/core must not import the layers above it "
                     f"({', '.join(ABOVE_CORE)} or any other non-core module): {bad}")
