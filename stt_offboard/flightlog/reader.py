"""Reading a flight log back (format: docs/flight_log.md); tolerant of a killed run."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stt_offboard.flightlog.writer import (
    EVENTS_FILE,
    MISSION_FILE,
    SUMMARY_FILE,
    TICKS_FILE,
    FlightLogError,
)

__all__ = ["FlightLog", "read_flight_log"]


@dataclass(slots=True)
class FlightLog:
    """A flight log read back: ticks as column → array, events, summary (None if killed)."""

    path: Path
    columns: tuple[str, ...]
    ticks: dict[str, np.ndarray]
    events: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, Any] | None = None
    mission_text: str = ""

    def __len__(self) -> int:
        return int(self.ticks["t_s"].shape[0]) if "t_s" in self.ticks else 0

    def has(self, column: str) -> bool:
        """True if the column exists and holds at least one finite value."""
        a = self.ticks.get(column)
        return a is not None and bool(np.any(np.isfinite(a)))

    def events_of(self, kind: str) -> list[dict[str, Any]]:
        return [e for e in self.events if e.get("kind") == kind]


def _complete_lines(text: str) -> list[str]:
    """Lines of a file that may have been cut mid-line by a kill: the last line counts only
    if its newline was written."""
    lines = text.split("\n")
    return lines[:-1]  # the piece after the last newline is '' or an unfinished line


def _read_ticks(path: Path) -> tuple[tuple[str, ...], dict[str, np.ndarray]]:
    lines = _complete_lines(path.read_text(encoding="ascii"))
    if not lines:
        raise FlightLogError(f"{path}: no header line")
    cols = tuple(lines[0].split(","))
    if cols[0] != "t_s":
        raise FlightLogError(f"{path}:1: first column must be t_s, got {cols[0]!r}")
    n = len(cols)
    data = np.full((len(lines) - 1, n), np.nan)
    for i, line in enumerate(lines[1:]):
        cells = line.split(",")
        if len(cells) != n:
            raise FlightLogError(f"{path}:{i + 2}: {len(cells)} cells, header has {n}")
        try:
            data[i] = [float(c) if c else math.nan for c in cells]
        except ValueError as exc:
            raise FlightLogError(f"{path}:{i + 2}: {exc}") from None
    return cols, {c: data[:, j].copy() for j, c in enumerate(cols)}


def _read_events(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    out: list[dict[str, Any]] = []
    for i, line in enumerate(_complete_lines(path.read_text(encoding="utf-8"))):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as exc:
            raise FlightLogError(f"{path}:{i + 1}: {exc.msg}") from None
        if not isinstance(obj, dict) or "kind" not in obj or "t_s" not in obj:
            raise FlightLogError(f"{path}:{i + 1}: an event needs t_s and kind, got {line!r}")
        if obj["t_s"] is None:
            obj["t_s"] = math.nan
        out.append(obj)
    return out


def read_flight_log(path: str | Path) -> FlightLog:
    """Read a flight log directory (also one whose run was killed: no summary, maybe a cut
    last line)."""
    p = Path(path)
    if not (p / TICKS_FILE).is_file():
        raise FlightLogError(f"{p}: not a flight log (no {TICKS_FILE})")
    cols, ticks = _read_ticks(p / TICKS_FILE)
    summary: dict[str, Any] | None = None
    sp = p / SUMMARY_FILE
    if sp.exists():
        try:
            summary = json.loads(sp.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise FlightLogError(f"{sp}:{exc.lineno}: {exc.msg}") from None
    mp = p / MISSION_FILE
    return FlightLog(path=p, columns=cols, ticks=ticks, events=_read_events(p / EVENTS_FILE),
                     summary=summary,
                     mission_text=mp.read_text(encoding="utf-8") if mp.exists() else "")
