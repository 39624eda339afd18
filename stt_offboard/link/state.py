"""Latest-value telemetry snapshot and obstacle table, updated from session events (pure).

The runtime reads ``TelemetryTracker.state`` once per control tick. Every field carries the
session time (``t_s`` of the event) at which it was last updated; staleness is always computed
against a ``now_s`` the caller passes in, never a clock read here. ``None`` means "never
received", which is stale by definition.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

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
    ObstacleBlock,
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
# A LOCAL_POSITION_NED whose own time_boot_ms is not newer than the last one taken is a
# duplicate, reordered or replayed datagram: taking it would put an older pose under a fresh
# receive stamp. Dropped (``TelemetryTracker.out_of_order``), unless the stamp went back by more
# than this: then PX4 rebooted (its clock restarts near 0) and the new time base is taken.
REBOOT_BACKSTEP_MS = 1000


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
    # newest frame of any kind from the autopilot (link health: a 1 Hz HEARTBEAT alone makes a
    # 1.5 s threshold fire on two lost beats, ~4 % per beat at 20 % packet loss)
    rx_t_s: float | None = None
    armed: bool = False
    mode: Px4Mode | None = None
    system_status: int = 0
    landed_state: LandedState | int = LandedState.UNDEFINED
    landed_state_t_s: float | None = None
    pos_ned_m: tuple[float, float, float] | None = None
    vel_ned_mps: tuple[float, float, float] | None = None
    position_t_s: float | None = None  # when LOCAL_POSITION_NED arrived
    position_time_boot_ms: int = 0  # the vehicle's own stamp
    # when the position or velocity last differed (bit for bit) from the sample before: a
    # live EKF never repeats itself exactly, a stuck one does (the pose_frozen trigger)
    position_changed_t_s: float | None = None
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

    @property
    def last_frame_t_s(self) -> float | None:
        """Newest frame from the autopilot: ``rx_t_s``, or the HEARTBEAT / pose stamps of a
        state built without it."""
        stamps = [t for t in (self.rx_t_s, self.heartbeat_t_s, self.position_t_s) if t is not None]
        return max(stamps, default=None)

    def link_fresh(self, now_s: float, max_age_s: float) -> bool:
        """The link is up and some frame from the autopilot arrived within ``max_age_s``."""
        return self.link_up and not is_stale(self.last_frame_t_s, now_s, max_age_s)


# Events that are frames from the autopilot itself (LinkLost / LinkRegained are not).
_VEHICLE_FRAMES = (Heartbeat, LocalPosition, Attitude, ExtendedSysState, SysStatus,
                   EstimatorStatus, EkfReset, Odometry)


class TelemetryTracker:
    """Folds events into a ``TelemetryState``; ``apply`` ignores event types it does not track."""

    def __init__(self) -> None:
        self.state = TelemetryState()
        self.rejected = 0  # implausible position/attitude updates ignored
        self.out_of_order = 0  # LOCAL_POSITION_NED not newer than the last (REBOOT_BACKSTEP_MS)

    def apply(self, ev: Event) -> None:
        """One ``replace`` per event (the state is frozen; ~300 autopilot frames a second)."""
        s = self.state
        # even a rejected sample shows the link is alive
        ch: dict[str, Any] = {"rx_t_s": ev.t_s} if isinstance(ev, _VEHICLE_FRAMES) else {}
        if isinstance(ev, Heartbeat):
            ch.update(link_up=True, heartbeat_t_s=ev.t_s, armed=ev.armed,
                      mode=ev.mode if ev.custom_mode_enabled else None,
                      system_status=ev.system_status)
        elif isinstance(ev, LocalPosition):
            if not _plausible(ev.pos_ned_m, ev.vel_ned_mps):
                self.rejected += 1  # NaN / inf / absurd: dropped, the pose goes stale
            elif (s.position_t_s is not None
                  and 0 <= s.position_time_boot_ms - ev.time_boot_ms <= REBOOT_BACKSTEP_MS):
                self.out_of_order += 1
            else:
                same = ev.pos_ned_m == s.pos_ned_m and ev.vel_ned_mps == s.vel_ned_mps
                ch.update(pos_ned_m=ev.pos_ned_m, vel_ned_mps=ev.vel_ned_mps,
                          position_t_s=ev.t_s, position_time_boot_ms=ev.time_boot_ms,
                          position_changed_t_s=s.position_changed_t_s if same else ev.t_s)
        elif isinstance(ev, Attitude):
            angles = (ev.roll_rad, ev.pitch_rad, ev.yaw_rad)
            if not all(math.isfinite(v) and abs(v) <= 2 * math.pi for v in angles):
                self.rejected += 1
            else:
                ch.update(roll_rad=ev.roll_rad, pitch_rad=ev.pitch_rad, yaw_rad=ev.yaw_rad,
                          attitude_t_s=ev.t_s)
        elif isinstance(ev, ExtendedSysState):
            ch.update(landed_state=ev.landed_state, landed_state_t_s=ev.t_s)
        elif isinstance(ev, SysStatus):
            ch.update(battery_voltage_v=ev.voltage_v, battery_remaining_pct=ev.remaining_pct,
                      battery_t_s=ev.t_s)
        elif isinstance(ev, EstimatorStatus):
            ch.update(estimator_flags=ev.flags, estimator_t_s=ev.t_s)
        elif isinstance(ev, EkfReset):
            ch.update(ekf_reset_count=s.ekf_reset_count + ev.resets, ekf_reset_t_s=ev.t_s)
        elif isinstance(ev, LinkLost):
            ch["link_up"] = False
        elif isinstance(ev, LinkRegained):
            ch["link_up"] = True
        if ch:
            self.state = replace(s, **ch)


# Columns of ObstacleTable's row matrix: receive time, centre (3), velocity (3), radius, rate.
_T, _C, _V, _R, _RR = 0, slice(1, 4), slice(4, 7), 7, 8
_NCOL = 9


class ObstacleTable:
    """Current obstacles by id, from ``ObstacleReport`` events; stale entries expire.

    An OBSTACLE_DISTANCE report replaces every ball of the previous scan (a bin that is free
    now must disappear). ``snapshot`` returns the ``ObstacleSet`` the tube consumes, each ball
    extrapolated from its own receive time to ``now_s`` at constant velocity, sorted by id.

    Storage is one preallocated float64 row per ball (id → row, live rows packed at the front,
    grown by doubling), written in place by ``apply``: the 50 Hz snapshot of 1,000 balls is a
    few vectorised numpy operations instead of rebuilding arrays from Python objects (3.9 ms
    per tick before). Removal moves the last row into the hole. Reports come at ~10 Hz and
    the loop ticks at 50 Hz, so the id-ordered columns are gathered once per change
    (``_cols``) and the ticks in between only extrapolate them.
    """

    __slots__ = ("_cols", "_f", "_ids", "_n", "_order", "_row", "_sources", "_src", "dim")

    def __init__(self, dim: int = 3, capacity: int = 64) -> None:
        self.dim = dim
        cap = max(1, int(capacity))
        self._f = np.zeros((cap, _NCOL), dtype=np.float64)
        self._ids = np.zeros(cap, dtype=np.int64)
        self._src = np.zeros(cap, dtype=np.int16)  # index into _sources
        self._row: dict[int, int] = {}
        self._n = 0
        self._order: np.ndarray | None = None  # argsort of ids[:n]; None after add/remove
        # the live rows in id order, as separate contiguous columns (receive time, ids,
        # centres, velocities, radii, radius rates); None after any change to the rows
        self._cols: tuple[np.ndarray, ...] | None = None
        self._sources: dict[str, int] = {}

    def _source_code(self, source: str) -> int:
        code = self._sources.get(source)
        if code is None:
            code = self._sources[source] = len(self._sources)
        return code

    def _grow(self) -> None:
        cap = 2 * self._f.shape[0]
        f = np.zeros((cap, _NCOL), dtype=np.float64)
        ids = np.zeros(cap, dtype=np.int64)
        src = np.zeros(cap, dtype=np.int16)
        n = self._n
        f[:n], ids[:n], src[:n] = self._f[:n], self._ids[:n], self._src[:n]
        self._f, self._ids, self._src = f, ids, src

    def _remove(self, oid: int) -> None:
        row = self._row.pop(oid, None)
        if row is None:
            return
        last = self._n - 1
        if row != last:
            self._f[row] = self._f[last]
            moved = int(self._ids[last])
            self._ids[row] = moved
            self._src[row] = self._src[last]
            self._row[moved] = row
        self._n = last
        self._order = None
        self._cols = None

    def _keep(self, keep: np.ndarray) -> None:
        """Compact to the rows where ``keep`` (over the live rows) is true."""
        n = self._n
        k = int(np.count_nonzero(keep))
        if k == n:
            return
        self._f[:k] = self._f[:n][keep]
        self._ids[:k] = self._ids[:n][keep]
        self._src[:k] = self._src[:n][keep]
        self._n = k
        self._row = dict(zip(self._ids[:k].tolist(), range(k), strict=True))
        self._order = None
        self._cols = None

    def apply(self, report: ObstacleReport) -> None:
        self._cols = None
        code = self._source_code(report.source)
        if report.source == "OBSTACLE_DISTANCE" and self._n:
            self._keep(self._src[: self._n] != code)
        for oid in report.removed_ids:
            self._remove(oid)
        balls = report.balls
        t = report.t_s
        if not isinstance(balls, ObstacleBlock):  # a few balls (one per message, a scan)
            for b in balls:
                row = self._row_of(b.obstacle_id)
                c, v = b.centre_ned_m, b.velocity_ned_mps
                self._f[row] = (t, c[0], c[1], c[2], v[0], v[1], v[2], b.radius_m,
                                b.radius_rate_mps)
                self._src[row] = code
            return
        ids = balls.ids.tolist()
        got = list(map(self._row.get, ids))
        rows = got if None not in got else [  # new ids get the next free rows, in order
            self._row_of(oid) if row is None else row for oid, row in zip(ids, got, strict=True)]
        idx = np.array(rows, dtype=np.intp)
        state = balls.state
        if len(set(rows)) < len(rows):  # an id twice in one report: its later ball stands
            last = {row: j for j, row in enumerate(rows)}
            keep = np.array(sorted(last.values()), dtype=np.intp)
            idx, state = idx[keep], state[keep]
        f = self._f
        f[idx, _T] = t
        f[idx, 1:] = state
        self._src[idx] = code

    def _row_of(self, oid: int) -> int:
        """The row of ``oid``, a new one at the end (grown if full) if it has none yet."""
        row = self._row.get(oid)
        if row is None:
            if self._n == self._f.shape[0]:
                self._grow()
            row = self._row[oid] = self._n
            self._n += 1
            self._ids[row] = oid
            self._order = None
        return row

    def __len__(self) -> int:
        return self._n

    def ages_s(self, now_s: float) -> list[float]:
        """Age of every ball's last report at ``now_s`` (before ``snapshot`` drops the stale)."""
        ages: list[float] = (now_s - self._f[: self._n, _T]).tolist()
        return ages

    def oldest_age_s(self, now_s: float) -> float | None:
        """``max(ages_s(now_s))`` without the list; None when the table is empty."""
        return float(now_s - self._t_min()) if self._n else None

    def _t_min(self) -> float:
        """Oldest receive time of the live rows (n > 0): from the contiguous id-ordered
        column when it is current (the same values, so the same minimum)."""
        cols = self._cols
        t = cols[0] if cols is not None else self._f[: self._n, _T]
        return float(t.min())

    def snapshot(self, now_s: float, max_age_s: float) -> ObstacleSet:
        """Balls no older than ``max_age_s`` at ``now_s`` (older ones are dropped for good)."""
        # any ball stale ⇔ the oldest is (now − t is monotone in t): the mask only then
        if self._n and now_s - self._t_min() > max_age_s:
            self._keep(~((now_s - self._f[: self._n, _T]) > max_age_s))  # is_stale, vectorised
        n, d = self._n, self.dim
        if n == 0:
            return ObstacleSet.empty(d, now_s)
        cols = self._cols
        if cols is None:
            if self._order is None:
                self._order = np.argsort(self._ids[:n], kind="stable")
            # (n, 9) copy in id order: ``take`` is the fancy index's copy at a quarter of its
            # cost; this runs on most ticks in flight (reports arrive in slices between ticks)
            rows = self._f.take(self._order, axis=0)
            # Every row is a ball that passed the link's decode (link/obstacles.py from_*:
            # finite, radius >= 0, position and speed bounded): that is where link obstacles
            # are validated, once; the columns are float64 / int64 C arrays by construction,
            # so the core's types hold without ObstacleSet.validated (reports arrive in
            # slices, so this runs on most ticks: ~30 us at 1,000 balls saved per tick)
            cols = self._cols = (rows[:, _T].copy(), self._ids.take(self._order),
                                 np.ascontiguousarray(rows[:, 1 : 1 + d]),
                                 np.ascontiguousarray(rows[:, 4 : 4 + d]), rows[:, _R].copy(),
                                 rows[:, _RR].copy())
        t, ids, centres, vels, radii, rates = cols
        dt = now_s - t
        # derived from validated columns (positions, speeds and ages are bounded: finite)
        return ObstacleSet(
            t_s=now_s,
            ids=ids,
            centres_m=centres + dt[:, None] * vels,
            velocities_mps=vels,
            radii_m=np.maximum(radii + dt * rates, 0.0),
            radius_rates_mps=rates,
        )
