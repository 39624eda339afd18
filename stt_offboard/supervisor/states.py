"""States, the per-tick observation, configuration and the transition table (pure values).

The table ``TRANSITIONS`` is the one place that says which state may follow which; the
supervisor refuses (and a test checks it never attempts) any other. docs/supervisor.md
prints it with the conditions.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, fields

from stt_offboard.link.state import TelemetryState

__all__ = [
    "FLYING",
    "OFFBOARD_CONTROLLED",
    "STREAMING",
    "TRANSITIONS",
    "Observation",
    "State",
    "SupervisorConfig",
    "TickHealth",
]


class State(enum.Enum):
    IDLE = "idle"  # waiting for the first fresh HEARTBEAT
    PREFLIGHT = "preflight"  # checks: link, pose, battery, params, mission, kernels
    ARMING = "arming"  # arm sent; confirmed by HEARTBEAT armed
    TAKEOFF = "takeoff"  # NAV_TAKEOFF; done at altitude or AUTO.LOITER after AUTO.TAKEOFF
    OFFBOARD_ENTRY = "offboard_entry"  # streaming hold_here, then DO_SET_MODE OFFBOARD
    TRANSIT = "transit"  # in OFFBOARD, flying to the current leg's S
    LEG = "leg"  # leg clock running, t ∈ [0, t_c]
    STAY = "stay"  # t ∈ [t_c, t_c + stay_s], still streaming the leg (T7)
    LANDING = "landing"  # after_last_leg commanded (land / hold / rtl), waiting for it
    DONE = "done"  # Finish emitted; step() does nothing any more
    FAILSAFE = "failsafe"  # a trigger fired: streaming none for good, action in progress


TRANSITIONS: dict[State, frozenset[State]] = {
    State.IDLE: frozenset({State.PREFLIGHT, State.DONE}),
    State.PREFLIGHT: frozenset({State.ARMING, State.DONE}),
    State.ARMING: frozenset({State.TAKEOFF, State.DONE}),
    State.TAKEOFF: frozenset({State.OFFBOARD_ENTRY, State.FAILSAFE, State.DONE}),
    State.OFFBOARD_ENTRY: frozenset({State.TRANSIT, State.LEG, State.FAILSAFE, State.DONE}),
    State.TRANSIT: frozenset({State.LEG, State.FAILSAFE, State.DONE}),
    State.LEG: frozenset({State.STAY, State.LEG, State.TRANSIT, State.LANDING,
                          State.FAILSAFE, State.DONE}),
    State.STAY: frozenset({State.LEG, State.TRANSIT, State.LANDING, State.FAILSAFE,
                           State.DONE}),
    State.LANDING: frozenset({State.FAILSAFE, State.DONE}),  # FAILSAFE: pilot took over
    State.FAILSAFE: frozenset({State.DONE}),
    State.DONE: frozenset(),
}

FLYING = frozenset({State.TAKEOFF, State.OFFBOARD_ENTRY, State.TRANSIT, State.LEG, State.STAY})
STREAMING = frozenset({State.OFFBOARD_ENTRY, State.TRANSIT, State.LEG, State.STAY})
OFFBOARD_CONTROLLED = frozenset({State.TRANSIT, State.LEG, State.STAY})


@dataclass(frozen=True, slots=True)
class TickHealth:
    """The flight stack's verdict on the last control tick (while a leg or transit streams)."""

    certificate_ok: bool
    tube_exit_m: float  # distance outside the tube (0 inside)
    outside_geofence_m: float  # distance outside the geofence box (0 inside)
    pose_age_s: float  # age of the pose the tick used


