"""What the supervisor asks the runtime to do (frozen values; the runtime executes them in order).

A step returns a list of these. The runtime sends the MAVLink for a ``Command``, switches its
50 Hz setpoint loop on ``Stream``, (re)starts the mission clock of a leg on ``StartLeg``,
forwards ``Notify`` as STATUSTEXT plus a log line, and exits after ``Finish``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Literal

__all__ = [
    "Action",
    "Command",
    "CommandName",
    "Finish",
    "Notify",
    "Outcome",
    "Severity",
    "StartLeg",
    "Stream",
    "StreamKind",
]

CommandName = Literal["arm", "takeoff", "offboard", "hold", "land", "rtl", "disarm"]
StreamKind = Literal["none", "transit", "leg", "hold_here"]


class Severity(enum.IntEnum):
    """MAV_SEVERITY (common.xml): lower is more severe."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


@dataclass(frozen=True, slots=True)
class Command:
    """Send one vehicle command. hold = AUTO.LOITER, land = NAV_LAND, rtl = AUTO.RTL,
    offboard = DO_SET_MODE(1, 6, 0), takeoff = NAV_TAKEOFF, disarm only on the ground."""

    name: CommandName


@dataclass(frozen=True, slots=True)
class Stream:
    """What the setpoint loop sends from now on. ``none`` stops setpoints: PX4 re-enters
    OFFBOARD by itself if they resume, so after a failsafe or takeover it stays ``none``."""

    kind: StreamKind


@dataclass(frozen=True, slots=True)
class StartLeg:
    """Mission clock of leg ``index`` starts at ``t0_s`` (monotonic s): t = now − t0."""

    index: int
    t0_s: float


@dataclass(frozen=True, slots=True)
class Notify:
    """STATUSTEXT to the GCS and a log line; ``severity`` is MAV_SEVERITY (0..7)."""

    severity: Severity
    text: str


@dataclass(frozen=True, slots=True)
class Outcome:
    """How the run ended. ``failsafe``: the trigger name, or None; ``final_mode``: the last
    HEARTBEAT mode's name; ``landed``: disarmed or EXTENDED_SYS_STATE on ground."""

    success: bool
    reason: str
    failsafe: str | None
    final_mode: str | None
    landed: bool


@dataclass(frozen=True, slots=True)
class Finish:
    """The run is over; the runtime logs ``outcome`` and exits (nonzero unless success)."""

    outcome: Outcome


Action = Command | Stream | StartLeg | Notify | Finish
