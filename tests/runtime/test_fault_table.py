"""docs/faults.md against the tests, so the two cannot drift: every node id the table names
exists (found by parsing the test file, not by running it), every test of the fault-matrix
modules is named in the table (or in ALLOW below), each family has its section, and each
row's reaction bound is a number with a unit (ms or s) or "n/a"."""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "faults.md"
FAMILIES = ("Link", "State", "Obstacles", "Autopilot", "The app itself", "Bad clock",
            "Hostile input", "Security")
COLUMNS = ("fault", "injected when", "trigger", "default action", "reaction bound", "test")
MATRIX_GLOBS = ("tests/runtime/test_e2e_failsafes.py", "tests/runtime/test_e2e_exits.py",
                "tests/runtime/test_e2e_faults_*.py", "tests/runtime/test_e2e_hostile.py")
# Test functions of the matrix modules that inject no fault, so have no row (node id: why).
ALLOW = {
    # the nominal short mission on the wall clock: the realtime loop works, nothing breaks
    "tests/runtime/test_e2e_exits.py::test_short_mission_on_the_realtime_clock",
}
NODE_RE = re.compile(r"`(tests/[^`:]+\.py(?:::[A-Za-z_]\w*)+(?:\[[^\]`]*\])?)`")
BOUND_RE = re.compile(r"^(?:n/a|(?:[≤<~]\s*)?\d+(?:\.\d+)?\s?(?:ms|s)\b.*)$")


@dataclass(frozen=True)
class Row:
    line: int
    family: str
    cells: tuple[str, ...]

    @property
    def node_ids(self) -> list[str]:
        return NODE_RE.findall(self.cells[-1])


def parse_rows(text: str, src: str = "docs/faults.md") -> tuple[list[Row], list[str]]:
    """The table rows under each ``## Family`` heading, and the layout problems found."""
    rows: list[Row] = []
    problems: list[str] = []
    family: str | None = None
    seen: list[str] = []
    for n, line in enumerate(text.splitlines(), 1):
        if line.startswith("## "):
            family = line[3:].strip()
            seen.append(family)
            continue
        if not line.startswith("|") or family is None:
            continue
        cells = tuple(c.strip() for c in line.strip().strip("|").split("|"))
        if cells == COLUMNS or set("".join(cells)) <= set("-: "):
            continue  # header / separator
        if len(cells) != len(COLUMNS):
            problems.append(f"{src}:{n}: {family}: expected {len(COLUMNS)} cells "
                            f"({' | '.join(COLUMNS)}), got {len(cells)}: {line!r}")
            continue
        rows.append(Row(n, family, cells))
    for fam in FAMILIES:
        if fam not in seen:
            problems.append(f"{src}: missing section '## {fam}'")
    return rows, problems


