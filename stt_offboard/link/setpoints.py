"""SET_POSITION_TARGET_LOCAL_NED encoders for PX4 offboard (pure; no NaN reaches the wire).

type_mask bits (set = ignore the field; common.xml POSITION_TARGET_TYPEMASK):
1,2,4 x/y/z · 8,16,32 vx/vy/vz · 64,128,256 afx/afy/afz · 512 FORCE_SET · 1024 yaw ·
2048 yaw_rate. PX4 (mavlink_receiver.cpp) accepts only MAV_FRAME_LOCAL_NED (1) and
MAV_FRAME_BODY_NED (8), rejects FORCE_SET with acceleration and an all-ignored mask, and turns
ignored fields into NaN itself. We always send LOCAL_NED and put 0.0 in ignored fields.

Acceleration is gravity-excluded, NED (z down: afz < 0 pushes up; afz = 0 means hover thrust
on PX4's hover-thrust estimate — open loop in z, see PX4 issue #26693). Always all three axes:
PositionControl needs x/y as a pair.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

__all__ = [
    "IGNORE_ACCEL",
    "IGNORE_FORCE",
    "IGNORE_POS",
    "IGNORE_VEL",
    "IGNORE_YAW",
    "IGNORE_YAW_RATE",
    "MAV_FRAME_LOCAL_NED",
    "TYPE_MASK_ACCEL",
    "TYPE_MASK_ACCEL_YAW",
    "TYPE_MASK_ACCEL_YAW_RATE",
    "TYPE_MASK_POS",
    "TYPE_MASK_POS_YAW",
    "TYPE_MASK_VEL",
    "TYPE_MASK_VEL_YAW",
    "TYPE_MASK_VEL_YAW_RATE",
    "PositionTargetLocalNed",
    "accel_setpoint",
    "position_setpoint",
    "time_boot_ms",
    "velocity_setpoint",
]

MAV_FRAME_LOCAL_NED = 1

IGNORE_POS = 1 | 2 | 4  # x, y, z
IGNORE_VEL = 8 | 16 | 32  # vx, vy, vz
IGNORE_ACCEL = 64 | 128 | 256  # afx, afy, afz
IGNORE_FORCE = 512  # FORCE_SET: "afx/afy/afz are forces" — PX4 drops such acceleration setpoints
IGNORE_YAW = 1024
IGNORE_YAW_RATE = 2048

TYPE_MASK_ACCEL = IGNORE_POS | IGNORE_VEL | IGNORE_YAW | IGNORE_YAW_RATE  # 3135 = 0x0C3F
TYPE_MASK_ACCEL_YAW = IGNORE_POS | IGNORE_VEL | IGNORE_YAW_RATE  # 2111
TYPE_MASK_ACCEL_YAW_RATE = IGNORE_POS | IGNORE_VEL | IGNORE_YAW  # 1087
TYPE_MASK_VEL = IGNORE_POS | IGNORE_ACCEL | IGNORE_YAW | IGNORE_YAW_RATE  # 3527
TYPE_MASK_VEL_YAW = IGNORE_POS | IGNORE_ACCEL | IGNORE_YAW_RATE  # 2503
TYPE_MASK_VEL_YAW_RATE = IGNORE_POS | IGNORE_ACCEL | IGNORE_YAW  # 1479
TYPE_MASK_POS = IGNORE_VEL | IGNORE_ACCEL | IGNORE_YAW | IGNORE_YAW_RATE  # 3576
TYPE_MASK_POS_YAW = IGNORE_VEL | IGNORE_ACCEL | IGNORE_YAW_RATE  # 2552

_UINT32 = 1 << 32


def time_boot_ms(t_s: float) -> int:
    """Caller's monotonic seconds → the uint32 milliseconds field (wraps after ~49.7 days)."""
    if not math.isfinite(t_s) or t_s < 0:
        raise ValueError(f"setpoint time t_s must be finite and >= 0, got {t_s!r}")
    return int(t_s * 1000.0) % _UINT32


def _vec3(name: str, v: Sequence[float]) -> tuple[float, float, float]:
    if len(v) != 3:
        raise ValueError(f"{name} must have 3 components (NED), got {len(v)}")
    out = (float(v[0]), float(v[1]), float(v[2]))
    if not all(math.isfinite(c) for c in out):
        raise ValueError(f"{name} must be finite, got {out}")
    return out


def _scalar(name: str, v: float | None) -> float:
    if v is None:
        return 0.0
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"{name} must be finite, got {f!r}")
    return f