@dataclass(frozen=True, slots=True)
class Observation:
    """Everything the supervisor looks at, built by the runtime once per control tick."""

    now_s: float  # monotonic, same clock as the TelemetryState stamps
    telemetry: TelemetryState
    kernels_warm: bool
    mission_valid: bool
    params_ok: bool | None  # None: not read yet; False: mismatch with on_mismatch='refuse'
    param_problems: tuple[str, ...] = ()
    inside_start: bool = False  # vehicle inside the current leg's S
    inside_target: bool = False  # vehicle inside the current leg's T
    transit_done: bool = False  # the transit reached the current leg's S
    tick: TickHealth | None = None
    obstacle_age_s: float | None = None  # None: no MAVLink obstacles expected
    loop_overruns_in_row: int = 0
    signal: str | None = None  # "SIGINT" / "SIGTERM" once received (stays set)
    crashed: str | None = None  # a runtime task failed: its error


_MAY_BE_ZERO = frozenset({"stream_before_offboard_s", "preflight_battery_margin_pct"})


@dataclass(frozen=True, slots=True)
class SupervisorConfig:
    """Everything the mission file does not say. Times in s; all limits strict unless noted."""

    heartbeat_max_age_s: float = 1.5  # arm gate: HEARTBEAT age ≤ this (PX4 sends 1 Hz)
    # link_loss also fires when other frames flow but no HEARTBEAT came for this long (the
    # mode, hence a pilot takeover, is unknown): three lost 1 Hz beats plus jitter, so 20 %
    # packet loss (0.8 % per beat) rarely trips it; failsafe.link_loss.threshold is for frames.
    heartbeat_loss_s: float = 3.5
    preflight_timeout_s: float = 60.0  # PREFLIGHT → abort (the EKF needs ~10–15 s in SITL)
    preflight_pose_max_age_s: float = 0.5  # LOCAL_POSITION_NED age ≤ this to arm
    estimator_max_age_s: float = 3.0  # ESTIMATOR_STATUS (1 Hz) age ≤ this to arm
    preflight_battery_margin_pct: float = 5.0  # arm only above battery_low + this
    require_battery_pct: bool = False  # unknown battery: warn (False) or refuse (True)
    arm_confirm_timeout_s: float = 5.0  # HEARTBEAT armed within this of the arm command
    takeoff_alt_tolerance_m: float = 0.3  # |altitude − takeoff altitude| ≤ this: done
    stream_before_offboard_s: float = 0.5  # hold_here streamed this long before OFFBOARD
    offboard_confirm_timeout_s: float = 3.0  # HEARTBEAT OFFBOARD within this (1 Hz HB)
    offboard_retries: int = 1  # further DO_SET_MODE attempts after a refusal / timeout
    transit_budget_s: float = 30.0  # leg 0 is scheduled this long after OFFBOARD confirmed
    signal_action: str = "hold"  # on SIGINT/SIGTERM in flight (hold | land | rtl)
    crash_action: str = "land"  # when a runtime task failed in flight
    takeoff_failure_action: str = "land"  # takeoff refused / timed out (safe on the ground)
    offboard_refused_action: str = "hold"
    # LANDING / FAILSAFE with the link down this long: give up waiting for it and finish (the
    # vehicle is in PX4's own offboard-loss failsafe; nothing we could send would arrive)
    link_lost_exit_s: float = 120.0

    def __post_init__(self) -> None:
        for name in ("signal_action", "crash_action", "takeoff_failure_action",
                     "offboard_refused_action"):
            value = getattr(self, name)
            if value not in ("hold", "land", "rtl"):
                raise ValueError(f"SupervisorConfig.{name}: {value!r} is not hold, land or rtl")
        if self.offboard_retries < 0:
            raise ValueError(f"SupervisorConfig.offboard_retries: {self.offboard_retries} < 0")
        for f in fields(self):
            if f.type != "float":  # (annotations are strings here: __future__ annotations)
                continue
            value = getattr(self, f.name)
            # a timeout, age or tolerance of 0 or less (or NaN) would fire at once or never
            zero_ok = f.name in _MAY_BE_ZERO
            if not (math.isfinite(value) and (value >= 0.0 if zero_ok else value > 0.0)):
                raise ValueError(f"SupervisorConfig.{f.name}: {value!r} must be finite and "
                                 f"{'>= 0' if zero_ok else '> 0'}")
