"""MavlinkSession: the sans-IO MAVLink conversation with one PX4 vehicle (h11-style).

Theory of operation
-------------------
Bytes go in with ``receive_data(data, now_s)``; typed events (``events.py``) come out of
``next_event()`` / ``events()``. Bytes to put on the wire come out of ``tick(now_s)`` (our
HEARTBEAT, command retries, everything queued) and, for replies that must not wait for the next
tick (TIMESYNC), ``data_to_send()``. Nothing here reads a clock or touches a socket: ``now_s``
is the caller's monotonic time in seconds, so tests run in lock-step simulated time.

Rules:

1. Vehicle discovery: the first HEARTBEAT from an autopilot — autopilot ≠ MAV_AUTOPILOT_INVALID
   and a vehicle type (not GCS, onboard controller, camera, gimbal, …, nor MAV_TYPE_GENERIC) —
   fixes (target_system, target_component), unless the config pins them. There is no
   re-targeting: a second autopilot is ignored (counted in ``stats.rx_ignored``).
2. Telemetry and command replies are accepted only from the target (sysid, compid); COMMAND_ACK
   whose target fields name someone else is dropped. Frames carrying our own ids are echoes and
   dropped. Obstacle messages may come from any other component (perception runs elsewhere)
   unless ``SessionConfig.obstacle_sources`` lists the allowed ones.
3. Link liveness: ``LinkLost`` when no target HEARTBEAT for ``link_timeout_s`` (checked in
   ``tick``), ``LinkRegained`` on the next one.
4. Every decoded message updates ``state`` (``TelemetryTracker``) before its event is queued,
   so state and events never disagree.
5. We misuse it → ``LocalProtocolError`` (e.g. a command before a vehicle is known); the
   vehicle or link misbehaves → counted ``BadData`` / stats, never an exception.
"""

from __future__ import annotations

import collections
import itertools
import math
import operator
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from stt_offboard.link import commands as cmd
from stt_offboard.link import obstacles as obs
from stt_offboard.link.codec import FastBatch, FastFrame, MavlinkCodec, Message
from stt_offboard.link.events import (
    Attitude,
    BadData,
    CommandAckEvent,
    CommandResult,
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
    MavResult,
    ObstacleBall,
    ObstacleBlock,
    ObstacleReport,
    Odometry,
    ParamResult,
    ParamValue,
    StatusText,
    SysStatus,
    Timesync,
    VehicleDiscovered,
)
from stt_offboard.link.px4_modes import (
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    Px4Mode,
)
from stt_offboard.link.setpoints import PositionTargetLocalNed
from stt_offboard.link.signing import SigningConfig
from stt_offboard.link.state import TelemetryState, TelemetryTracker

__all__ = ["LocalProtocolError", "MavlinkSession", "SessionConfig", "SessionStats"]

MAV_AUTOPILOT_INVALID = 8
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_STATE_ACTIVE = 4
MAV_COMP_ID_ONBOARD_COMPUTER = 191
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
# Obstacle ids are per source: the first source to use an id keeps it, the same id from another
# source becomes OBSTACLE_ALIAS_BASE + n (STT ids are uint16, OBSTACLE_DISTANCE_3D's 100000 +
# uint16, OBSTACLE_DISTANCE's 200000 + bin), at most OBSTACLE_ALIAS_MAX of them (then rejected).
OBSTACLE_ALIAS_BASE = 300_000
OBSTACLE_ALIAS_MAX = 10_000
_NON_VEHICLE_TYPES = (
    "GENERIC",
    "GCS",
    "ONBOARD_CONTROLLER",
    "GIMBAL",
    "ADSB",
    "CAMERA",
    "CHARGING_STATION",
    "FLARM",
    "SERVO",
    "ODID",
    "BATTERY",
    "PARACHUTE",
    "LOG",
    "OSD",
    "IMU",
    "GPS",
    "WINCH",
    "ANTENNA_TRACKER",
    "GRIPPER",
    "ILLUMINATOR",
)


# STT_OBSTACLE fields in the order the fast path unpacks them (``_dispatch_fast``).
_STT_FIELDS = ("time_usec", "x", "y", "z", "vx", "vy", "vz", "radius", "radius_rate",
               "position_std", "obstacle_id", "frame", "action")


class LocalProtocolError(RuntimeError):
    """The caller misused the session (not a vehicle or link fault)."""