_ZERO3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class PositionTargetLocalNed:
    """One SET_POSITION_TARGET_LOCAL_NED, validated (finite, LOCAL_NED, sane mask)."""

    time_boot_ms: int
    type_mask: int
    pos_ned_m: tuple[float, float, float] = _ZERO3
    vel_ned_mps: tuple[float, float, float] = _ZERO3
    accel_ned_mps2: tuple[float, float, float] = _ZERO3
    yaw_rad: float = 0.0
    yaw_rate_rps: float = 0.0
    frame: int = MAV_FRAME_LOCAL_NED

    def __post_init__(self) -> None:
        if self.frame != MAV_FRAME_LOCAL_NED:
            raise ValueError(f"setpoint frame must be MAV_FRAME_LOCAL_NED (1), got {self.frame}")
        if not 0 <= self.type_mask <= 0xFFFF:
            raise ValueError(f"type_mask must be a uint16, got {self.type_mask}")
        if self.type_mask & IGNORE_FORCE:
            raise ValueError("type_mask FORCE_SET (512): PX4 drops such setpoints")
        all_ignored = IGNORE_POS | IGNORE_VEL | IGNORE_ACCEL | IGNORE_YAW | IGNORE_YAW_RATE
        if self.type_mask & all_ignored == all_ignored:
            raise ValueError(f"type_mask {self.type_mask} ignores every field; PX4 rejects it")
        for name in ("pos_ned_m", "vel_ned_mps", "accel_ned_mps2"):
            _vec3(name, getattr(self, name))
        _scalar("yaw_rad", self.yaw_rad)
        _scalar("yaw_rate_rps", self.yaw_rate_rps)
        if not 0 <= self.time_boot_ms < _UINT32:
            raise ValueError(f"time_boot_ms must be a uint32, got {self.time_boot_ms}")

    def to_message(self, mav: Any, target_system: int, target_component: int) -> Any:
        """The pymavlink message (encode it with ``MavlinkCodec.encode``)."""
        p, v, a = self.pos_ned_m, self.vel_ned_mps, self.accel_ned_mps2
        return mav.set_position_target_local_ned_encode(
            self.time_boot_ms,
            target_system,
            target_component,
            self.frame,
            self.type_mask,
            p[0],
            p[1],
            p[2],
            v[0],
            v[1],
            v[2],
            a[0],
            a[1],
            a[2],
            self.yaw_rad,
            self.yaw_rate_rps,
        )


def _yaw_variant(
    masks: tuple[int, int, int], yaw_rad: float | None, yaw_rate_rps: float | None
) -> int:
    """Pick (plain, with yaw, with yaw rate) from ``masks``; yaw and yaw rate exclude each other."""
    if yaw_rad is not None and yaw_rate_rps is not None:
        raise ValueError("give yaw_rad or yaw_rate_rps, not both")
    plain, with_yaw, with_rate = masks
    if yaw_rad is not None:
        return with_yaw
    return with_rate if yaw_rate_rps is not None else plain


def accel_setpoint(
    t_s: float,
    accel_ned_mps2: Sequence[float],
    *,
    yaw_rad: float | None = None,
    yaw_rate_rps: float | None = None,
) -> PositionTargetLocalNed:
    """Acceleration-only (3135), or with yaw (2111) / yaw rate (1087); not both.

    Raises:
        ValueError: non-finite input, or both yaw and yaw rate given.
    """
    mask = _yaw_variant(
        (TYPE_MASK_ACCEL, TYPE_MASK_ACCEL_YAW, TYPE_MASK_ACCEL_YAW_RATE), yaw_rad, yaw_rate_rps
    )
    return PositionTargetLocalNed(
        time_boot_ms(t_s),
        mask,
        accel_ned_mps2=_vec3("accel_ned_mps2", accel_ned_mps2),
        yaw_rad=_scalar("yaw_rad", yaw_rad),
        yaw_rate_rps=_scalar("yaw_rate_rps", yaw_rate_rps),
    )


def velocity_setpoint(
    t_s: float,
    vel_ned_mps: Sequence[float],
    *,
    yaw_rad: float | None = None,
    yaw_rate_rps: float | None = None,
) -> PositionTargetLocalNed:
    """Velocity-only (3527), or with yaw (2503) / yaw rate (1479); not both."""
    mask = _yaw_variant(
        (TYPE_MASK_VEL, TYPE_MASK_VEL_YAW, TYPE_MASK_VEL_YAW_RATE), yaw_rad, yaw_rate_rps
    )
    return PositionTargetLocalNed(
        time_boot_ms(t_s),
        mask,
        vel_ned_mps=_vec3("vel_ned_mps", vel_ned_mps),
        yaw_rad=_scalar("yaw_rad", yaw_rad),
        yaw_rate_rps=_scalar("yaw_rate_rps", yaw_rate_rps),
    )


def position_setpoint(
    t_s: float, pos_ned_m: Sequence[float], *, yaw_rad: float | None = None
) -> PositionTargetLocalNed:
    """Position-only (3576), or with yaw (2552)."""
    mask = TYPE_MASK_POS if yaw_rad is None else TYPE_MASK_POS_YAW
    return PositionTargetLocalNed(
        time_boot_ms(t_s),
        mask,
        pos_ned_m=_vec3("pos_ned_m", pos_ned_m),
        yaw_rad=_scalar("yaw_rad", yaw_rad),
    )
