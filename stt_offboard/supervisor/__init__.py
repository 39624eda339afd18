"""The safety supervisor (pure): observations and command results in, actions out.

See docs/supervisor.md for the state/transition table and the failsafe trigger table.
"""

from stt_offboard.supervisor.actions import (
    Action,
    Command,
    Finish,
    Notify,
    Outcome,
    Severity,
    StartLeg,
    Stream,
)
from stt_offboard.supervisor.states import (
    TRANSITIONS,
    Observation,
    State,
    SupervisorConfig,
    TickHealth,
)
from stt_offboard.supervisor.supervisor import TRIGGER_ORDER, Supervisor

__all__ = [
    "TRANSITIONS",
    "TRIGGER_ORDER",
    "Action",
    "Command",
    "Finish",
    "Notify",
    "Observation",
    "Outcome",
    "Severity",
    "StartLeg",
    "State",
    "Stream",
    "Supervisor",
    "SupervisorConfig",
    "TickHealth",
]
