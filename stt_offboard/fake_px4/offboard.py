"""SET_POSITION_TARGET_LOCAL_NED as PX4's MAVLink receiver interprets it (pure).

Rules reproduced from src/modules/mavlink/mavlink_receiver.cpp
(``handle_message_set_position_target_local_ned``):

* Only frames MAV_FRAME_LOCAL_NED (1) and MAV_FRAME_BODY_NED (8) are accepted; any other frame
  is dropped with an error (no proof of life).
* Each ignored field becomes NaN. In BODY_NED the velocity is rotated by yaw only, the
  acceleration by the full attitude, and the position is always NaN.
* Acceleration with the FORCE_SET bit (512) is rejected.
* A message with no position, velocity or acceleration left is rejected ("invalid").
* Every accepted message is proof of life (offboard_control_mode), whatever the mode; the
  trajectory setpoint itself is applied only while the vehicle is in OFFBOARD.
* target_system / target_component must be ours or 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stt_offboard.core.types import FloatArray

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_NED = 8

X_IGNORE, Y_IGNORE, Z_IGNORE = 1, 2, 4
VX_IGNORE, VY_IGNORE, VZ_IGNORE = 8, 16, 32
AX_IGNORE, AY_IGNORE, AZ_IGNORE = 64, 128, 256
FORCE_SET = 512
YAW_IGNORE = 1024
YAW_RATE_IGNORE = 2048

_NAN3 = (math.nan, math.nan, math.nan)


@dataclass(frozen=True, slots=True)
class TrajectorySetpoint:
    """PX4's trajectory_setpoint: NaN marks an uncontrolled component (local NED)."""

    position_ned_m: FloatArray
    velocity_ned_mps: FloatArray
    accel_ned_mps2: FloatArray
    yaw_rad: float
    yaw_rate_radps: float

    @property
    def has_position(self) -> bool:
        return not bool(np.all(np.isnan(self.position_ned_m)))

    @property
    def has_velocity(self) -> bool:
        return not bool(np.all(np.isnan(self.velocity_ned_mps)))

    @property
    def has_accel(self) -> bool:
        return not bool(np.all(np.isnan(self.accel_ned_mps2)))


def _pick(mask: int, bits: tuple[int, int, int], values: tuple[float, float, float],
          ignored: float) -> FloatArray:
    return np.array([ignored if mask & b else float(v) for b, v in zip(bits, values, strict=True)])


def parse_set_position_target_local_ned(
    msg: object, sysid: int, compid: int, attitude_dcm: FloatArray, yaw_rad: float
) -> tuple[TrajectorySetpoint | None, str]:
    """(setpoint, "") when PX4 would accept ``msg``; (None, reason) when it would drop it.

    ``attitude_dcm`` is the body→NED rotation (3×3) and ``yaw_rad`` its yaw, as the receiver
    reads them from vehicle_attitude at that instant.
    """
    ts = int(getattr(msg, "target_system", 0))
    tc = int(getattr(msg, "target_component", 0))
    if ts not in (0, sysid) or tc not in (0, compid):
        return None, "not_for_us"
    mask = int(msg.type_mask)  # type: ignore[attr-defined]
    frame = int(msg.coordinate_frame)  # type: ignore[attr-defined]
    with np.errstate(invalid="ignore", over="ignore"):  # ±inf fields rotate to NaN, as in C
        return _parse(msg, mask, frame, attitude_dcm, yaw_rad)


def _parse(msg: object, mask: int, frame: int, attitude_dcm: FloatArray,
           yaw_rad: float) -> tuple[TrajectorySetpoint | None, str]:
    pos_v = (msg.x, msg.y, msg.z)  # type: ignore[attr-defined]
    vel_v = (msg.vx, msg.vy, msg.vz)  # type: ignore[attr-defined]
    acc_v = (msg.afx, msg.afy, msg.afz)  # type: ignore[attr-defined]
    pos_bits = (X_IGNORE, Y_IGNORE, Z_IGNORE)
    vel_bits = (VX_IGNORE, VY_IGNORE, VZ_IGNORE)
    acc_bits = (AX_IGNORE, AY_IGNORE, AZ_IGNORE)
    if frame == MAV_FRAME_LOCAL_NED:
        pos = _pick(mask, pos_bits, pos_v, math.nan)
        vel = _pick(mask, vel_bits, vel_v, math.nan)
        acc = _pick(mask, acc_bits, acc_v, math.nan)
    elif frame == MAV_FRAME_BODY_NED:
        pos = np.array(_NAN3)
        if mask & (VX_IGNORE | VY_IGNORE | VZ_IGNORE):
            vel = np.array(_NAN3)
        else:
            vb = _pick(mask, vel_bits, vel_v, 0.0)
            c, s = math.cos(yaw_rad), math.sin(yaw_rad)
            vel = np.array([c * vb[0] - s * vb[1], s * vb[0] + c * vb[1], vb[2]])
        if mask & (AX_IGNORE | AY_IGNORE | AZ_IGNORE):
            acc = np.array(_NAN3)
        else:
            acc = np.asarray(attitude_dcm, dtype=np.float64) @ _pick(mask, acc_bits, acc_v, 0.0)
    else:
        return None, "unsupported_frame"
    yaw = math.nan if mask & YAW_IGNORE else float(msg.yaw)  # type: ignore[attr-defined]
    yaw_rate = math.nan if mask & YAW_RATE_IGNORE else float(msg.yaw_rate)  # type: ignore[attr-defined]
    sp = TrajectorySetpoint(pos, vel, acc, yaw, yaw_rate)
    if sp.has_accel and mask & FORCE_SET:
        return None, "force_not_supported"
    if not (sp.has_position or sp.has_velocity or sp.has_accel):
        return None, "invalid_no_setpoint"
    return sp, ""
