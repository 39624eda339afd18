"""Flight logs: one directory per run (ticks.csv, events.jsonl, mission.yaml, summary.json).

Format: docs/flight_log.md. ``writer.py`` writes (inside the 50 Hz loop), ``reader.py`` reads
back, ``plot.py`` is ``stt-offboard plot`` (matplotlib, imported on demand).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from stt_offboard.flightlog.writer import FlightLogError, FlightLogWriter, new_log_dir

if TYPE_CHECKING:
    from stt_offboard.flightlog.reader import FlightLog, read_flight_log

__all__ = ["FlightLog", "FlightLogError", "FlightLogWriter", "new_log_dir", "read_flight_log"]


def __getattr__(name: str) -> Any:
    """The reader on first use (PEP 562): ``fly`` writes logs and never imports it."""
    if name in ("FlightLog", "read_flight_log"):
        from stt_offboard.flightlog import reader

        return getattr(reader, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