@dataclass(frozen=True, slots=True)
class SessionConfig:
    """Our identity and the session's timing. Defaults suit a companion on PX4's onboard link.

    ``src_system`` 1 / ``src_component`` 191 (MAV_COMP_ID_ONBOARD_COMPUTER): a companion
    shares its vehicle's system id; PX4 only ignores commands carrying its *own* (1, 1).
    """

    src_system: int = 1
    src_component: int = MAV_COMP_ID_ONBOARD_COMPUTER
    target_system: int | None = None  # pin the vehicle; None: discover (rule 1)
    target_component: int | None = None
    heartbeat_period_s: float = 1.0
    link_timeout_s: float = 3.0  # as MAVSDK: three missed 1 Hz heartbeats
    commands: cmd.CommandConfig = field(default_factory=cmd.CommandConfig)
    obstacles: obs.ObstacleConfig = field(default_factory=obs.ObstacleConfig)
    obstacle_sources: frozenset[tuple[int, int]] | None = None
    answer_timesync: bool = True
    max_queued_events: int = 10_000  # overflow drops the oldest (counted)
    signing: SigningConfig | None = None
    # Datagrams: drop frames of ids without a handler on the header, before decode
    # (``codec.counters.rx_filtered``; docs/link.md "Pre-filter"). False: decode everything.
    prefilter: bool = True

    def __post_init__(self) -> None:
        for name in ("heartbeat_period_s", "link_timeout_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"SessionConfig.{name} must be finite and > 0, got {v!r}")
        if self.max_queued_events < 1:
            raise ValueError(
                f"SessionConfig.max_queued_events must be >= 1, got {self.max_queued_events}"
            )


@dataclass(slots=True)
class SessionStats:
    rx_ignored: int = 0  # valid frames not from the target (or not for us)
    rx_echo: int = 0  # frames carrying our own ids
    rx_unhandled: int = 0  # valid frames from the target of an id we have no handler for
    obstacle_ids_remapped: int = 0  # (source, id) pairs moved off an id another source owns
    obstacles_rejected: int = 0
    last_obstacle_reject: str = ""
    events_dropped: int = 0
    timesync_answered: int = 0
    link_losses: int = 0


def _f(v: Any) -> float:
    return float(v)


def _rotate_body_to_ned(
    q_wxyz: tuple[float, float, float, float], v: tuple[float, float, float]
) -> tuple[float, float, float] | None:
    """v_ned = R(q) v_body for PX4's body-FRD → NED attitude quaternion; None if q is unusable."""
    w, x, y, z = q_wxyz
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (math.isfinite(n) and n > 1e-6):
        return None
    w, x, y, z = w / n, x / n, y / n, z / n
    a, b, c = v
    return (
        (1 - 2 * (y * y + z * z)) * a + 2 * (x * y - w * z) * b + 2 * (x * z + w * y) * c,
        2 * (x * y + w * z) * a + (1 - 2 * (x * x + z * z)) * b + 2 * (y * z - w * x) * c,
        2 * (x * z - w * y) * a + 2 * (y * z + w * x) * b + (1 - 2 * (x * x + y * y)) * c,
    )


def _check_time(now_s: float) -> None:
    if not math.isfinite(now_s):
        raise LocalProtocolError(f"session time now_s must be finite, got {now_s!r}")


def _text(v: Any) -> str:
    if isinstance(v, bytes | bytearray):
        return bytes(v).split(b"\0", 1)[0].decode("utf-8", "replace")
    return str(v).split("\0", 1)[0]


class MavlinkSession:
    """One companion ↔ PX4 MAVLink session (see the module docstring for the rules)."""

    def __init__(self, config: SessionConfig | None = None) -> None:
        self.config = cfg = config or SessionConfig()
        self.codec = MavlinkCodec(cfg.src_system, cfg.src_component, signing=cfg.signing)
        self.mav = self.codec.mav
        self.stats = SessionStats()
        # One id space: a CommandResult and a ParamResult never carry the same op_id.
        op_ids = itertools.count(1)
        self.commands = cmd.CommandManager(cfg.commands, op_ids)
        self.params = cmd.ParamManager(cfg.commands, op_ids)
        self._tracker = TelemetryTracker()
        self._events: collections.deque[Event] = collections.deque()
        self._outbox = bytearray()
        self.target_system: int | None = cfg.target_system
        self.target_component: int | None = cfg.target_component
        self.vehicle_known = False
        self._last_hb_t_s: float | None = None
        self._last_rx_t_s: float | None = None  # newest frame of any kind from the target
        self._link_up = False
        self._next_hb_t_s: float | None = None
        self._odom_reset_counter: int | None = None
        d = self.codec.dialect
        self._non_vehicle = {
            getattr(d, f"MAV_TYPE_{n}") for n in _NON_VEHICLE_TYPES if hasattr(d, f"MAV_TYPE_{n}")
        }
        self._handlers = {
            "HEARTBEAT": self._on_heartbeat,
            "LOCAL_POSITION_NED": self._on_local_position,
            "ODOMETRY": self._on_odometry,
            "ATTITUDE": self._on_attitude,
            "EXTENDED_SYS_STATE": self._on_extended_sys_state,
            "SYS_STATUS": self._on_sys_status,
            "ESTIMATOR_STATUS": self._on_estimator_status,
            "STATUSTEXT": self._on_statustext,
            "TIMESYNC": self._on_timesync,
            "COMMAND_ACK": self._on_command_ack,
            "PARAM_VALUE": self._on_param_value,
        }
        self._obstacle_handlers = {
            "STT_OBSTACLE": self._on_stt_obstacle,
            "OBSTACLE_DISTANCE_3D": self._on_obstacle_distance_3d,
            "OBSTACLE_DISTANCE": self._on_obstacle_distance,
        }
        # Consecutive fast-path STT_OBSTACLE updates of one receive call, emitted as one
        # ObstacleReport before the next other event (so the event order is kept).
        self._pending: list[ObstacleBall | ObstacleBlock] = []
        self._obstacle_owner: dict[int, int] = {}  # obstacle id -> first source (sys << 8 | comp)
        self._obstacle_alias: dict[tuple[int, int, int], int] = {}  # (sys, comp, id) -> id
        self._pending_t_s = 0.0
        self._pending_sender_us = 0
        self._stt_id: int | None = getattr(d, "MAVLINK_MSG_ID_STT_OBSTACLE", None)
        self._stt_ix: tuple[int, ...] = ()
        if cfg.prefilter:
            self.codec.wanted_msg_ids = frozenset(
                getattr(d, f"MAVLINK_MSG_ID_{name}")
                for name in (*self._handlers, *self._obstacle_handlers)
                if hasattr(d, f"MAVLINK_MSG_ID_{name}")
            )
            if self._stt_id is not None and cfg.signing is None:
                self.codec.fast_msg_ids = frozenset({self._stt_id})
                names = d.mavlink_map[self._stt_id].fieldnames
                self._stt_ix = tuple(names.index(n) for n in _STT_FIELDS)
                self._stt_pick = operator.itemgetter(*self._stt_ix)
        self._allowed_codes = None if cfg.obstacle_sources is None else np.array(
            sorted(s << 8 | c for s, c in cfg.obstacle_sources), np.int64)
        self._stt_batch_pick: Any = None  # FastBatch row (wire order) -> _STT_FIELDS order

    # ================================================================ h11-style surface
    @property
    def state(self) -> TelemetryState:
        """Latest-value telemetry snapshot (updated before each event is queued)."""
        return self._tracker.state

    @property
    def tracker(self) -> TelemetryTracker:
        """The telemetry tracker (its ``rejected`` / ``out_of_order`` drop counters)."""
        return self._tracker

    def receive_data(self, data: bytes, now_s: float, *, datagram: bool = False) -> None:
        """Feed bytes received at ``now_s``. ``datagram=True`` for UDP (no carry-over)."""
        _check_time(now_s)
        self._receive(data, now_s, datagram)
        self._flush_obstacles()

    def receive_datagrams(self, datagrams: Iterable[bytes], now_s: float) -> None:
        """Feed several whole datagrams received by ``now_s``, in order (what a receive task
        drained in one wake-up): ``receive_data(d, now_s, datagram=True)`` for each, except that
        consecutive STT_OBSTACLE updates across them become one ``ObstacleReport`` (whose
        balls are an ``ObstacleBlock`` where the codec decoded a run of them at once)."""
        _check_time(now_s)
        if not isinstance(datagrams, Sequence):
            datagrams = list(datagrams)
        if len(datagrams) < self.codec.batch_min_datagrams:
            for data in datagrams:
                self._receive(data, now_s, True)
        else:
            self._dispatch_items(self.codec.receive_datagrams(datagrams), now_s)
        self._flush_obstacles()

    def _receive(self, data: bytes, now_s: float, datagram: bool) -> None:
        self._dispatch_items(
            self.codec.receive_datagram(data) if datagram else self.codec.receive(data), now_s)

    def _dispatch_items(self, items: Iterable[Any], now_s: float) -> None:
        for item in items:
            if isinstance(item, FastBatch):
                self._dispatch_fast_batch(item, now_s)
            elif isinstance(item, FastFrame):
                self._dispatch_fast(item, now_s)
            elif isinstance(item, BadData):
                self._emit(BadData(item.kind, item.reason, item.data, now_s))
            else:
                self._dispatch(item, now_s)

    def next_event(self) -> Event | None:
        """The oldest queued event, or None when there is none (h11's NEED_DATA)."""
        return self._events.popleft() if self._events else None

    def events(self) -> Iterator[Event]:
        """Drain the queue."""
        while self._events:
            yield self._events.popleft()

    def data_to_send(self) -> bytes:
        """Bytes queued since the last call (command frames, TIMESYNC replies)."""
        out = bytes(self._outbox)
        self._outbox.clear()
        return out

    def tick(self, now_s: float) -> bytes:
        """Periodic work due at ``now_s``: our HEARTBEAT, link check, retries and timeouts.

        Returns everything to send (including what ``data_to_send`` would have returned).
        """
        _check_time(now_s)
        if self._next_hb_t_s is None or now_s >= self._next_hb_t_s:
            self._outbox += self.codec.encode(
                self.mav.heartbeat_encode(
                    MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE
                )
            )
            period = self.config.heartbeat_period_s
            nxt = (now_s if self._next_hb_t_s is None else self._next_hb_t_s) + period
            self._next_hb_t_s = nxt if nxt > now_s else now_s + period  # no burst after a stall
        if (
            self._link_up
            and self._last_rx_t_s is not None
            and now_s - self._last_rx_t_s > self.config.link_timeout_s
        ):
            self._link_up = False
            self.stats.link_losses += 1
            self._emit(LinkLost(now_s, self._last_rx_t_s, self.config.link_timeout_s))
        sends, done = self.commands.poll(now_s)
        self._write_commands(sends)
        for r in done:
            self._emit(r)
        psends, pdone = self.params.poll(now_s)
        self._write_params(psends)
        for pr in pdone:
            self._emit(pr)
        return self.data_to_send()

    @property
    def link_up(self) -> bool:
        return self._link_up

    # ================================================================ commands
    def command_long(self, request: cmd.CommandRequest, now_s: float) -> int:
        """Start a command operation; returns its op id (``CommandResult.op_id``)."""
        self._require_vehicle("send a command")
        op = self.commands.submit(request, now_s)
        self._write_commands(self.commands.take_sends())
        return op

    def arm(self, now_s: float, *, force: bool = False) -> int:
        return self.command_long(cmd.arm_request(force), now_s)

    def disarm(self, now_s: float, *, force: bool = False) -> int:
        return self.command_long(cmd.disarm_request(force), now_s)

    def set_mode(self, mode: Px4Mode, now_s: float) -> int:
        return self.command_long(cmd.set_mode_request(mode), now_s)

    def takeoff(self, now_s: float, altitude_amsl_m: float | None = None) -> int:
        return self.command_long(cmd.takeoff_request(altitude_amsl_m), now_s)

    def land(self, now_s: float) -> int:
        return self.command_long(cmd.land_request(), now_s)

    def set_message_interval(self, msg_id: int, rate_hz: float, now_s: float) -> int:
        return self.command_long(cmd.set_message_interval_request(msg_id, rate_hz), now_s)

    def request_message(self, msg_id: int, now_s: float) -> int:
        return self.command_long(cmd.request_message_request(msg_id), now_s)

    def param_read(self, name: str, now_s: float) -> int:
        self._require_vehicle("read a parameter")
        op = self.params.read(name, now_s)
        self._write_params(self.params.take_sends())
        return op

    def param_set(
        self, name: str, value: float, now_s: float, param_type: int = cmd.MAV_PARAM_TYPE_REAL32
    ) -> int:
        self._require_vehicle("set a parameter")
        op = self.params.set(name, value, now_s, param_type)
        self._write_params(self.params.take_sends())
        return op

    def encode_setpoint(self, sp: PositionTargetLocalNed) -> bytes:
        """Frame a setpoint for the target vehicle (the caller sends it every control tick)."""
        ts, tc = self._require_vehicle("send a setpoint")
        return bytes(self.codec.encode(sp.to_message(self.mav, ts, tc)))

    def statustext(self, severity: int, text: str) -> bytes:
        """STATUSTEXT for the GCS (MAV_SEVERITY 0-7), cut to the 50 bytes of one chunk."""
        if not 0 <= int(severity) <= 7:
            raise LocalProtocolError(f"STATUSTEXT severity must be 0..7, got {severity!r}")
        raw = text.encode("utf-8", "replace")[:50]
        return bytes(self.codec.encode(self.mav.statustext_encode(int(severity), raw)))

    def named_value_float(self, name: str, value: float, now_s: float) -> bytes:
        """NAMED_VALUE_FLOAT (name ≤ 10 chars), e.g. the tube radius for QGC's inspector."""
        _check_time(now_s)
        key = name.encode("ascii")
        if not 0 < len(key) <= 10:
            raise LocalProtocolError(f"NAMED_VALUE_FLOAT name must be 1-10 ASCII chars: {name!r}")
        v = float(value) if math.isfinite(value) else float("nan")
        ms = int(now_s * 1000.0) & 0xFFFFFFFF
        return bytes(self.codec.encode(self.mav.named_value_float_encode(ms, key, v)))

    def _require_vehicle(self, what: str) -> tuple[int, int]:
        if self.target_system is None or self.target_component is None:
            raise LocalProtocolError(f"cannot {what}: no vehicle discovered yet")
        return self.target_system, self.target_component

    def _write_commands(self, sends: list[cmd.CommandSend]) -> None:
        ts, tc = self._require_vehicle("send a command") if sends else (0, 0)
        for s in sends:
            self._outbox += self.codec.encode(
                self.mav.command_long_encode(ts, tc, s.command, s.confirmation, *s.params)
            )

    def _write_params(self, sends: list[cmd.ParamSend]) -> None:
        ts, tc = self._require_vehicle("send a parameter request") if sends else (0, 0)
        for s in sends:
            if s.set_value is None:
                m = self.mav.param_request_read_encode(ts, tc, s.name, -1)
            else:
                m = self.mav.param_set_encode(ts, tc, s.name, s.set_value, s.param_type)
            self._outbox += self.codec.encode(m)

    # ================================================================ dispatch
    def _emit(self, ev: Event) -> None:
        if self._pending:
            self._flush_obstacles()
        self._tracker.apply(ev)
        if len(self._events) >= self.config.max_queued_events:
            self._events.popleft()
            self.stats.events_dropped += 1
        self._events.append(ev)

    def _dispatch(self, m: Message, now_s: float) -> None:
        src = (int(m.get_srcSystem()), int(m.get_srcComponent()))
        if src == (self.config.src_system, self.config.src_component):
            self.stats.rx_echo += 1
            return
        mtype = m.get_type()
        oh = self._obstacle_handlers.get(mtype)
        if oh is not None:
            allowed = self.config.obstacle_sources
            if allowed is None or src in allowed:
                oh(m, now_s, src)
            else:
                self.stats.rx_ignored += 1
            return
        if not self.vehicle_known and not (mtype == "HEARTBEAT" and self._discover(m, src, now_s)):
            self.stats.rx_ignored += 1
            return
        if src != (self.target_system, self.target_component):
            self.stats.rx_ignored += 1
            return
        self._last_rx_t_s = now_s  # any frame from the target keeps the link up (not only HB)
        h = self._handlers.get(mtype)
        if h is not None:
            h(m, now_s)
        else:
            self.stats.rx_unhandled += 1

    def _discover(self, m: Message, src: tuple[int, int], now_s: float) -> bool:
        if int(m.autopilot) == MAV_AUTOPILOT_INVALID or int(m.type) in self._non_vehicle:
            return False
        if self.target_system is not None and src[0] != self.target_system:
            return False
        if self.target_component is not None and src[1] != self.target_component:
            return False
        self.target_system, self.target_component = src
        self.vehicle_known = True
        self._emit(VehicleDiscovered(now_s, src[0], src[1], int(m.autopilot), int(m.type)))
        return True

    # ---------------------------------------------------------------- telemetry handlers
    def _on_heartbeat(self, m: Message, now_s: float) -> None:
        base = int(m.base_mode)
        custom = int(m.custom_mode)
        hb = Heartbeat(
            t_s=now_s,
            armed=bool(base & MAV_MODE_FLAG_SAFETY_ARMED),
            mode=Px4Mode.from_custom_mode(custom),
            custom_mode_enabled=bool(base & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
            system_status=int(m.system_status),
            base_mode=base,
            custom_mode=custom,
            vehicle_type=int(m.type),
            autopilot=int(m.autopilot),
        )
        was_up, last = self._link_up, self._last_hb_t_s
        self._last_hb_t_s = now_s
        self._link_up = True
        if not was_up and last is not None:
            self._emit(LinkRegained(now_s, now_s - last))
        self._emit(hb)
        for r in self.commands.on_heartbeat(hb, now_s):
            self._emit(r)

    def _on_local_position(self, m: Message, now_s: float) -> None:
        self._emit(
            LocalPosition(
                now_s,
                int(m.time_boot_ms),
                (_f(m.x), _f(m.y), _f(m.z)),
                (_f(m.vx), _f(m.vy), _f(m.vz)),
            )
        )

    def _on_odometry(self, m: Message, now_s: float) -> None:
        q = tuple(_f(v) for v in m.q)
        counter = int(m.reset_counter) & 0xFF
        vel = (_f(m.vx), _f(m.vy), _f(m.vz))
        child = int(m.child_frame_id)
        vel_ned: tuple[float, float, float] | None = None
        if child == MAV_FRAME_LOCAL_NED:
            vel_ned = vel
        elif child == MAV_FRAME_BODY_FRD and int(m.frame_id) == MAV_FRAME_LOCAL_NED:
            vel_ned = _rotate_body_to_ned((q[0], q[1], q[2], q[3]), vel)
        ev = Odometry(
            t_s=now_s,
            time_usec=int(m.time_usec),
            frame_id=int(m.frame_id),
            child_frame_id=int(m.child_frame_id),
            pos_m=(_f(m.x), _f(m.y), _f(m.z)),
            q_wxyz=(q[0], q[1], q[2], q[3]),
            vel_mps=vel,
            rates_rps=(_f(m.rollspeed), _f(m.pitchspeed), _f(m.yawspeed)),
            reset_counter=counter,
            estimator_type=int(m.estimator_type),
            quality_pct=int(m.quality),
            vel_ned_mps=vel_ned,
        )
        prev = self._odom_reset_counter
        self._odom_reset_counter = counter
        self._emit(ev)
        if prev is not None and counter != prev:
            self._emit(EkfReset(now_s, counter, prev, (counter - prev) % 256))

    def _on_attitude(self, m: Message, now_s: float) -> None:
        self._emit(
            Attitude(
                now_s,
                int(m.time_boot_ms),
                _f(m.roll),
                _f(m.pitch),
                _f(m.yaw),
                (_f(m.rollspeed), _f(m.pitchspeed), _f(m.yawspeed)),
            )
        )

    def _on_extended_sys_state(self, m: Message, now_s: float) -> None:
        raw = int(m.landed_state)
        try:
            landed: LandedState | int = LandedState(raw)
        except ValueError:
            landed = raw
        self._emit(ExtendedSysState(now_s, landed, int(m.vtol_state)))

    def _on_sys_status(self, m: Message, now_s: float) -> None:
        mv, ca, pct = int(m.voltage_battery), int(m.current_battery), int(m.battery_remaining)
        self._emit(
            SysStatus(
                t_s=now_s,
                voltage_v=None if mv == 0xFFFF else mv / 1000.0,
                current_a=None if ca == -1 else ca / 100.0,
                remaining_pct=None if pct == -1 else pct,
                sensors_present=int(m.onboard_control_sensors_present),
                sensors_enabled=int(m.onboard_control_sensors_enabled),
                sensors_health=int(m.onboard_control_sensors_health),
                load_pct=int(m.load) / 10.0,
            )
        )

    def _on_estimator_status(self, m: Message, now_s: float) -> None:
        self._emit(
            EstimatorStatus(
                now_s,
                EstimatorFlags(int(m.flags) & 0xFFF),
                _f(m.vel_ratio),
                _f(m.pos_horiz_ratio),
                _f(m.pos_vert_ratio),
                _f(m.pos_horiz_accuracy),
                _f(m.pos_vert_accuracy),
            )
        )

    def _on_statustext(self, m: Message, now_s: float) -> None:
        self._emit(StatusText(now_s, int(m.severity), _text(m.text), int(m.id), int(m.chunk_seq)))

    def _on_timesync(self, m: Message, now_s: float) -> None:
        tc1, ts1 = int(m.tc1), int(m.ts1)
        self._emit(Timesync(now_s, tc1, ts1))
        if tc1 == 0 and self.config.answer_timesync:
            # Answer now (not at the next tick): PX4 discards round trips over 10 ms.
            # tc1 must be non-zero or PX4 would take the answer for a request.
            tc1_ns = max(1, int(now_s * 1e9))
            self._outbox += self.codec.encode(self.mav.timesync_encode(tc1_ns, ts1))
            self.stats.timesync_answered += 1

    def _on_command_ack(self, m: Message, now_s: float) -> None:
        tsys, tcomp = int(m.target_system), int(m.target_component)
        if (tsys not in (0, self.config.src_system)) or (
            tcomp not in (0, self.config.src_component)
        ):
            self.stats.rx_ignored += 1  # someone else's command (MAVLink 2 target fields)
            return
        raw = int(m.result)
        try:
            result: MavResult | int = MavResult(raw)
        except ValueError:
            result = raw
        ack = CommandAckEvent(now_s, int(m.command), result, int(m.progress), int(m.result_param2))
        self._emit(ack)
        results: list[CommandResult] = self.commands.on_ack(ack, now_s)
        for r in results:
            self._emit(r)
        self._write_commands(self.commands.take_sends())  # a queued op may have started

    def _on_param_value(self, m: Message, now_s: float) -> None:
        ptype = int(m.param_type)
        pv = ParamValue(
            now_s,
            _text(m.param_id),
            cmd.decode_param_value(_f(m.param_value), ptype),
            ptype,
            int(m.param_index),
            int(m.param_count),
        )
        self._emit(pv)
        done: list[ParamResult] = self.params.on_param_value(pv, now_s)
        for r in done:
            self._emit(r)

    # ---------------------------------------------------------------- obstacles
    def _pose(self) -> obs.VehiclePose | None:
        s = self.state
        if s.pos_ned_m is None or s.yaw_rad is None:
            return None
        return obs.VehiclePose(s.pos_ned_m, s.yaw_rad)

    def _reject_obstacle(self, why: str) -> None:
        self.stats.obstacles_rejected += 1
        self.stats.last_obstacle_reject = why

    def _obstacle_key(self, src: tuple[int, int], oid: int) -> int | None:
        """The table id of source ``src``'s obstacle ``oid`` (None: too many aliases). Two
        perception sources both numbering from 0 must not overwrite each other's balls."""
        code = src[0] << 8 | src[1]
        owner = self._obstacle_owner.setdefault(oid, code)
        if owner == code:
            return oid
        key = (src[0], src[1], oid)
        alias = self._obstacle_alias.get(key)
        if alias is None:
            if len(self._obstacle_alias) >= OBSTACLE_ALIAS_MAX:
                return None
            alias = self._obstacle_alias[key] = OBSTACLE_ALIAS_BASE + len(self._obstacle_alias)
            self.stats.obstacle_ids_remapped += 1
        return alias

    def _keyed(self, src: tuple[int, int], ball: ObstacleBall) -> ObstacleBall | None:
        key = self._obstacle_key(src, ball.obstacle_id)
        if key is None:
            self._reject_obstacle(f"obstacle {ball.obstacle_id} from {src}: too many sources "
                                  "reuse obstacle ids")
            return None
        return ball if key == ball.obstacle_id else replace(ball, obstacle_id=key)

    def _on_stt_obstacle(self, m: Message, now_s: float, src: tuple[int, int]) -> None:
        try:
            ball = obs.from_stt_obstacle(
                int(m.obstacle_id),
                int(m.frame),
                int(m.action),
                (_f(m.x), _f(m.y), _f(m.z)),
                (_f(m.vx), _f(m.vy), _f(m.vz)),
                _f(m.radius),
                _f(m.radius_rate),
                _f(m.position_std),
            )
        except obs.ObstacleRejected as exc:
            return self._reject_obstacle(str(exc))
        keyed = self._keyed(src, ball)
        if keyed is None:
            return None
        ball = keyed
        if int(m.action) == self.codec.dialect.STT_OBSTACLE_ACTION_REMOVE:
            report = ObstacleReport(
                now_s, "STT_OBSTACLE", int(m.time_usec), (), (ball.obstacle_id,)
            )
        else:
            report = ObstacleReport(now_s, "STT_OBSTACLE", int(m.time_usec), (ball,))
        self._emit(report)

    def _dispatch_fast(self, f: FastFrame, now_s: float) -> None:
        """``_dispatch`` + ``_on_stt_obstacle`` for a fast-path STT_OBSTACLE (the only fast id),
        same rules and checks; an update joins the pending batch instead of its own report."""
        self._stt_one((f.src_system, f.src_component), now_s, *self._stt_pick(f.values))

    def _stt_one(self, src: tuple[int, int], now_s: float, t_us: int, x: float, y: float,
                 z: float, vx: float, vy: float, vz: float, r: float, rr: float, std: float,
                 oid: int, frame: int, action: int) -> None:
        if src == (self.config.src_system, self.config.src_component):
            self.stats.rx_echo += 1
            return
        allowed = self.config.obstacle_sources
        if allowed is not None and src not in allowed:
            self.stats.rx_ignored += 1
            return
        try:
            ball = obs.from_stt_obstacle(oid, frame, action, (x, y, z), (vx, vy, vz), r, rr, std)
        except obs.ObstacleRejected as exc:
            return self._reject_obstacle(str(exc))
        keyed = self._keyed(src, ball)
        if keyed is None:
            return None
        ball = keyed
        if action == self.codec.dialect.STT_OBSTACLE_ACTION_REMOVE:
            self._emit(ObstacleReport(now_s, "STT_OBSTACLE", t_us, (), (ball.obstacle_id,)))
            return
        self._pend(ball, now_s, t_us)

    def _pend(self, balls: ObstacleBall | ObstacleBlock, now_s: float, t_us: int) -> None:
        if self._pending and self._pending_t_s != now_s:
            self._flush_obstacles()
        self._pending.append(balls)
        self._pending_t_s = now_s
        self._pending_sender_us = t_us

    def _dispatch_fast_batch(self, fb: FastBatch, now_s: float) -> None:
        """``_dispatch_fast`` of each frame of a FastBatch, in order: each run of updates that
        pass every check (not our echo, an allowed source, accepted by
        ``obs.stt_obstacle_columns``, an id its source already owns) joins the pending report
        as one ``ObstacleBlock``; any other frame goes through ``_stt_one`` (which counts,
        names the rejection, claims or aliases the id, or reports the REMOVE)."""
        code = fb.src_system.astype(np.int64) << 8 | fb.src_component
        plain, block = obs.stt_obstacle_columns(fb.payload, fb.dtype)
        plain &= code != (self.config.src_system << 8 | self.config.src_component)
        if self._allowed_codes is not None:
            plain &= np.isin(code, self._allowed_codes)
        k = len(block)
        owner = self._obstacle_owner.get
        plain &= np.fromiter(map(operator.eq, map(owner, block.ids.tolist()), code.tolist()),
                             np.bool_, k)
        t_us = fb.fields["time_usec"]
        if bool(plain.all()):
            self._pend(block, now_s, int(t_us[-1]))
            return
        if self._stt_batch_pick is None:
            names = fb.dtype.names
            assert names is not None  # a structured dtype
            self._stt_batch_pick = operator.itemgetter(*(names.index(n) for n in _STT_FIELDS))
        pick, f = self._stt_batch_pick, fb.fields
        flags = plain.tolist()
        i = 0
        while i < k:
            if not flags[i]:
                self._stt_one((int(fb.src_system[i]), int(fb.src_component[i])), now_s,
                              *pick(f[i].item()))
                i += 1
                continue
            j = i + 1
            while j < k and flags[j]:
                j += 1
            self._pend(block[i:j], now_s, int(t_us[j - 1]))
            i = j

    def _flush_obstacles(self) -> None:
        if not self._pending:
            return
        parts = self._pending
        self._pending = []
        balls: Sequence[ObstacleBall]
        if all(isinstance(p, ObstacleBall) for p in parts):
            balls = tuple(parts)  # type: ignore[arg-type]
        else:
            balls = ObstacleBlock.concat([p if isinstance(p, ObstacleBlock)
                                          else ObstacleBlock.from_balls((p,)) for p in parts])
        self._emit(ObstacleReport(self._pending_t_s, "STT_OBSTACLE", self._pending_sender_us,
                                  balls))

    def _on_obstacle_distance_3d(self, m: Message, now_s: float, src: tuple[int, int]
                                 ) -> None:
        try:
            ball = obs.from_obstacle_distance_3d(
                int(m.obstacle_id),
                int(m.frame),
                (_f(m.x), _f(m.y), _f(m.z)),
                self._pose(),
                self.config.obstacles,
            )
        except obs.ObstacleRejected as exc:
            return self._reject_obstacle(str(exc))
        keyed = self._keyed(src, ball)
        if keyed is None:
            return None
        self._emit(
            ObstacleReport(now_s, "OBSTACLE_DISTANCE_3D", int(m.time_boot_ms) * 1000, (keyed,))
        )

    def _on_obstacle_distance(self, m: Message, now_s: float, src: tuple[int, int]) -> None:
        try:
            balls = obs.from_obstacle_distance(
                list(m.distances),
                int(m.increment),
                _f(m.increment_f),
                _f(m.angle_offset),
                int(m.min_distance),
                int(m.max_distance),
                int(m.frame),
                self._pose(),
                self.config.obstacles,
            )
        except obs.ObstacleRejected as exc:
            return self._reject_obstacle(str(exc))
        self._emit(ObstacleReport(now_s, "OBSTACLE_DISTANCE", int(m.time_usec), balls))
