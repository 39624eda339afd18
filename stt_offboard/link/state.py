"""Latest-value telemetry snapshot and obstacle table, updated from session events (pure).

The runtime reads ``TelemetryTracker.state`` once per control tick. Every field carries the
session time (``t_s`` of the event) at which it was last updated; staleness is always computed
against a ``now_s`` the caller passes in, never a clock read here. ``None`` means "never
received", which is stale by definition.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from stt_offboard.core.types import ObstacleSet
from stt_offboard.link.events import (
    Attitude,
    EkfReset,
    EstimatorFlags,
    EstimatorStatus,
    Event,
    ExtendedSysState,
    Heartbeat,
    LandedState,
    LinkLost,
    LinkRegained,
    LocalPosition,
    ObstacleBall,
    ObstacleReport,
    Odometry,
    SysStatus,
)
from stt_offboard.link.px4_modes import Px4Mode

__all__ = ["ObstacleTable", "TelemetryState", "TelemetryTracker", "is_stale"]

_NO_FLAGS = EstimatorFlags(0)


# Plausibility bounds on vehicle telemetry: a finite float32 can still be 3e38, which is no
# position. Updates outside them are ignored (``TelemetryTracker.rejected``), leaving the last
# good value to go stale.
MAX_ABS_POSITION_M = 1e5
MAX_SPEED_MPS = 500.0


def _plausible(pos: tuple[float, ...], vel: tuple[float, ...]) -> bool:
    return all(math.isfinite(v) and abs(v) <= MAX_ABS_POSITION_M for v in pos) and all(
        math.isfinite(v) and abs(v) <= MAX_SPEED_MPS for v in vel
    )


def is_stale(stamp_s: float | None, now_s: float, max_age_s: float) -> bool:
    """True when never received, or older than ``max_age_s`` (an age of exactly max is fresh)."""
    return stamp_s is None or now_s - stamp_s > max_age_s


@dataclass(frozen=True, slots=True)
class TelemetryState:
    link_up: bool = False
    heartbeat_t_s: float | None = None
    armed: bool = False
    mode: Px4Mode | None = None
    system_status: int = 0
    landed_state: LandedState | int = LandedState.UNDEFINED
    landed_state_t_s: float | None = None
    pos_ned_m: tuple[float, float, float] | None = None
    vel_ned_mps: tuple[float, float, float] | None = None
    position_t_s: float | None = None  # when LOCAL_POSITION_NED arrived
    position_time_boot_ms: int = 0  # the vehicle's own stamp
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float | None = None
    attitude_t_s: float | None = None
    battery_voltage_v: float | None = None
    battery_remaining_pct: int | None = None
    battery_t_s: float | None = None
    estimator_flags: EstimatorFlags = _NO_FLAGS
    estimator_t_s: float | None = None
    ekf_reset_count: int = 0  # resets seen this session (ODOMETRY.reset_counter steps)
    ekf_reset_t_s: float | None = None

    def position_fresh(self, now_s: float, max_age_s: float) -> bool:
        return self.pos_ned_m is not None and not is_stale(self.position_t_s, now_s, max_age_s)

    def attitude_fresh(self, now_s: float, max_age_s: float) -> bool:
        return self.yaw_rad is not None and not is_stale(self.attitude_t_s, now_s, max_age_s)

    def heartbeat_fresh(self, now_s: float, max_age_s: float) -> bool:
        return self.link_up and not is_stale(self.heartbeat_t_s, now_s, max_age_s)


class TelemetryTracker:
    """Folds events into a ``TelemetryState``; ``apply`` ignores event types it does not track."""

    def __init__(self) -> None:
        self.state = TelemetryState()
        self.rejected = 0  # implausible position/attitude updates ignored

    def apply(self, ev: Event) -> None:
        s = self.state
        if isinstance(ev, Heartbeat):
            s = replace(
                s,
                link_up=True,
                heartbeat_t_s=ev.t_s,
                armed=ev.armed,
                mode=ev.mode if ev.custom_mode_enabled else None,
                system_status=ev.system_status,
            )
        elif isinstance(ev, LocalPosition):
            if not _plausible(ev.pos_ned_m, ev.vel_ned_mps):
                self.rejected += 1
            else:
                s = replace(
                    s,
                    pos_ned_m=ev.pos_ned_m,
                    vel_ned_mps=ev.vel_ned_mps,
                    position_t_s=ev.t_s,
                    position_time_boot_ms=ev.time_boot_ms,
                )
        elif isinstance(ev, Attitude):
            angles = (ev.roll_rad, ev.pitch_rad, ev.yaw_rad)
            if not all(math.isfinite(v) and abs(v) <= 2 * math.pi for v in angles):
                self.rejected += 1
            else:
                s = replace(
                    s,
                    roll_rad=ev.roll_rad,
                    pitch_rad=ev.pitch_rad,
                    yaw_rad=ev.yaw_rad,
                    attitude_t_s=ev.t_s,
                )
        elif isinstance(ev, ExtendedSysState):
            s = replace(s, landed_state=ev.landed_state, landed_state_t_s=ev.t_s)
        elif isinstance(ev, SysStatus):
            s = replace(
                s,
                battery_voltage_v=ev.voltage_v,
                battery_remaining_pct=ev.remaining_pct,
                battery_t_s=ev.t_s,
            )
        elif isinstance(ev, EstimatorStatus):
            s = replace(s, estimator_flags=ev.flags, estimator_t_s=ev.t_s)
        elif isinstance(ev, EkfReset):
            s = replace(s, ekf_reset_count=s.ekf_reset_count + ev.resets, ekf_reset_t_s=ev.t_s)
        elif isinstance(ev, LinkLost):
            s = replace(s, link_up=False)
        elif isinstance(ev, LinkRegained):
            s = replace(s, link_up=True)
        elif isinstance(ev, Odometry):
            return
        self.state = s


@dataclass(slots=True)
class _Entry:
    ball: ObstacleBall
    t_s: float
    source: str


@dataclass(slots=True)
class ObstacleTable:
    """Current obstacles by id, from ``ObstacleReport`` events; stale entries expire.

    An OBSTACLE_DISTANCE report replaces every ball of the previous scan (a bin that is free
    now must disappear). ``snapshot`` returns the ``ObstacleSet`` the tube consumes, each ball
    extrapolated from its own receive time to ``now_s`` at constant velocity.
    """

    dim: int = 3
    _entries: dict[int, _Entry] = field(default_factory=dict)

    def apply(self, report: ObstacleReport) -> None:
        if report.source == "OBSTACLE_DISTANCE":
            for k in [k for k, e in self._entries.items() if e.source == report.source]:
                del self._entries[k]
        for oid in report.removed_ids:
            self._entries.pop(oid, None)
        for b in report.balls:
            self._entries[b.obstacle_id] = _Entry(b, report.t_s, report.source)

    def __len__(self) -> int:
        return len(self._entries)

    def ages_s(self, now_s: float) -> list[float]:
        """Age of every ball's last report at ``now_s`` (before ``snapshot`` drops the stale)."""
        return [now_s - e.t_s for e in self._entries.values()]

    def snapshot(self, now_s: float, max_age_s: float) -> ObstacleSet:
        """Balls no older than ``max_age_s`` at ``now_s`` (older ones are dropped for good)."""
        for k in [k for k, e in self._entries.items() if is_stale(e.t_s, now_s, max_age_s)]:
            del self._entries[k]
        entries = sorted(self._entries.values(), key=lambda e: e.ball.obstacle_id)
        n, d = len(entries), self.dim
        if n == 0:
            return ObstacleSet.empty(d, now_s)
        dt = np.array([now_s - e.t_s for e in entries])
        centres = np.array([e.ball.centre_ned_m[:d] for e in entries], dtype=np.float64)
        vels = np.array([e.ball.velocity_ned_mps[:d] for e in entries], dtype=np.float64)
        radii = np.array([e.ball.radius_m for e in entries], dtype=np.float64)
        rates = np.array([e.ball.radius_rate_mps for e in entries], dtype=np.float64)
        return ObstacleSet(
            t_s=now_s,
            ids=np.array([e.ball.obstacle_id for e in entries], dtype=np.int64),
            centres_m=centres + dt[:, None] * vels,
            velocities_mps=vels,
            radii_m=np.maximum(radii + dt * rates, 0.0),
            radius_rates_mps=rates,
        )
