"""The mission file's JSON Schema, exported from the pydantic models (for editors).

``missions/mission.schema.json`` is checked in and a test asserts it equals :func:`export`,
so it cannot drift from ``schema.py``. Regenerate with
``python -m stt_offboard.mission.jsonschema``. Example files point editors at it with a first
line ``# yaml-language-server: $schema=./mission.schema.json``. The schema covers the per-key
rules only; the loader's semantic checks (dims, the paper's assumptions, ...) are not in it.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from stt_offboard.mission.schema import Mission

SCHEMA_PATH = Path(__file__).resolve().parents[2] / "missions" / "mission.schema.json"
SCHEMA_ID = "https://stt-offboard.invalid/mission.schema.json"


def export() -> str:
    """The schema as the exact text of the checked-in file (sorted keys, 2-space indent)."""
    schema = Mission.model_json_schema()
    schema = {"$schema": "https://json-schema.org/draft/2020-12/schema", "$id": SCHEMA_ID,
              **schema}
    return json.dumps(schema, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    out = Path(argv[0]) if argv else SCHEMA_PATH
    out.write_text(export(), encoding="utf-8")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
