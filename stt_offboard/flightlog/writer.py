"""The flight log writer: one directory per run, written as it goes, readable after a kill.

``<log.dir>/<UTC stamp>_<mission name>/`` holds (format in docs/flight_log.md):

* ``ticks.csv``   one row per control tick, header first, numbers only (``t_s`` first). A
  missing value is an empty cell: numpy ``genfromtxt`` and pandas read it as NaN, PlotJuggler
  as "no sample". Fixed-point (``%.6f``) so no cell is ever ``1e-07`` or ``nan``: PlotJuggler
  types a column from its first non-empty cell and turns a column whose first cell is not
  plain decimal into strings.
* ``events.jsonl`` one JSON object per line: ``t_s``, ``kind``, then the fields.
* ``mission.yaml`` the mission text as flown.
* ``summary.json`` the result, written at the end; absent if the run was killed.

Every row and every event is flushed as it is written, so a kill loses at most the row being
written; ``reader.read_flight_log`` drops an incomplete last line. The writer runs inside the 50 Hz
loop: one ``%`` format of a prebuilt template per row, one write, one flush.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import enum
import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, TextIO

import numpy as np

__all__ = [
    "EVENTS_FILE",
    "MISSION_FILE",
    "SUMMARY_FILE",
    "TICKS_FILE",
    "FlightLogError",
    "FlightLogWriter",
    "new_log_dir",
]

TICKS_FILE = "ticks.csv"
EVENTS_FILE = "events.jsonl"
MISSION_FILE = "mission.yaml"
SUMMARY_FILE = "summary.json"
_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


class FlightLogError(ValueError):
    """A flight log on disk is malformed (the message names the file and line)."""


def new_log_dir(root: str | Path, mission_name: str, utc: dt.datetime | None = None) -> Path:
    """``root/<YYYYmmddTHHMMSSZ>_<mission name>`` (not created), unique within ``root``.

    The name keeps letters, digits, ``-`` and ``_`` of ``mission_name``; a second run in the
    same second gets ``-2``, ``-3`` … appended.
    """
    when = (utc or dt.datetime.now(dt.UTC)).astimezone(dt.UTC)
    safe = re.sub(r"[^A-Za-z0-9_-]+", "-", mission_name).strip("-") or "mission"
    base = Path(root) / f"{when:%Y%m%dT%H%M%SZ}_{safe}"
    path, n = base, 1
    while path.exists():
        n += 1
        path = base.with_name(f"{base.name}-{n}")
    return path


def _jsonable(obj: Any) -> Any:
    """Plain JSON for event fields and summaries: numpy → lists/numbers, enums → names,
    dataclasses → dicts, non-finite floats → null (JSON has no NaN), anything else → str."""
    if obj is None or isinstance(obj, bool | int | str):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, enum.Enum):
        return obj.name
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple | set | frozenset):
        return [_jsonable(v) for v in obj]
    if type(obj).__str__ is not object.__str__:  # type: ignore[comparison-overlap]
        return str(obj)  # a type that says how it reads (e.g. Px4Mode → "OFFBOARD")
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Path):
        return str(obj)
    return str(obj)


def _dumps(obj: Any, **kw: Any) -> str:
    return json.dumps(_jsonable(obj), allow_nan=False, ensure_ascii=False, **kw)


class FlightLogWriter:
    """Writes one flight log directory. ``tick`` per control tick, ``event`` on anything that
    happens, ``summary`` once at the end, ``close`` (or use it as a context manager)."""

    def __init__(self, dir_path: str | Path, columns: Sequence[str], mission_text: str,
                 *, decimals: int = 6) -> None:
        cols = list(columns)
        if not cols or cols[0] != "t_s":
            raise ValueError(f"flight log columns must start with 't_s', got {cols[:3]}")
        for c in cols:
            if not isinstance(c, str) or not _NAME_RE.match(c):
                raise ValueError(f"flight log column name {c!r} is not an identifier "
                                 "(letters, digits, _; numpy genfromtxt(names=True) needs it)")
        dup = sorted({c for c in cols if cols.count(c) > 1})
        if dup:
            raise ValueError(f"flight log columns repeated: {dup}")
        if not (isinstance(decimals, int) and 1 <= decimals <= 12):
            raise ValueError(f"decimals must be an int in [1, 12], got {decimals!r}")
        self.path = Path(dir_path)
        self.columns: tuple[str, ...] = tuple(cols)
        self._colset = frozenset(cols)
        self._ncols = len(cols)
        self._template = ",".join([f"%.{decimals}f"] * len(cols)) + "\n"
        self._nan = math.nan
        self.rows = 0
        self.path.mkdir(parents=True, exist_ok=True)
        # "x": never overwrite an earlier run's log
        with (self.path / MISSION_FILE).open("x", encoding="utf-8") as f:
            f.write(mission_text)
        self._ticks: TextIO = (self.path / TICKS_FILE).open("x", encoding="ascii", newline="")
        self._events: TextIO = (self.path / EVENTS_FILE).open("x", encoding="utf-8")
        self._ticks.write(",".join(cols) + "\n")
        self._ticks.flush()
        self._closed = False

    @classmethod
    def create(cls, root: str | Path, mission_name: str, columns: Sequence[str],
               mission_text: str, utc: dt.datetime | None = None) -> FlightLogWriter:
        """A writer in a new ``root/<UTC stamp>_<mission name>`` (see :func:`new_log_dir`)."""
        return cls(new_log_dir(root, mission_name, utc), columns, mission_text)

    def tick(self, row: Mapping[str, float]) -> None:
        """One control tick; keys are column names (missing → empty cell = NaN)."""
        if not row.keys() <= self._colset:
            unknown = sorted(set(row) - self._colset)
            raise ValueError(f"{self.path / TICKS_FILE}: row {self.rows + 1}: unknown columns "
                             f"{unknown} (known: {', '.join(self.columns)})")
        get, nan = row.get, self._nan
        self.tick_values([get(c, nan) for c in self.columns])

    def tick_values(self, values: Sequence[float]) -> None:
        """One control tick as its values in column order (NaN → empty cell): the 50 Hz
        loop's path, without building and checking a 41-key dict per row. Writes the very
        bytes ``tick`` writes for the same values."""
        if len(values) != self._ncols:
            raise ValueError(f"{self.path / TICKS_FILE}: row {self.rows + 1}: {len(values)} "
                             f"values for {self._ncols} columns ({', '.join(self.columns)})")
        try:
            line = self._template % tuple(values)
        except TypeError:
            bad = [(c, v) for c, v in zip(self.columns, values, strict=True)
                   if not isinstance(v, int | float | np.number)]
            raise ValueError(f"{self.path / TICKS_FILE}: row {self.rows + 1}: non-numeric "
                             f"values {bad}") from None
        if "n" in line:  # nan / ±inf → empty cell (PlotJuggler would type the column text)
            line = line.replace("-inf", "").replace("inf", "").replace("nan", "")
        self._ticks.write(line)
        self._ticks.flush()
        self.rows += 1

    def event(self, t_s: float, kind: str, **fields: Any) -> None:
        """One event line (mode change, ACK, fault, supervisor transition, failsafe …)."""
        self._events.write(_dumps({"t_s": t_s, "kind": kind, **fields}) + "\n")
        self._events.flush()

    def summary(self, obj: Mapping[str, Any]) -> None:
        """The result JSON; written to a temporary file and renamed (never half a file)."""
        tmp = self.path / (SUMMARY_FILE + ".tmp")
        tmp.write_text(_dumps(obj, indent=2) + "\n", encoding="utf-8")
        os.replace(tmp, self.path / SUMMARY_FILE)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._ticks.close()
        self._events.close()

    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc is not None and not self._closed:
            # The run ended by an exception: say so in the log (no summary is written).
            self.event(math.nan, "log_closed_by_exception", type=type(exc).__name__,
                       message=str(exc))
        self.close()
