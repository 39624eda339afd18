"""Obstacle messages → ball obstacles in PX4 local NED (pure functions over decoded fields).

The tube (paper §2, moving balls U^(j)(t) = B(o_j, ρ_o,j)) needs centres, velocities and radii
in the vehicle's local NED frame. Three sources:

* STT_OBSTACLE (our dialect, 59200): already a ball; only MAV_FRAME_LOCAL_NED is accepted
  (anything else would need a transform we cannot check).
* OBSTACLE_DISTANCE_3D (11037): a position only; becomes a static ball of a configured radius.
  Frames: LOCAL_NED (absolute), LOCAL_OFFSET_NED (NED offset from the vehicle), BODY_FRD
  (rotated by the vehicle's yaw and offset from it; roll and pitch are ignored — a hovering
  multicopter is near level and the sensor's own mounting is unknown to us).
* OBSTACLE_DISTANCE (330): 72 range bins. Bin i points at angle_offset + i·increment degrees,
  clockwise seen from above, from north (MAV_FRAME_GLOBAL / LOCAL_NED, the default) or from the
  vehicle's nose (MAV_FRAME_BODY_FRD: add yaw). A bin is an obstacle when
  min_distance ≤ d ≤ max_distance (max + 1 means free, UINT16_MAX unknown). Each becomes a
  ball at the vehicle's altitude, radius max(configured, d·sin(increment/2)) so neighbouring
  balls cover the arc the bin spans.

Ids are namespaced so the sources cannot collide: STT id, 100000 + id (3D), 200000 + bin.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from stt_offboard.link.events import ObstacleBall, ObstacleBlock

__all__ = [
    "MAV_FRAME_BODY_FRD",
    "MAV_FRAME_GLOBAL",
    "MAV_FRAME_LOCAL_NED",
    "MAV_FRAME_LOCAL_OFFSET_NED",
    "OBSTACLE_DISTANCE_3D_ID_BASE",
    "OBSTACLE_DISTANCE_ID_BASE",
    "ObstacleConfig",
    "ObstacleRejected",
    "VehiclePose",
    "from_obstacle_distance",
    "from_obstacle_distance_3d",
    "from_stt_obstacle",
    "stt_obstacle_columns",
]

MAV_FRAME_GLOBAL = 0
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_LOCAL_OFFSET_NED = 7
MAV_FRAME_BODY_FRD = 12
OBSTACLE_DISTANCE_3D_ID_BASE = 100_000
OBSTACLE_DISTANCE_ID_BASE = 200_000
UINT16_MAX = 0xFFFF
# Plausibility bounds: finite but absurd values (a float32 field can hold 3e38) would overflow
# the tube's squared distances. No local NED frame spans 100 km.
MAX_ABS_POSITION_M = 1e5
MAX_SPEED_MPS = 500.0
MAX_RADIUS_M = 1e4
OBSTACLE_DISTANCE_BINS = 72


class ObstacleRejected(ValueError):
    """The message cannot be turned into balls (reason in the message; the session counts it)."""


@dataclass(frozen=True, slots=True)
class ObstacleConfig:
    distance_3d_radius_m: float = 0.5  # OBSTACLE_DISTANCE_3D carries no size
    distance_bin_radius_m: float = 0.2  # floor for OBSTACLE_DISTANCE balls

    def __post_init__(self) -> None:
        for name in ("distance_3d_radius_m", "distance_bin_radius_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"ObstacleConfig.{name} must be finite and >= 0, got {v!r}")


@dataclass(frozen=True, slots=True)
class VehiclePose:
    """Where the vehicle is when a body- or vehicle-relative message arrives."""

    pos_ned_m: tuple[float, float, float]
    yaw_rad: float


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


def from_stt_obstacle(
    obstacle_id: int,
    frame: int,
    action: int,
    pos: tuple[float, float, float],
    vel: tuple[float, float, float],
    radius_m: float,
    radius_rate_mps: float,
    position_std_m: float,
) -> ObstacleBall:
    """One STT_OBSTACLE as a ball (ObstacleRejected with the reason when it cannot be one).

    Called for every received STT_OBSTACLE (10,000/s in the runtime benchmark), so the
    accepted case is checked first in a few float operations: a finite sum proves every term
    finite (a NaN or ±inf term makes it NaN or ±inf), and the bounds are plain comparisons;
    anything that fails them goes through the detailed checks below, which name the
    reason. Same verdicts as those checks alone."""
    if frame != MAV_FRAME_LOCAL_NED:
        raise ObstacleRejected(f"STT_OBSTACLE {obstacle_id}: frame {frame} is not LOCAL_NED (1)")
    x, y, z = pos
    vx, vy, vz = vel
    if action != 2:
        total = x + y + z + vx + vy + vz + radius_m + radius_rate_mps
        if (total - total == 0.0 and 0.0 <= radius_m <= MAX_RADIUS_M
                and -MAX_ABS_POSITION_M <= x <= MAX_ABS_POSITION_M
                and -MAX_ABS_POSITION_M <= y <= MAX_ABS_POSITION_M
                and -MAX_ABS_POSITION_M <= z <= MAX_ABS_POSITION_M
                and -MAX_SPEED_MPS <= vx <= MAX_SPEED_MPS
                and -MAX_SPEED_MPS <= vy <= MAX_SPEED_MPS
                and -MAX_SPEED_MPS <= vz <= MAX_SPEED_MPS
                and -MAX_SPEED_MPS <= radius_rate_mps <= MAX_SPEED_MPS):
            return _ball(obstacle_id, pos, vel, radius_m, radius_rate_mps, position_std_m)
    if action != 2:  # REMOVE carries no state to check
        what = f"STT_OBSTACLE {obstacle_id}"
        if not _finite(*pos, *vel, radius_m, radius_rate_mps):
            raise ObstacleRejected(f"{what}: non-finite state")
        if not 0 <= radius_m <= MAX_RADIUS_M:
            raise ObstacleRejected(f"{what}: radius {radius_m} m outside [0, {MAX_RADIUS_M}]")
        _check_bounds(what, pos)
        if max(abs(v) for v in (*vel, radius_rate_mps)) > MAX_SPEED_MPS:
            raise ObstacleRejected(f"{what}: speed above {MAX_SPEED_MPS} m/s")
    return _ball(obstacle_id, pos, vel, radius_m, radius_rate_mps, position_std_m)


_BLOCK_FIELDS = ("x", "y", "z", "vx", "vy", "vz", "radius", "radius_rate")
# |value| bounds of those columns (the radius also >= 0)
_BLOCK_LIMITS = np.array([MAX_ABS_POSITION_M] * 3 + [MAX_SPEED_MPS] * 3
                         + [MAX_RADIUS_M, MAX_SPEED_MPS])


@functools.lru_cache(maxsize=8)
def _side_by_side(dtype: np.dtype[Any], names: tuple[str, ...]) -> int:
    """The byte offset of ``names`` in ``dtype``, which must hold them as float32 fields one
    after another (STT_OBSTACLE's state on the wire, dialect/stt.xml: anything else is a
    dialect this decoder was not written for)."""
    fields: Any = dtype.fields or {}
    offs = [fields[n][1] for n in names]
    if not (all(fields[n][0] == np.dtype("<f4") for n in names)
            and offs == list(range(offs[0], offs[0] + 4 * len(names), 4))):
        raise ValueError(f"STT_OBSTACLE fields {names} are not float32 side by side in {dtype}")
    return int(offs[0])


def _columns(payload: np.ndarray, dtype: np.dtype[Any], names: tuple[str, ...]) -> np.ndarray:
    """Float32 fields ``names`` of every row of a payload byte matrix as one (k, len(names))
    float64 array: a strided view and one widening copy."""
    first = _side_by_side(dtype, names)
    return payload[:, first : first + 4 * len(names)].view("<f4").astype(np.float64)


def stt_obstacle_columns(payload: np.ndarray, dtype: np.dtype[Any]
                         ) -> tuple[np.ndarray, ObstacleBlock]:
    """A run of STT_OBSTACLE payloads (the codec's ``FastBatch``) decoded at once: which are
    updates that ``from_stt_obstacle`` turns into a ball without a reason to reject them, and
    all of them as an ``ObstacleBlock`` under their own ids (float32 fields widened exactly).

    Accepted: frame LOCAL_NED, action not REMOVE, and the bounds of ``from_stt_obstacle``'s
    fast check, which also fail NaN and ±inf (every comparison with NaN is false). The others
    go through ``from_stt_obstacle`` one by one, so a rejection still names its reason.
    Equivalence with it is tested on random and edge values."""
    f = payload.view(dtype).reshape(len(payload))
    state = _columns(payload, dtype, _BLOCK_FIELDS)
    ok: np.ndarray = ((np.abs(state) <= _BLOCK_LIMITS).all(axis=1) & (state[:, 6] >= 0.0)
                      & (f["frame"] == MAV_FRAME_LOCAL_NED) & (f["action"] != 2))
    return ok, ObstacleBlock(f["obstacle_id"], state, f["position_std"])


# ObstacleBall built through its slot descriptors (as core.types.make_tube_sample builds
# TubeSample): the same frozen object as its __init__ builds, at about half the cost, once
# per received obstacle
(_b_id, _b_c, _b_v, _b_r, _b_rr, _b_std) = (vars(ObstacleBall)[n].__set__
                                            for n in ObstacleBall.__slots__)
assert ObstacleBall.__slots__ == ("obstacle_id", "centre_ned_m", "velocity_ned_mps", "radius_m",
                                  "radius_rate_mps", "position_std_m")
_new = object.__new__


def _ball(obstacle_id: int, pos: tuple[float, float, float], vel: tuple[float, float, float],
          radius_m: float, radius_rate_mps: float, position_std_m: float) -> ObstacleBall:
    b: ObstacleBall = _new(ObstacleBall)
    _b_id(b, obstacle_id)
    _b_c(b, pos)
    _b_v(b, vel)
    _b_r(b, radius_m)
    _b_rr(b, radius_rate_mps)
    _b_std(b, position_std_m)
    return b


def _check_bounds(what: str, pos: tuple[float, float, float]) -> None:
    if max(abs(v) for v in pos) > MAX_ABS_POSITION_M:
        raise ObstacleRejected(f"{what}: position {pos} beyond {MAX_ABS_POSITION_M} m")


def _to_ned(
    frame: int, vec: tuple[float, float, float], pose: VehiclePose | None, what: str
) -> tuple[float, float, float]:
    if frame == MAV_FRAME_LOCAL_NED:
        return vec
    if frame not in (MAV_FRAME_LOCAL_OFFSET_NED, MAV_FRAME_BODY_FRD):
        raise ObstacleRejected(f"{what}: unsupported frame {frame}")
    if pose is None:
        raise ObstacleRejected(f"{what}: frame {frame} is vehicle-relative and no pose is known")
    x, y, z = vec
    if frame == MAV_FRAME_BODY_FRD:
        c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
        x, y = c * x - s * y, s * x + c * y
    p = pose.pos_ned_m
    return (p[0] + x, p[1] + y, p[2] + z)


def from_obstacle_distance_3d(
    obstacle_id: int,
    frame: int,
    pos: tuple[float, float, float],
    pose: VehiclePose | None,
    config: ObstacleConfig,
) -> ObstacleBall:
    what = f"OBSTACLE_DISTANCE_3D {obstacle_id}"
    if not _finite(*pos):
        raise ObstacleRejected(f"{what}: non-finite position")
    _check_bounds(what, pos)
    centre = _to_ned(frame, pos, pose, what)
    _check_bounds(what, centre)
    return ObstacleBall(
        OBSTACLE_DISTANCE_3D_ID_BASE + obstacle_id,
        centre,
        (0.0, 0.0, 0.0),
        config.distance_3d_radius_m,
    )


def from_obstacle_distance(
    distances_cm: list[int] | tuple[int, ...],
    increment_deg: int,
    increment_f_deg: float,
    angle_offset_deg: float,
    min_distance_cm: int,
    max_distance_cm: int,
    frame: int,
    pose: VehiclePose | None,
    config: ObstacleConfig,
) -> tuple[ObstacleBall, ...]:
    """One ball per valid bin (see the module docstring)."""
    inc = increment_f_deg if increment_f_deg != 0 else float(increment_deg)
    if not _finite(inc, angle_offset_deg) or inc == 0:
        raise ObstacleRejected(f"OBSTACLE_DISTANCE: bad increment {inc!r}")
    if pose is None:
        raise ObstacleRejected("OBSTACLE_DISTANCE: ranges are vehicle-relative, no pose known")
    if frame in (MAV_FRAME_GLOBAL, MAV_FRAME_LOCAL_NED):
        heading0 = 0.0
    elif frame == MAV_FRAME_BODY_FRD:
        heading0 = pose.yaw_rad
    else:
        raise ObstacleRejected(f"OBSTACLE_DISTANCE: unsupported frame {frame}")
    half = math.radians(abs(inc)) / 2.0
    _check_bounds("OBSTACLE_DISTANCE vehicle pose", pose.pos_ned_m)
    px, py, pz = pose.pos_ned_m
    balls: list[ObstacleBall] = []
    for i, d_cm in enumerate(distances_cm[:OBSTACLE_DISTANCE_BINS]):
        if d_cm == UINT16_MAX or not min_distance_cm <= d_cm <= max_distance_cm:
            continue
        d_m = d_cm / 100.0
        theta = heading0 + math.radians(angle_offset_deg + i * inc)
        radius = max(config.distance_bin_radius_m, d_m * math.sin(min(half, math.pi / 2)))
        balls.append(
            ObstacleBall(
                OBSTACLE_DISTANCE_ID_BASE + i,
                (px + d_m * math.cos(theta), py + d_m * math.sin(theta), pz),
                (0.0, 0.0, 0.0),
                radius,
            )
        )
    return tuple(balls)
