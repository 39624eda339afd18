"""Typed events the MAVLink session emits (frozen dataclasses, like h11's events).

Every event carries ``t_s``: the caller's monotonic time (seconds) at which the bytes that
caused it were handed to ``MavlinkSession.receive_data`` (or the ``tick`` that produced it).
Vectors are plain tuples of floats in the frame their name says (PX4 local NED: x north,
y east, z down; metres, m/s, radians).
"""

from __future__ import annotations

import enum
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any, overload

import numpy as np

from stt_offboard.link.px4_modes import Px4Mode

__all__ = [
    "Attitude",
    "BadData",
    "BadDataKind",
    "CommandAckEvent",
    "CommandOutcome",
    "CommandResult",
    "EkfReset",
    "EstimatorFlags",
    "EstimatorStatus",
    "Event",
    "ExtendedSysState",
    "Heartbeat",
    "LandedState",
    "LinkLost",
    "LinkRegained",
    "LocalPosition",
    "MavResult",
    "ObstacleBall",
    "ObstacleBlock",
    "ObstacleReport",
    "Odometry",
    "ParamResult",
    "ParamValue",
    "StatusText",
    "SysStatus",
    "Timesync",
    "VehicleDiscovered",
]

Vec3 = tuple[float, float, float]


class BadDataKind(enum.Enum):
    """Why bytes were not a message. ``SIGNATURE``/``UNSIGNED`` are rejections, not noise."""

    BAD_PREFIX = "bad_prefix"  # bytes before a start-of-frame marker
    CRC = "crc"  # framing found, checksum wrong (or unknown CRC_EXTRA)
    LENGTH = "length"  # frame length inconsistent
    INCOMPAT_FLAGS = "incompat_flags"  # MAVLink 2 frame with incompat flags we cannot handle
    TRUNCATED = "truncated"  # datagram ended inside a frame
    SIGNATURE = "signature"  # signed frame whose signature or timestamp did not verify
    UNSIGNED = "unsigned"  # unsigned frame while signing is required
    PAYLOAD = "payload"  # frame checked out but its payload would not decode
    UNVERIFIED = "unverified"  # unknown-id "frame" with a valid frame inside it: noise
    INTERNAL = "internal"  # pymavlink raised something unexpected; the buffer was reset


@dataclass(frozen=True, slots=True)
class BadData:
    """Bytes that were not accepted as a message; counted by the codec, never raised."""

    kind: BadDataKind
    reason: str
    data: bytes
    t_s: float = 0.0


