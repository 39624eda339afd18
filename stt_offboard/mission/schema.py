"""The mission file's schema (YAML → typed, frozen, validated objects).

INTERFACE DRAFT (written first so the supervisor, the runtime and the loader agree on names).
Validation details, line-numbered errors, the paper's assumption checks and the JSON Schema
export live in ``stt_offboard/mission/loader.py``.

Frames: the file says ``frame: enu`` (x east, y north, z up, about PX4's local origin; how the
paper's cases read naturally) or ``frame: ned`` (PX4 local NED, the wire frame). Everything
the rest of the app sees is NED: ``Mission.task_for_leg`` etc. return NED, converted in one
place (``stt_offboard/mission/frames.py``).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

FrameName = Literal["enu", "ned"]
Action = Literal["hold", "land", "rtl"]
AfterLast = Literal["land", "hold", "rtl"]
ObstacleKind = Literal["STT_OBSTACLE", "OBSTACLE_DISTANCE_3D", "OBSTACLE_DISTANCE"]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", strict=False)


class Connection(_Frozen):
    address: str = "udpin:0.0.0.0:14540"  # PX4 SITL onboard link; serial:/dev/ttyTHS1:921600
    autopilot_sysid: int = 1
    autopilot_compid: int = 1
    sysid: int = 1  # ours: a companion shares its vehicle's system id
    compid: int = 191  # MAV_COMP_ID_ONBOARD_COMPUTER
    connect_timeout_s: float = 30.0  # first HEARTBEAT


class Overrides(_Frozen):
    """Key-by-key overrides of the profile's parameter groups (field names of the core
    dataclasses: TubeParams, FunnelParams, VehicleLimits, LookaheadParams, GuardParams,
    TargetApproachParams). ``null`` for lookahead/guard/target_approach turns that stage off."""

    tube: dict[str, float | int | str | bool] = Field(default_factory=dict)
    funnel: dict[str, float | int | str | bool] = Field(default_factory=dict)
    limits: dict[str, float] = Field(default_factory=dict)
    lookahead: dict[str, float | int | bool] | None = Field(default_factory=dict)
    guard: dict[str, float | int | bool] | None = Field(default_factory=dict)
    target_approach: dict[str, float] | None = Field(default_factory=dict)


class Vehicle(_Frozen):
    profile: str = "quad_3d"  # a name in stt_offboard.core.profiles.PROFILES
    overrides: Overrides = Field(default_factory=Overrides)


class Takeoff(_Frozen):
    altitude_m: float = 2.5  # above home, up positive (PX4 NAV_TAKEOFF)
    timeout_s: float = 30.0


class Ball(_Frozen):
    centre_m: tuple[float, ...]  # in the file's frame; 2 components for a 2D mission
    radius_m: float


class Leg(_Frozen):
    name: str = ""
    start: Ball
    target: Ball
    t_c_s: float  # prescribed time of this leg, from its clock start
    stay_s: float = 0.0  # stay in T after t_c (T7), then the next leg / after_last_leg
    start_late_margin_s: float = 10.0  # leg clock must start within this of its scheduled start


class Geofence(_Frozen):
    lo_m: tuple[float, ...]  # box corners in the file's frame (converted, re-sorted)
    hi_m: tuple[float, ...]
    action: Action = "hold"


class ScriptedObstacle(_Frozen):
    """One moving ball, as in the fake PX4's scenario files (docs/fake_px4.md), in the
    mission's frame. ``kind``: constant_velocity | bounce | circle | random_walk."""

    model_config = ConfigDict(frozen=True, extra="allow")
    id: int
    kind: Literal["constant_velocity", "bounce", "circle", "random_walk"]
    radius_m: float


class MavlinkObstacles(_Frozen):
    enabled: bool = True
    sources: list[tuple[int, int]] | None = None  # (sysid, compid) allowed; None = any
    kinds: list[ObstacleKind] = Field(
        default_factory=lambda: ["STT_OBSTACLE", "OBSTACLE_DISTANCE_3D", "OBSTACLE_DISTANCE"])


class Obstacles(_Frozen):
    report_max_age_s: float = 0.5  # older obstacles trigger failsafe.obstacles_stale
    mavlink: MavlinkObstacles = Field(default_factory=MavlinkObstacles)
    # App-side scripted obstacles (time: s since the first leg's clock started). For testing
    # avoidance on a real vehicle with no real obstacles; flown by `fly` and `sim` alike.
    virtual: list[ScriptedObstacle] = Field(default_factory=list)
    # Obstacles the fake PX4 publishes as STT_OBSTACLE in `sim` (time: s since fake boot).
    simulated: list[ScriptedObstacle] = Field(default_factory=list)
    simulated_rate_hz: float = 20.0


class Trigger(_Frozen):
    action: Action
    threshold: float  # unit per trigger (see Failsafe)


class Failsafe(_Frozen):
    """Per-trigger threshold and action. Units: *_s seconds, *_m metres, *_pct percent."""

    link_loss: Trigger = Trigger(action="land", threshold=1.5)  # s without HEARTBEAT
    pose_stale: Trigger = Trigger(action="land", threshold=0.2)  # s since the last pose
    estimator_reset: Trigger = Trigger(action="hold", threshold=0.5)  # m of position jump
    obstacles_stale: Trigger = Trigger(action="hold", threshold=0.5)  # s (report age)
    certificate: Trigger = Trigger(action="hold", threshold=0.5)  # s of failed certificate
    tube_exit: Trigger = Trigger(action="hold", threshold=0.3)  # m outside the tube
    geofence: Trigger = Trigger(action="hold", threshold=0.0)  # m outside the box
    battery_low: Trigger = Trigger(action="rtl", threshold=20.0)  # % remaining
    loop_overrun: Trigger = Trigger(action="hold", threshold=5.0)  # consecutive overruns
    deadline_missed: Action = "hold"  # leg deadline passed outside T / start late
    escalation_timeout_s: float = 3.0  # action not confirmed by HEARTBEAT → next: hold→land
    on_pilot_takeover: Literal["yield"] = "yield"  # stop streaming, never fight the pilot


class ExpectedParams(_Frozen):
    values: dict[str, float] = Field(
        default_factory=lambda: {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 5.0})
    on_mismatch: Literal["refuse", "warn"] = "refuse"


class LogConfig(_Frozen):
    dir: str = "logs"  # relative to the current directory


class Mission(_Frozen):
    name: str
    frame: FrameName = "enu"
    altitude_m: float | None = None  # 2D missions: flight altitude (up positive)
    connection: Connection = Field(default_factory=Connection)
    vehicle: Vehicle = Field(default_factory=Vehicle)
    takeoff: Takeoff = Field(default_factory=Takeoff)
    legs: list[Leg]
    after_last_leg: AfterLast = "land"
    geofence: Geofence | None = None
    obstacles: Obstacles = Field(default_factory=Obstacles)
    failsafe: Failsafe = Field(default_factory=Failsafe)
    expected_params: ExpectedParams = Field(default_factory=ExpectedParams)
    log: LogConfig = Field(default_factory=LogConfig)
    control_rate_hz: float = 50.0