def _functions(path: Path) -> dict[str, ast.FunctionDef | ast.AsyncFunctionDef]:
    """``name`` and ``Class::name`` → definition, for the module's top level and classes."""
    tree = ast.parse(path.read_text(), str(path))
    out: dict[str, ast.FunctionDef | ast.AsyncFunctionDef] = {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            out[node.name] = node
        elif isinstance(node, ast.ClassDef):
            for sub in node.body:
                if isinstance(sub, ast.FunctionDef | ast.AsyncFunctionDef):
                    out[f"{node.name}::{sub.name}"] = sub
    return out


def _parametrized(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    return any("parametrize" in ast.unparse(d) for d in fn.decorator_list)


def problems(doc: Path = DOC, root: Path = ROOT) -> list[str]:
    """Everything that makes the table and the tests disagree ([] when they agree)."""
    rows, out = parse_rows(doc.read_text(), str(doc.relative_to(doc.parent.parent)))
    named: set[str] = set()  # "file::function" (parameters stripped)
    for row in rows:
        where = f"docs/faults.md:{row.line}: {row.family}: {row.cells[0]!r}"
        bound = row.cells[COLUMNS.index("reaction bound")]
        if not BOUND_RE.match(bound):
            out.append(f"{where}: reaction bound: expected a number with ms or s, or n/a; "
                       f"got {bound!r}")
        ids = row.node_ids
        if not ids:
            out.append(f"{where}: test: no pytest node id in backticks, got {row.cells[-1]!r}")
        for node in ids:
            file, _, rest = node.partition("::")
            base, _, param = rest.partition("[")
            path = root / file
            if not path.is_file():
                out.append(f"{where}: test: {node}: no such file {file}")
                continue
            fn = _functions(path).get(base)
            if fn is None:
                out.append(f"{where}: test: {node}: no function {base} in {file}")
            elif param and not _parametrized(fn):
                out.append(f"{where}: test: {node}: {base} is not parametrized")
            named.add(f"{file}::{base}")
    for pattern in MATRIX_GLOBS:
        for path in sorted(root.glob(pattern)):
            file = str(path.relative_to(root))
            for name in _functions(path):
                if not name.split("::")[-1].startswith("test_"):
                    continue
                node = f"{file}::{name}"
                if node not in named and node not in ALLOW:
                    out.append(f"docs/faults.md: no row names {node}")
    return out


def test_fault_table_matches_the_tests() -> None:
    assert problems() == []


def test_every_row_has_a_known_family_and_the_matrix_modules_exist() -> None:
    rows, layout = parse_rows(DOC.read_text())
    assert layout == []
    assert {r.family for r in rows} <= set(FAMILIES)
    assert len(rows) >= 17
    assert (ROOT / MATRIX_GLOBS[0]).is_file() and (ROOT / MATRIX_GLOBS[1]).is_file()


def _copy_without(tmp_path: Path, needle: str, replace: str | None = None) -> Path:
    """A copy of docs/faults.md (as <tmp>/docs/faults.md) with the row containing ``needle``
    removed, or that row's text ``needle`` replaced by ``replace``."""
    lines = DOC.read_text().splitlines(keepends=True)
    hits = [i for i, ln in enumerate(lines) if ln.startswith("|") and needle in ln]
    assert len(hits) == 1, (needle, hits)
    if replace is None:
        del lines[hits[0]]
    else:
        lines[hits[0]] = lines[hits[0]].replace(needle, replace)
    out = tmp_path / "docs" / "faults.md"
    out.parent.mkdir(parents=True)
    out.write_text("".join(lines))
    return out


def test_a_removed_row_is_caught(tmp_path: Path) -> None:
    doc = _copy_without(tmp_path, "::test_pose_stream_stop_lands`")
    # (compared with the real doc's problems: rows others are adding may be missing today)
    assert set(problems(doc)) - set(problems()) == {
        "docs/faults.md: no row names "
        "tests/runtime/test_e2e_failsafes.py::test_pose_stream_stop_lands"}


def test_a_misnamed_test_and_a_bound_without_unit_are_caught(tmp_path: Path) -> None:
    doc = _copy_without(tmp_path, "test_geofence_lands", "test_geofence_landz")
    found = problems(doc)
    assert any("no function test_geofence_landz" in p for p in found), found
    assert any("no row names tests/runtime/test_e2e_failsafes.py::test_geofence_lands" in p
               for p in found), found
    text = DOC.read_text().replace("| ≤ 80 ms |", "| 80 |", 1)
    assert text != DOC.read_text()
    doc.write_text(text)
    assert any("reaction bound" in p and "'80'" in p for p in problems(doc))


def test_bound_format() -> None:
    for ok in ("n/a", "≤ 260 ms", "0 ms (same tick)", "1.1 s", "≤ 1.04 s (to streaming stopped)"):
        assert BOUND_RE.match(ok), ok
    for bad in ("", "fast", "260", "≤ ms", "about 1 s"):
        assert not BOUND_RE.match(bad), bad