class MavResult(enum.IntEnum):
    """MAV_RESULT (common.xml)."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6
    COMMAND_LONG_ONLY = 7
    COMMAND_INT_ONLY = 8
    COMMAND_UNSUPPORTED_MAV_FRAME = 9


class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE (EXTENDED_SYS_STATE.landed_state)."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class EstimatorFlags(enum.IntFlag):
    """ESTIMATOR_STATUS_FLAGS (ESTIMATOR_STATUS.flags)."""

    ATTITUDE = 1
    VELOCITY_HORIZ = 2
    VELOCITY_VERT = 4
    POS_HORIZ_REL = 8
    POS_HORIZ_ABS = 16
    POS_VERT_ABS = 32
    POS_VERT_AGL = 64
    CONST_POS_MODE = 128
    PRED_POS_HORIZ_REL = 256
    PRED_POS_HORIZ_ABS = 512
    GPS_GLITCH = 1024
    ACCEL_ERROR = 2048


@dataclass(frozen=True, slots=True)
class VehicleDiscovered:
    """First autopilot HEARTBEAT: the session now talks to (system_id, component_id)."""

    t_s: float
    system_id: int
    component_id: int
    autopilot: int  # MAV_AUTOPILOT (12 = PX4)
    vehicle_type: int  # MAV_TYPE


@dataclass(frozen=True, slots=True)
class Heartbeat:
    t_s: float
    armed: bool
    mode: Px4Mode  # decoded from custom_mode (meaningful when custom_mode_enabled)
    custom_mode_enabled: bool
    system_status: int  # MAV_STATE
    base_mode: int
    custom_mode: int
    vehicle_type: int
    autopilot: int


@dataclass(frozen=True, slots=True)
class LocalPosition:
    """LOCAL_POSITION_NED. PX4 sends it only while xy position and velocity are valid."""

    t_s: float
    time_boot_ms: int
    pos_ned_m: Vec3
    vel_ned_mps: Vec3


@dataclass(frozen=True, slots=True)
class Odometry:
    """ODOMETRY as PX4 sends it: pose in ``frame_id``, velocity in ``child_frame_id``."""

    t_s: float
    time_usec: int
    frame_id: int  # MAV_FRAME of the pose (PX4: LOCAL_NED)
    child_frame_id: int  # MAV_FRAME of the velocity (PX4: BODY_FRD or LOCAL_NED)
    pos_m: Vec3
    q_wxyz: tuple[float, float, float, float]
    vel_mps: Vec3
    rates_rps: Vec3
    reset_counter: int
    estimator_type: int
    quality_pct: int
    vel_ned_mps: Vec3 | None = None  # velocity rotated to local NED when the frames allow it


@dataclass(frozen=True, slots=True)
class EkfReset:
    """ODOMETRY.reset_counter changed: the estimate jumped (uint8, so 255 → 0 is a reset too)."""

    t_s: float
    reset_counter: int
    previous_counter: int
    resets: int  # (new − old) mod 256: how many resets happened since the last ODOMETRY


@dataclass(frozen=True, slots=True)
class Attitude:
    t_s: float
    time_boot_ms: int
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    rates_rps: Vec3  # roll, pitch, yaw rate


@dataclass(frozen=True, slots=True)
class ExtendedSysState:
    t_s: float
    landed_state: LandedState | int  # int when the value is outside MAV_LANDED_STATE
    vtol_state: int


@dataclass(frozen=True, slots=True)
class SysStatus:
    """SYS_STATUS battery and sensor health; ``None`` where the autopilot reports 'unknown'."""

    t_s: float
    voltage_v: float | None
    current_a: float | None
    remaining_pct: int | None
    sensors_present: int
    sensors_enabled: int
    sensors_health: int
    load_pct: float


@dataclass(frozen=True, slots=True)
class EstimatorStatus:
    t_s: float
    flags: EstimatorFlags
    vel_ratio: float
    pos_horiz_ratio: float
    pos_vert_ratio: float
    pos_horiz_accuracy_m: float
    pos_vert_accuracy_m: float


@dataclass(frozen=True, slots=True)
class StatusText:
    """STATUSTEXT, one frame (long texts arrive as several chunks sharing ``text_id``)."""

    t_s: float
    severity: int  # MAV_SEVERITY: 0 emergency … 7 debug
    text: str
    text_id: int
    chunk_seq: int


@dataclass(frozen=True, slots=True)
class Timesync:
    """TIMESYNC. ``tc1 == 0`` is a request (the session answers it), else a reply."""

    t_s: float
    tc1_ns: int
    ts1_ns: int


@dataclass(frozen=True, slots=True)
class CommandAckEvent:
    """One COMMAND_ACK from the vehicle, as received (matching happens in ``commands``)."""

    t_s: float
    command: int
    result: MavResult | int
    progress: int
    result_param2: int


class CommandOutcome(enum.Enum):
    ACCEPTED = "accepted"
    REJECTED = "rejected"
    TIMEOUT = "timeout"


@dataclass(frozen=True, slots=True)
class CommandResult:
    """Final outcome of one command operation (after retries and confirmations).

    ``result`` is the deciding MAV_RESULT (None on timeout, or when success was confirmed by
    HEARTBEAT only); ``attempts`` counts COMMAND_LONG frames sent.
    """

    t_s: float
    command: int
    outcome: CommandOutcome
    result: MavResult | int | None
    attempts: int
    detail: str = ""
    op_id: int = 0

    @property
    def ok(self) -> bool:
        return self.outcome is CommandOutcome.ACCEPTED


@dataclass(frozen=True, slots=True)
class ParamValue:
    t_s: float
    name: str
    value: float
    param_type: int  # MAV_PARAM_TYPE
    index: int
    count: int


@dataclass(frozen=True, slots=True)
class ParamResult:
    """Final outcome of a parameter read or write (``value`` as echoed by the vehicle)."""

    t_s: float
    name: str
    outcome: CommandOutcome
    value: float | None
    attempts: int
    op_id: int = 0

    @property
    def ok(self) -> bool:
        return self.outcome is CommandOutcome.ACCEPTED


@dataclass(frozen=True, slots=True)
class ObstacleBall:
    """A ball obstacle in local NED, as the tube consumes it (``ObstacleSet``)."""

    obstacle_id: int
    centre_ned_m: Vec3
    velocity_ned_mps: Vec3
    radius_m: float
    radius_rate_mps: float = 0.0
    position_std_m: float = float("nan")


# Columns of ObstacleBlock.state: centre (3), velocity (3), radius, radius rate.
BLOCK_COLUMNS = ("n_m", "e_m", "d_m", "vn_mps", "ve_mps", "vd_mps", "radius_m",
                 "radius_rate_mps")


class ObstacleBlock(Sequence[ObstacleBall]):
    """Balls as read-only columns: what the receive path decodes a burst of STT_OBSTACLE
    datagrams into (one numpy pass for 1,000 obstacles instead of 1,000 objects), and what
    ``ObstacleTable.apply`` writes into its rows. It is a sequence of ``ObstacleBall`` too
    (built on access), equal to the tuple of the same balls, so a report reads the same
    whichever path decoded it.

    ``ids`` (k,) int64; ``state`` (k, 8) float64, columns ``BLOCK_COLUMNS`` (local NED, m and
    m/s); ``position_std_m`` (k,) float64.
    """

    __slots__ = ("ids", "position_std_m", "state")
    ids: np.ndarray
    state: np.ndarray
    position_std_m: np.ndarray

    def __init__(self, ids: np.ndarray, state: np.ndarray, position_std_m: np.ndarray) -> None:
        ids = np.ascontiguousarray(ids, dtype=np.int64)
        state = np.ascontiguousarray(state, dtype=np.float64)
        std = np.ascontiguousarray(position_std_m, dtype=np.float64)
        k = ids.shape[0]
        if ids.shape != (k,) or state.shape != (k, 8) or std.shape != (k,):
            raise ValueError(f"ObstacleBlock: ids {ids.shape}, state {state.shape} and "
                             f"position_std_m {std.shape} must be (k,), (k, 8), (k,)")
        for a in (ids, state, std):
            a.flags.writeable = False
        object.__setattr__(self, "ids", ids)
        object.__setattr__(self, "state", state)
        object.__setattr__(self, "position_std_m", std)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"ObstacleBlock is read-only (cannot set {name})")

    @classmethod
    def from_balls(cls, balls: Sequence[ObstacleBall]) -> ObstacleBlock:
        if isinstance(balls, ObstacleBlock):
            return balls
        k = len(balls)
        state = np.empty((k, 8), dtype=np.float64)
        for i, b in enumerate(balls):
            c, v = b.centre_ned_m, b.velocity_ned_mps
            state[i] = (c[0], c[1], c[2], v[0], v[1], v[2], b.radius_m, b.radius_rate_mps)
        return cls(np.fromiter((b.obstacle_id for b in balls), np.int64, k), state,
                   np.fromiter((b.position_std_m for b in balls), np.float64, k))

    @classmethod
    def concat(cls, blocks: Sequence[ObstacleBlock]) -> ObstacleBlock:
        if len(blocks) == 1:
            return blocks[0]
        return cls(np.concatenate([b.ids for b in blocks]),
                   np.concatenate([b.state for b in blocks]),
                   np.concatenate([b.position_std_m for b in blocks]))

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    @overload
    def __getitem__(self, i: int) -> ObstacleBall: ...
    @overload
    def __getitem__(self, i: slice) -> ObstacleBlock: ...
    def __getitem__(self, i: int | slice) -> ObstacleBall | ObstacleBlock:
        if isinstance(i, slice):
            return ObstacleBlock(self.ids[i], self.state[i], self.position_std_m[i])
        r = self.state[i].tolist()
        return ObstacleBall(int(self.ids[i]), (r[0], r[1], r[2]), (r[3], r[4], r[5]), r[6], r[7],
                            float(self.position_std_m[i]))

    def __iter__(self) -> Iterator[ObstacleBall]:
        for i in range(len(self)):
            yield self[i]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Sequence) or len(other) != len(self):
            return False
        return all(a == b for a, b in zip(self, other, strict=True))

    def __hash__(self) -> int:
        return hash(tuple(self))

    def __repr__(self) -> str:
        return f"ObstacleBlock({len(self)} balls, ids {self.ids.tolist()[:8]}...)"


@dataclass(frozen=True, slots=True)
class ObstacleReport:
    """Obstacles from one message, converted to balls in local NED.

    ``source`` is the message name. ``removed_ids`` lists ids the sender retired
    (STT_OBSTACLE with action REMOVE). OBSTACLE_DISTANCE yields one ball per valid sector and
    replaces every ball of the previous scan (ids are sector indices). ``balls`` is a tuple,
    or an ``ObstacleBlock`` where the receive path decoded a burst in one pass (the same
    balls either way).
    """

    t_s: float
    source: str
    sender_time_us: int
    balls: Sequence[ObstacleBall]
    removed_ids: tuple[int, ...] = ()


@dataclass(frozen=True, slots=True)
class LinkLost:
    """No frame (of any kind) from the vehicle for ``timeout_s``."""

    t_s: float
    last_heartbeat_t_s: float  # the newest frame from the vehicle (name kept for callers)
    timeout_s: float


@dataclass(frozen=True, slots=True)
class LinkRegained:
    t_s: float
    outage_s: float


Event = (
    VehicleDiscovered
    | Heartbeat
    | LocalPosition
    | Odometry
    | EkfReset
    | Attitude
    | ExtendedSysState
    | SysStatus
    | EstimatorStatus
    | StatusText
    | Timesync
    | CommandAckEvent
    | CommandResult
    | ParamValue
    | ParamResult
    | ObstacleReport
    | LinkLost
    | LinkRegained
    | BadData
)
