"""The mission file's schema (YAML → typed, frozen, validated objects).

INTERFACE DRAFT (written first so the supervisor, the runtime and the loader agree on names).
Validation details, line-numbered errors, the paper's assumption checks and the JSON Schema
export live in ``stt_offboard/mission/loader.py``.

Frames: the file says ``frame: enu`` (x east, y north, z up, about PX4's local origin; how the
paper's cases read naturally) or ``frame: ned`` (PX4 local NED, the wire frame). Everything
the rest of the app sees is NED: ``loader.LoadedMission`` (``legs_ned``, ``geofence_ned``,
the obstacle fields) holds the NED forms, converted in one place (``mission/frames.py``).

Constraints here are per field (types, signs, lengths); what needs the whole file (dims agree,
the paper's assumptions, geofence, profile and overrides, obstacle entries) is checked by the
loader. Non-finite numbers (.nan, .inf) are refused everywhere.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

FrameName = Literal["enu", "ned"]
Action = Literal["hold", "land", "rtl"]
AfterLast = Literal["land", "hold", "rtl"]
ObstacleKind = Literal["STT_OBSTACLE", "OBSTACLE_DISTANCE_3D", "OBSTACLE_DISTANCE"]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", strict=False, allow_inf_nan=False)


class Signing(_Frozen):
    """MAVLink 2 signing of one link (docs/security.md). The mission names an owner-only key
    file (32 raw bytes or 64 hex digits), never the key; the loader reads and checks it once."""

    key_file: str = Field(min_length=1)  # relative: to the mission file's directory
    link_id: int = Field(0, ge=0, le=255)  # our signature's link id on this link
    require_signed: bool = True  # drop unsigned incoming frames (wrong signatures: always)
    unsigned_allowed: list[str] = Field(default_factory=list)  # message names, e.g. RADIO_STATUS


class Connection(_Frozen):
    address: str = "udpin:0.0.0.0:14540"  # PX4 SITL onboard link; serial:/dev/ttyTHS1:921600
    signing: Signing | None = None  # None: unsigned MAVLink 2
    autopilot_sysid: int = Field(1, ge=1, le=255)
    autopilot_compid: int = Field(1, ge=0, le=255)
    sysid: int = Field(1, ge=1, le=255)  # ours: a companion shares its vehicle's system id
    compid: int = Field(191, ge=0, le=255)  # MAV_COMP_ID_ONBOARD_COMPUTER
    connect_timeout_s: float = Field(30.0, gt=0)  # first HEARTBEAT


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
    profile: str = Field("quad_3d", min_length=1)  # a name in stt_offboard.core.profiles.PROFILES
    overrides: Overrides = Field(default_factory=Overrides)
    # Linear drag the speed plan must be feasible under (1/s: a = −k·v). PX4 acceleration
    # setpoints are not drag-compensated; SIH (SITL) has 1.0, a real airframe has rotor drag.
    # Holding the tube's top speed costs k·v of the horizontal acceleration limit; the
    # loader refuses a plan that spends more than half of it (the funnel needs the rest).
    drag_per_s: float = Field(1.0, ge=0.0, allow_inf_nan=False)


class Takeoff(_Frozen):
    altitude_m: float = Field(2.5, gt=0)  # above home, up positive (PX4 NAV_TAKEOFF)
    timeout_s: float = Field(30.0, gt=0)


class Ball(_Frozen):
    centre_m: tuple[float, ...] = Field(min_length=2, max_length=3)  # file's frame; 2 in 2D
    radius_m: float = Field(gt=0)


class Leg(_Frozen):
    name: str = ""
    start: Ball
    target: Ball
    t_c_s: float = Field(gt=0)  # prescribed time of this leg, from its clock start
    stay_s: float = Field(0.0, ge=0)  # stay in T after t_c (T7), then next leg / after_last_leg
    # leg clock must start within this of its scheduled start
    start_late_margin_s: float = Field(10.0, ge=0)


class Geofence(_Frozen):
    lo_m: tuple[float, ...] = Field(min_length=2, max_length=3)  # corners, file's frame
    hi_m: tuple[float, ...] = Field(min_length=2, max_length=3)  # (converted, re-sorted)
    action: Action = "hold"

    @model_validator(mode="after")
    def _lo_below_hi(self) -> Geofence:
        if len(self.lo_m) == len(self.hi_m) and not all(
                a < b for a, b in zip(self.lo_m, self.hi_m, strict=True)):
            raise ValueError(f"lo_m must be < hi_m on every axis, got lo_m={list(self.lo_m)} "
                             f"hi_m={list(self.hi_m)}")
        return self


class ScriptedObstacle(_Frozen):
    """One moving ball, as in the fake PX4's scenario files (docs/fake_px4.md), in the
    mission's frame. ``kind``: constant_velocity | bounce | circle | random_walk. The kind's
    own keys (start_m, velocity_mps, box_min_m, ...) are checked by the one obstacle parser,
    ``stt_offboard.sim.obstacles.parse_obstacle_entry`` (the fake PX4's too)."""

    model_config = ConfigDict(frozen=True, extra="allow", allow_inf_nan=False)
    id: int = Field(ge=0, le=65535)  # STT_OBSTACLE.obstacle_id
    kind: Literal["constant_velocity", "bounce", "circle", "random_walk"]
    radius_m: float = Field(gt=0)


class ObstacleLink(_Frozen):
    """A separate MAVLink link for obstacle messages (e.g. a perception computer); when set,
    obstacle messages on the autopilot link are ignored (counted)."""

    address: str = Field(min_length=1)  # e.g. udpin:0.0.0.0:14541
    signing: Signing | None = None


class MavlinkObstacles(_Frozen):
    enabled: bool = True
    sources: list[tuple[int, int]] | None = None  # (sysid, compid) allowed; None = any
    kinds: list[ObstacleKind] = Field(
        default_factory=lambda: ["STT_OBSTACLE", "OBSTACLE_DISTANCE_3D", "OBSTACLE_DISTANCE"])
    connection: ObstacleLink | None = None  # None: obstacles come on the autopilot link


class Obstacles(_Frozen):
    report_max_age_s: float = Field(0.5, gt=0)  # older obstacles trigger failsafe.obstacles_stale
    mavlink: MavlinkObstacles = Field(default_factory=MavlinkObstacles)
    # App-side scripted obstacles (time: s since the first leg's clock started). For testing
    # avoidance on a real vehicle with no real obstacles; flown by `fly` and `sim` alike.
    virtual: list[ScriptedObstacle] = Field(default_factory=list)
    # Obstacles the fake PX4 publishes as STT_OBSTACLE in `sim` (time: s since fake boot).
    simulated: list[ScriptedObstacle] = Field(default_factory=list)
    simulated_rate_hz: float = Field(20.0, gt=0)


class Trigger(_Frozen):
    action: Action
    threshold: float = Field(ge=0)  # unit per trigger (see Failsafe)


class Failsafe(_Frozen):
    """Per-trigger threshold and action. Units: *_s seconds, *_m metres, *_pct percent."""

    link_loss: Trigger = Trigger(action="land", threshold=1.5)  # s without any autopilot frame
    pose_stale: Trigger = Trigger(action="land", threshold=0.2)  # s since the last pose
    # s of bit-identical LOCAL_POSITION_NED position + velocity (a stuck estimator; 9 samples)
    pose_frozen: Trigger = Trigger(action="land", threshold=0.3)
    estimator_reset: Trigger = Trigger(action="hold", threshold=0.5)  # m of position jump
    obstacles_stale: Trigger = Trigger(action="hold", threshold=0.5)  # s (report age)
    certificate: Trigger = Trigger(action="hold", threshold=0.5)  # s of failed certificate
    tube_exit: Trigger = Trigger(action="hold", threshold=0.3)  # m outside the tube
    geofence: Trigger = Trigger(action="hold", threshold=0.0)  # m outside the box
    battery_low: Trigger = Trigger(action="rtl", threshold=20.0)  # % remaining
    loop_overrun: Trigger = Trigger(action="hold", threshold=5.0)  # consecutive overruns
    deadline_missed: Action = "hold"  # leg deadline passed outside T / start late
    # action not confirmed by HEARTBEAT → next: hold→land
    escalation_timeout_s: float = Field(3.0, gt=0)
    on_pilot_takeover: Literal["yield"] = "yield"  # stop streaming, never fight the pilot


class ExpectedParams(_Frozen):
    values: dict[str, float] = Field(
        default_factory=lambda: {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 5.0})
    on_mismatch: Literal["refuse", "warn"] = "refuse"


class LogConfig(_Frozen):
    dir: str = Field("logs", min_length=1)  # relative, no "..": checked by the loader


class Mission(_Frozen):
    name: str = Field(min_length=1)
    frame: FrameName = "enu"
    altitude_m: float | None = Field(None, gt=0)  # 2D missions: flight altitude (up positive)
    connection: Connection = Field(default_factory=Connection)
    vehicle: Vehicle = Field(default_factory=Vehicle)
    takeoff: Takeoff = Field(default_factory=Takeoff)
    legs: list[Leg] = Field(min_length=1)
    after_last_leg: AfterLast = "land"
    geofence: Geofence | None = None
    obstacles: Obstacles = Field(default_factory=Obstacles)
    failsafe: Failsafe = Field(default_factory=Failsafe)
    expected_params: ExpectedParams = Field(default_factory=ExpectedParams)
    log: LogConfig = Field(default_factory=LogConfig)
    control_rate_hz: float = Field(50.0, gt=0)
