"""The pure core must stay pure: no asyncio, sockets, pymavlink or clock reads.

Walks the AST of every module under ``stt_offboard/core`` and fails on a forbidden import or
a call of a wall/monotonic clock. This is what keeps the core testable at thousands of steps
per second and the asyncio shell replaceable.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

CORE = Path(__file__).resolve().parents[1] / "stt_offboard" / "core"
FORBIDDEN_MODULES = {"asyncio", "socket", "pymavlink", "mavsdk", "selectors", "threading", "time"}
FORBIDDEN_CALLS = {"time.time", "time.monotonic", "time.perf_counter", "datetime.now"}


def violations(source: str, name: str) -> list[str]:
    """Every forbidden import or clock call in ``source``, as ``name:line what``."""
    found: list[str] = []
    for node in ast.walk(ast.parse(source, filename=name)):
        if isinstance(node, ast.Import):
            found += [
                f"{name}:{node.lineno} imports {a.name}"
                for a in node.names
                if a.name.split(".")[0] in FORBIDDEN_MODULES
            ]
        elif isinstance(node, ast.ImportFrom) and node.module:
            if node.module.split(".")[0] in FORBIDDEN_MODULES:
                found.append(f"{name}:{node.lineno} imports from {node.module}")
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            value = node.func.value
            if isinstance(value, ast.Name) and f"{value.id}.{node.func.attr}" in FORBIDDEN_CALLS:
                found.append(f"{name}:{node.lineno} calls {value.id}.{node.func.attr}")
    return found


def _core_files() -> list[Path]:
    files = sorted(CORE.rglob("*.py"))
    assert files, "no core modules found"
    return files


@pytest.mark.parametrize("path", _core_files(), ids=lambda p: p.name)
def test_core_module_is_pure(path: Path) -> None:
    assert violations(path.read_text(), path.name) == []


@pytest.mark.parametrize(
    "source",
    ["import asyncio\n", "from pymavlink import mavutil\n", "import socket as s\n",
     "import time\nt = time.monotonic()\n"],
)
def test_checker_catches_forbidden_code(source: str) -> None:
    """The checker itself must be able to fail."""
    assert violations(source, "bad.py") != []
