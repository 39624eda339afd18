"""Flight logs: one directory per run (ticks.csv, events.jsonl, mission.yaml, summary.json).

Format: docs/flight_log.md. ``writer.py`` writes (inside the 50 Hz loop), ``reader.py`` reads
back, ``plot.py`` is ``stt-offboard plot`` (matplotlib, imported on demand).
"""

from stt_offboard.flightlog.reader import FlightLog, read_flight_log
from stt_offboard.flightlog.writer import FlightLogError, FlightLogWriter, new_log_dir

__all__ = ["FlightLog", "FlightLogError", "FlightLogWriter", "new_log_dir", "read_flight_log"]
