"""PX4-like position and velocity loops producing gravity-excluded NED acceleration (pure).

Structure of mc_pos_control/PositionControl/PositionControl.cpp reduced to a point mass:
position P → velocity setpoint (feed-forward added, clipped to MPC_XY_VEL_MAX /
MPC_Z_VEL_MAX_UP / _DN) → velocity PI → acceleration, plus the acceleration feed-forward. A NaN
component of a setpoint means "not controlled" exactly as in PX4's trajectory_setpoint. The
velocity integrator is what lets PX4's own modes (Hold, Land, Takeoff, offboard velocity or
position) cancel a wrong hover-thrust estimate; acceleration-only offboard has no loop at all,
so the same bias shows up as drift (PX4 issue #26693).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stt_offboard.core.types import FloatArray


@dataclass(frozen=True, slots=True)
class LoopGains:
    xy_p: float = 0.95  # MPC_XY_P
    z_p: float = 1.0  # MPC_Z_P
    xy_vel_p: float = 1.8  # MPC_XY_VEL_P_ACC
    z_vel_p: float = 4.0  # MPC_Z_VEL_P_ACC
    xy_vel_i: float = 0.4  # MPC_XY_VEL_I_ACC
    z_vel_i: float = 2.0  # MPC_Z_VEL_I_ACC
    xy_vel_max_mps: float = 12.0  # MPC_XY_VEL_MAX
    z_vel_max_up_mps: float = 3.0  # MPC_Z_VEL_MAX_UP
    z_vel_max_dn_mps: float = 1.5  # MPC_Z_VEL_MAX_DN
    integrator_limit_mps2: float = 3.0


class PositionVelocityLoop:
    """Stateful (integrator) PX4-style controller; :meth:`reset` on every mode change."""

    def __init__(self, gains: LoopGains) -> None:
        self.gains = gains
        self._integ = np.zeros(3)

    def reset(self) -> None:
        self._integ = np.zeros(3)

    def update(
        self,
        position_ned_m: FloatArray,
        velocity_ned_mps: FloatArray,
        position_sp_ned_m: FloatArray,
        velocity_sp_ned_mps: FloatArray,
        accel_ff_ned_mps2: FloatArray,
        dt_s: float,
    ) -> FloatArray:
        """Acceleration command (finite); components without any setpoint get 0 acceleration."""
        g = self.gains
        kp = np.array([g.xy_p, g.xy_p, g.z_p])
        kv = np.array([g.xy_vel_p, g.xy_vel_p, g.z_vel_p])
        ki = np.array([g.xy_vel_i, g.xy_vel_i, g.z_vel_i])
        pos_sp = np.asarray(position_sp_ned_m, dtype=np.float64)
        vel_ff = np.asarray(velocity_sp_ned_mps, dtype=np.float64)
        acc_ff = np.asarray(accel_ff_ned_mps2, dtype=np.float64)
        vel_sp = np.where(np.isfinite(vel_ff), vel_ff, 0.0)
        has_pos = np.isfinite(pos_sp)
        vel_sp = np.where(has_pos, vel_sp + kp * (np.where(has_pos, pos_sp, 0.0) - position_ned_m),
                          vel_sp)
        vel_ctrl = has_pos | np.isfinite(vel_ff)
        # PX4 limits the horizontal norm and the vertical up/down separately
        nxy = math.hypot(vel_sp[0], vel_sp[1])
        if nxy > g.xy_vel_max_mps:
            vel_sp[:2] *= g.xy_vel_max_mps / nxy
        vel_sp[2] = min(max(vel_sp[2], -g.z_vel_max_up_mps), g.z_vel_max_dn_mps)
        err = vel_sp - velocity_ned_mps
        self._integ = np.where(
            vel_ctrl,
            np.clip(self._integ + ki * err * dt_s, -g.integrator_limit_mps2,
                    g.integrator_limit_mps2),
            0.0,
        )
        acc = np.where(vel_ctrl, kv * err + self._integ, 0.0)
        acc = acc + np.where(np.isfinite(acc_ff), acc_ff, 0.0)
        return np.asarray(acc, dtype=np.float64)


def tilt_attitude(accel_ned_mps2: FloatArray, yaw_rad: float) -> tuple[float, float, FloatArray]:
    """(roll, pitch, body→NED DCM) of a multicopter producing ``accel_ned_mps2`` (g excluded).

    The thrust axis points along −(a − g e_z); PX4's bodyzToAttitude with the given yaw.
    """
    thrust = np.array([accel_ned_mps2[0], accel_ned_mps2[1], accel_ned_mps2[2] - 9.80665])
    n = float(np.linalg.norm(thrust))
    body_z = np.array([0.0, 0.0, 1.0]) if n < 1e-6 else -thrust / n
    if body_z[2] < 1e-3:  # upside down or sideways: clamp to horizon for the telemetry
        body_z = np.array([0.0, 0.0, 1.0])
    y_c = np.array([-math.sin(yaw_rad), math.cos(yaw_rad), 0.0])
    body_x = np.cross(y_c, body_z)
    body_x /= np.linalg.norm(body_x)
    body_y = np.cross(body_z, body_x)
    dcm = np.column_stack([body_x, body_y, body_z])
    pitch = -math.asin(max(-1.0, min(1.0, dcm[2, 0])))
    roll = math.atan2(dcm[2, 1], dcm[2, 2])
    return roll, pitch, dcm


def dcm_to_quaternion(dcm: FloatArray) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a rotation matrix (Shepperd's method, robust near 180°)."""
    m = dcm
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        return (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    if m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2.0
        return ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    if m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2.0
        return ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2.0
    return ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
