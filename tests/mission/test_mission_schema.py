"""Checked-in generated files cannot drift: the JSON Schema and the dense example."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from stt_offboard.mission.jsonschema import SCHEMA_PATH, export
from stt_offboard.mission.schema import Mission

ROOT = Path(__file__).resolve().parents[2]


def test_checked_in_json_schema_equals_the_export() -> None:
    assert SCHEMA_PATH == ROOT / "missions" / "mission.schema.json"
    assert SCHEMA_PATH.read_text(encoding="utf-8") == export(), (
        "missions/mission.schema.json is stale: python -m stt_offboard.mission.jsonschema")


def test_json_schema_carries_the_field_constraints() -> None:
    schema = json.loads(export())
    assert schema["required"] == ["name", "legs"]
    assert set(schema["properties"]) == set(Mission.model_fields)
    ball = schema["$defs"]["Ball"]
    assert ball["properties"]["radius_m"]["exclusiveMinimum"] == 0
    assert ball["additionalProperties"] is False


def test_dense_example_equals_its_generator() -> None:
    sys.path.insert(0, str(ROOT))
    try:
        from tools.gen_dense_mission import DEFAULT_OUT, render
    finally:
        sys.path.remove(str(ROOT))
    assert DEFAULT_OUT.read_text() == render(), "regenerate: python3 tools/gen_dense_mission.py"
