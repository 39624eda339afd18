"""The supervisor is pure like the core: no asyncio, sockets, pymavlink or clock reads."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("_arch", ROOT / "tests" / "test_architecture.py")
assert _spec is not None and _spec.loader is not None
_arch = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_arch)
FILES = sorted((ROOT / "stt_offboard" / "supervisor").glob("*.py"))


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_supervisor_module_is_pure(path: Path) -> None:
    assert FILES
    assert _arch.violations(path.read_text(), path.name) == []
