"""MAVLink command and parameter protocols as pure state machines (time is an argument).

Command protocol (https://mavlink.io/en/services/command.html, MAVSDK's MavlinkCommandSender):

* COMMAND_LONG is matched to COMMAND_ACK by command id only, so at most one operation per
  command id is in flight; later ones for the same id wait in FIFO order.
* No ACK within ``timeout_s``: resend with ``confirmation`` + 1 (0, 1, 2, …) up to ``tries``
  frames, then the outcome is TIMEOUT.
* ACK IN_PROGRESS: the vehicle has the command; stop resending and wait up to
  ``in_progress_timeout_s`` after the latest IN_PROGRESS for the final ACK (MAVSDK waits
  retries × timeout).
* Any final ACK other than ACCEPTED is REJECTED with that MAV_RESULT.

Confirmation by HEARTBEAT (``Confirm``): for DO_SET_MODE, PX4 sends two ACKs — the MAVLink
receiver always ACKs ACCEPTED first, then Commander sends its real answer (observed on v1.16
SITL). ACCEPTED therefore proves nothing. A mode change completes as ACCEPTED only when a
HEARTBEAT shows the requested mode, as REJECTED when any non-ACCEPTED ACK arrives, and as
TIMEOUT when neither happens by ``confirm_timeout_s`` after the first ACK. Arm/disarm are
confirmed the same way by the HEARTBEAT armed bit.

Stale ACKs: an op that ends without its final ACK (HEARTBEAT-confirmed, or timed out) may
still have ACKs in flight — PX4's second DO_SET_MODE ACK, or ACKs for a retransmission. As
matching is by id only, the next op with the same id is held back for ``stale_ack_window_s``
(ACKs for that id in the window are dropped), so a late TEMPORARILY_REJECTED for an earlier
request can never fail, say, a following switch to AUTO.LAND. An op answered by an ACK after
it was retransmitted (round trip longer than ``timeout_s``) may likewise have the ACKs for its
later copies in flight: the next op with its id waits until the last copy's ACK is due (last
send + the longest round trip this op can have seen, now − first send) plus the window.

Parameters: PARAM_REQUEST_READ by name is answered by PARAM_VALUE with that name; PARAM_SET is
confirmed by the echoed PARAM_VALUE (a different echoed value means the vehicle refused or
clamped it: REJECTED with the echoed value). PX4 encodes integer parameters bytewise (the int32
bits reinterpreted as the float field); ``encode_param_value``/``decode_param_value`` do that.
"""

from __future__ import annotations

import collections
import enum
import itertools
import math
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field

from stt_offboard.link.events import (
    CommandAckEvent,
    CommandOutcome,
    CommandResult,
    Heartbeat,
    MavResult,
    ParamResult,
    ParamValue,
)
from stt_offboard.link.px4_modes import Px4Mode

__all__ = [
    "ARM_FORCE_MAGIC",
    "MAV_CMD_COMPONENT_ARM_DISARM",
    "MAV_CMD_DO_SET_MODE",
    "MAV_CMD_NAV_LAND",
    "MAV_CMD_NAV_TAKEOFF",
    "MAV_CMD_REQUEST_MESSAGE",
    "MAV_CMD_SET_MESSAGE_INTERVAL",
    "MAV_PARAM_TYPE_INT32",
    "MAV_PARAM_TYPE_REAL32",
    "CommandConfig",
    "CommandManager",
    "CommandRequest",
    "CommandSend",
    "Confirm",
    "ConfirmArmed",
    "ConfirmMode",
    "ParamManager",
    "ParamSend",
    "arm_request",
    "decode_param_value",
    "disarm_request",
    "encode_param_value",
    "land_request",
    "request_message_request",
    "set_message_interval_request",
    "set_mode_request",
    "takeoff_request",
]

MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
ARM_FORCE_MAGIC = 21196.0  # param2 of COMPONENT_ARM_DISARM: force (PX4 Commander)

MAV_PARAM_TYPE_UINT8 = 1
MAV_PARAM_TYPE_INT8 = 2
MAV_PARAM_TYPE_UINT16 = 3
MAV_PARAM_TYPE_INT16 = 4
MAV_PARAM_TYPE_UINT32 = 5
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
_INT_PARAM_FORMATS = {
    MAV_PARAM_TYPE_UINT8: "<B",
    MAV_PARAM_TYPE_INT8: "<b",
    MAV_PARAM_TYPE_UINT16: "<H",
    MAV_PARAM_TYPE_INT16: "<h",
    MAV_PARAM_TYPE_UINT32: "<I",
    MAV_PARAM_TYPE_INT32: "<i",
}
PARAM_ID_MAX_LEN = 16
# Deadlines are sums of float seconds; without slack a tick landing exactly on one (0.4 + 0.2
# vs 0.6) can miss it by 1e-16 and fire a whole tick late.
_TIME_EPS_S = 1e-9


@dataclass(frozen=True, slots=True)
class CommandConfig:
    """Timing of the command protocol. Defaults follow MAVSDK (0.5 s × 3 tries)."""

    timeout_s: float = 0.5  # wait for an ACK per try
    tries: int = 3  # COMMAND_LONG frames sent at most (confirmation 0 .. tries-1)
    in_progress_timeout_s: float = 1.5  # after the latest IN_PROGRESS
    confirm_timeout_s: float = 3.0  # ACK → HEARTBEAT confirmation deadline (PX4 HB is 1 Hz)
    # After an op ends without its final ACK (confirmed by HEARTBEAT, or timed out), late ACKs
    # for that command id may still arrive; the next op with the same id waits this long so
    # they cannot be matched to it.
    stale_ack_window_s: float = 0.3
    param_timeout_s: float = 0.5
    param_tries: int = 3

    def __post_init__(self) -> None:
        for name in (
            "timeout_s",
            "in_progress_timeout_s",
            "confirm_timeout_s",
            "param_timeout_s",
            "stale_ack_window_s",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"CommandConfig.{name} must be finite and > 0, got {v!r}")
        for name in ("tries", "param_tries"):
            v = getattr(self, name)
            if not 1 <= v <= 255:
                raise ValueError(f"CommandConfig.{name} must be 1..255, got {v!r}")


@dataclass(frozen=True, slots=True)
class ConfirmMode:
    """Success needs a HEARTBEAT whose custom mode equals ``mode``."""

    mode: Px4Mode


@dataclass(frozen=True, slots=True)
class ConfirmArmed:
    """Success needs a HEARTBEAT whose armed bit equals ``armed``."""

    armed: bool


Confirm = ConfirmMode | ConfirmArmed


@dataclass(frozen=True, slots=True)
class CommandRequest:
    command: int
    params: tuple[float, float, float, float, float, float, float]
    confirm: Confirm | None = None
    label: str = ""

    def __post_init__(self) -> None:
        if not 0 <= self.command <= 65535:
            raise ValueError(f"MAV_CMD id must be 0..65535, got {self.command}")
        if len(self.params) != 7:
            raise ValueError(f"COMMAND_LONG takes 7 params, got {len(self.params)}")
        for i, p in enumerate(self.params, start=1):
            # NaN is a legal "use default" value in COMMAND_LONG params; infinities are not.
            if isinstance(p, float) and math.isinf(p):
                raise ValueError(f"command {self.command} param{i} is infinite")


@dataclass(frozen=True, slots=True)
class CommandSend:
    """A COMMAND_LONG the session must put on the wire now."""

    op_id: int
    command: int
    confirmation: int
    params: tuple[float, float, float, float, float, float, float]


class _Phase(enum.Enum):
    WAIT_ACK = "wait_ack"
    IN_PROGRESS = "in_progress"
    WAIT_CONFIRM = "wait_confirm"  # ACK ACCEPTED seen; waiting for HEARTBEAT


@dataclass(slots=True)
class _Op:
    op_id: int
    request: CommandRequest
    attempts: int = 0
    phase: _Phase = _Phase.WAIT_ACK
    deadline_s: float = 0.0
    last_result: MavResult | int | None = None
    first_send_s: float | None = None
    last_send_s: float = 0.0


class CommandManager:
    """Tracks command operations; emits frames to send and final ``CommandResult`` s.

    Drive it with ``submit``, ``on_ack``, ``on_heartbeat`` and ``poll(now_s)`` (at the tick
    rate: timeouts are detected only there, so resolution is one tick).
    """

    def __init__(
        self, config: CommandConfig | None = None, op_ids: Iterator[int] | None = None
    ) -> None:
        """``op_ids``: share one counter with a ``ParamManager`` so op ids never collide."""
        self.config = config or CommandConfig()
        self._active: dict[int, _Op] = {}  # command id -> op on the wire
        self._queued: dict[int, collections.deque[_Op]] = {}
        self._quiet_until_s: dict[int, float] = {}  # command id -> stale-ACK window end
        self._op_ids = itertools.count(1) if op_ids is None else op_ids
        self._sends: list[CommandSend] = []

    # -- inputs
    def submit(self, request: CommandRequest, now_s: float) -> int:
        """Queue ``request``; its first frame is returned by the next ``poll``/``take_sends``."""
        op = _Op(next(self._op_ids), request)
        if request.command in self._active or self._quiet(request.command, now_s):
            self._queued.setdefault(request.command, collections.deque()).append(op)
        else:
            self._start(op, now_s)
        return op.op_id

    def on_ack(self, ack: CommandAckEvent, now_s: float) -> list[CommandResult]:
        op = self._active.get(ack.command)
        if op is None:
            return []  # stale or someone else's: nothing waits for it
        cfg = self.config
        result = ack.result
        op.last_result = result
        if result == MavResult.IN_PROGRESS:
            if op.phase is not _Phase.WAIT_CONFIRM:
                op.phase = _Phase.IN_PROGRESS
                op.deadline_s = now_s + cfg.in_progress_timeout_s
            return []
        if result == MavResult.ACCEPTED:
            if op.request.confirm is None:
                return self._finish(op, now_s, CommandOutcome.ACCEPTED, result, "")
            if op.phase is not _Phase.WAIT_CONFIRM:
                op.phase = _Phase.WAIT_CONFIRM
                op.deadline_s = now_s + cfg.confirm_timeout_s
            return []
        detail = f"vehicle answered {getattr(result, 'name', result)}"
        return self._finish(op, now_s, CommandOutcome.REJECTED, result, detail)

    def on_heartbeat(self, hb: Heartbeat, now_s: float) -> list[CommandResult]:
        done: list[CommandResult] = []
        for op in list(self._active.values()):
            c = op.request.confirm
            if c is None:
                continue
            if (isinstance(c, ConfirmMode) and hb.custom_mode_enabled and hb.mode == c.mode) or (
                isinstance(c, ConfirmArmed) and hb.armed == c.armed
            ):
                why = (
                    f"HEARTBEAT shows {c.mode}"
                    if isinstance(c, ConfirmMode)
                    else ("HEARTBEAT shows " + ("armed" if c.armed else "disarmed"))
                )
                done += self._finish(
                    op, now_s, CommandOutcome.ACCEPTED, op.last_result, why, quiet=True
                )
        return done

    def poll(self, now_s: float) -> tuple[list[CommandSend], list[CommandResult]]:
        """Retries and timeouts due at ``now_s``; returns (frames to send, finished ops)."""
        cfg = self.config
        done: list[CommandResult] = []
        for command in [c for c in self._queued if c not in self._active]:
            if not self._quiet(command, now_s):
                self._start_next(command, now_s)
        for op in list(self._active.values()):
            if now_s + _TIME_EPS_S < op.deadline_s:
                continue
            if op.phase is _Phase.WAIT_ACK and op.attempts < cfg.tries:
                self._send(op, now_s)
            elif op.phase is _Phase.WAIT_ACK:
                done += self._finish(
                    op,
                    now_s,
                    CommandOutcome.TIMEOUT,
                    None,
                    f"no COMMAND_ACK after {op.attempts} tries",
                    quiet=True,
                )
            elif op.phase is _Phase.IN_PROGRESS:
                done += self._finish(
                    op,
                    now_s,
                    CommandOutcome.TIMEOUT,
                    op.last_result,
                    "IN_PROGRESS, no final ACK",
                    quiet=True,
                )
            else:
                done += self._finish(
                    op,
                    now_s,
                    CommandOutcome.TIMEOUT,
                    op.last_result,
                    "ACK ACCEPTED but HEARTBEAT never confirmed",
                    quiet=True,
                )
        return self.take_sends(), done

    def take_sends(self) -> list[CommandSend]:
        out, self._sends = self._sends, []
        return out

    @property
    def pending(self) -> int:
        return len(self._active) + sum(len(q) for q in self._queued.values())

    def cancel_all(self, now_s: float, reason: str) -> list[CommandResult]:
        """Finish everything as TIMEOUT (e.g. the link was lost and the vehicle changed)."""
        done: list[CommandResult] = []
        for q in self._queued.values():
            for op in q:
                done.append(self._result(op, now_s, CommandOutcome.TIMEOUT, None, reason))
        self._queued.clear()
        for op in list(self._active.values()):
            del self._active[op.request.command]
            done.append(self._result(op, now_s, CommandOutcome.TIMEOUT, op.last_result, reason))
        return done

    # -- internals
    def _start(self, op: _Op, now_s: float) -> None:
        self._active[op.request.command] = op
        self._send(op, now_s)

    def _send(self, op: _Op, now_s: float) -> None:
        r = op.request
        self._sends.append(CommandSend(op.op_id, r.command, min(op.attempts, 255), r.params))
        op.attempts += 1
        op.deadline_s = now_s + self.config.timeout_s
        if op.first_send_s is None:
            op.first_send_s = now_s
        op.last_send_s = now_s

    def _result(
        self,
        op: _Op,
        now_s: float,
        outcome: CommandOutcome,
        result: MavResult | int | None,
        detail: str,
    ) -> CommandResult:
        label = op.request.label
        return CommandResult(
            t_s=now_s,
            command=op.request.command,
            outcome=outcome,
            result=result,
            attempts=op.attempts,
            detail=f"{label}: {detail}" if label else detail,
            op_id=op.op_id,
        )

    def _finish(
        self,
        op: _Op,
        now_s: float,
        outcome: CommandOutcome,
        result: MavResult | int | None,
        detail: str,
        *,
        quiet: bool = False,
    ) -> list[CommandResult]:
        command = op.request.command
        del self._active[command]
        done = [self._result(op, now_s, outcome, result, detail)]
        window_s = self.config.stale_ack_window_s
        if quiet:
            self._quiet_until_s[command] = now_s + window_s
        elif op.attempts > 1 and op.first_send_s is not None:
            # Answered by an ACK after a retransmission: ACKs for the later copies may still
            # come, up to one round trip (≤ now − first send) after the last copy.
            rtt_max_s = now_s - op.first_send_s
            self._quiet_until_s[command] = max(now_s, op.last_send_s + rtt_max_s) + window_s
        elif command in self._queued:
            self._start_next(command, now_s)
        return done

    def _quiet(self, command: int, now_s: float) -> bool:
        until = self._quiet_until_s.get(command)
        if until is None:
            return False
        if now_s + _TIME_EPS_S >= until:
            del self._quiet_until_s[command]
            return False
        return True

    def _start_next(self, command: int, now_s: float) -> None:
        q = self._queued[command]
        self._start(q.popleft(), now_s)
        if not q:
            del self._queued[command]


# ---------------------------------------------------------------- request builders
def _p(*v: float) -> tuple[float, float, float, float, float, float, float]:
    vals = [float(x) for x in v] + [0.0] * (7 - len(v))
    return (vals[0], vals[1], vals[2], vals[3], vals[4], vals[5], vals[6])


def arm_request(force: bool = False) -> CommandRequest:
    """COMPONENT_ARM_DISARM(1); a forced arm over MAVLink still runs PX4's preflight checks."""
    return CommandRequest(
        MAV_CMD_COMPONENT_ARM_DISARM,
        _p(1, ARM_FORCE_MAGIC if force else 0),
        ConfirmArmed(True),
        "arm",
    )


def disarm_request(force: bool = False) -> CommandRequest:
    """COMPONENT_ARM_DISARM(0); ``force`` disarms even in the air (it drops the vehicle)."""
    return CommandRequest(
        MAV_CMD_COMPONENT_ARM_DISARM,
        _p(0, ARM_FORCE_MAGIC if force else 0),
        ConfirmArmed(False),
        "disarm",
    )


def set_mode_request(mode: Px4Mode) -> CommandRequest:
    """DO_SET_MODE(1, main, sub), confirmed by HEARTBEAT (see the module docstring)."""
    return CommandRequest(
        MAV_CMD_DO_SET_MODE, _p(*mode.set_mode_params()), ConfirmMode(mode), f"set_mode {mode}"
    )


def takeoff_request(altitude_amsl_m: float | None = None) -> CommandRequest:
    """NAV_TAKEOFF. PX4 reads param7 as altitude *AMSL*; ``None`` sends NaN so PX4 climbs to
    MIS_TAKEOFF_ALT above home (set that parameter for a relative takeoff height, as MAVSDK
    does). Acknowledged only: the climb itself is watched by the caller (landed_state, z).
    """
    nan = float("nan")
    if altitude_amsl_m is not None and not math.isfinite(altitude_amsl_m):
        raise ValueError(f"takeoff altitude_amsl_m must be finite, got {altitude_amsl_m!r}")
    alt = nan if altitude_amsl_m is None else float(altitude_amsl_m)
    return CommandRequest(MAV_CMD_NAV_TAKEOFF, (nan, 0.0, 0.0, nan, nan, nan, alt), None, "takeoff")


def land_request() -> CommandRequest:
    """NAV_LAND at the current position; confirmed by HEARTBEAT showing AUTO.LAND."""
    from stt_offboard.link.px4_modes import AUTO_LAND

    nan = float("nan")
    return CommandRequest(
        MAV_CMD_NAV_LAND, (0.0, 0.0, 0.0, nan, nan, nan, nan), ConfirmMode(AUTO_LAND), "land"
    )


def set_message_interval_request(msg_id: int, rate_hz: float) -> CommandRequest:
    """SET_MESSAGE_INTERVAL: param2 is the interval in µs; 0 Hz disables the stream (-1 µs)."""
    if not 0 <= msg_id <= 0xFFFFFF:
        raise ValueError(f"message id must be 0..16777215, got {msg_id}")
    if not (math.isfinite(rate_hz) and rate_hz >= 0):
        raise ValueError(f"message rate_hz must be finite and >= 0, got {rate_hz!r}")
    interval_us = -1.0 if rate_hz == 0 else round(1e6 / rate_hz)
    return CommandRequest(
        MAV_CMD_SET_MESSAGE_INTERVAL,
        _p(msg_id, interval_us),
        None,
        f"set_message_interval {msg_id}",
    )


def request_message_request(msg_id: int, *params: float) -> CommandRequest:
    """REQUEST_MESSAGE: ask for one message (e.g. AUTOPILOT_VERSION 148)."""
    if not 0 <= msg_id <= 0xFFFFFF:
        raise ValueError(f"message id must be 0..16777215, got {msg_id}")
    return CommandRequest(
        MAV_CMD_REQUEST_MESSAGE, _p(msg_id, *params), None, f"request_message {msg_id}"
    )


# ---------------------------------------------------------------- parameters
def encode_param_value(value: float, param_type: int) -> float:
    """The float to put in PARAM_SET.param_value (PX4 bytewise encoding for integers)."""
    fmt = _INT_PARAM_FORMATS.get(param_type)
    if fmt is None:
        if param_type != MAV_PARAM_TYPE_REAL32:
            raise ValueError(f"unsupported MAV_PARAM_TYPE {param_type}")
        if not math.isfinite(value):
            raise ValueError(f"parameter value must be finite, got {value!r}")
        return float(struct.unpack("<f", struct.pack("<f", value))[0])
    if not float(value).is_integer():
        raise ValueError(f"integer parameter value must be integral, got {value!r}")
    try:
        raw = struct.pack(fmt, int(value))
    except struct.error as exc:
        raise ValueError(f"value {value!r} out of range for MAV_PARAM_TYPE {param_type}") from exc
    return float(struct.unpack("<f", raw.ljust(4, b"\0"))[0])


def decode_param_value(raw: float, param_type: int) -> float:
    """Inverse of ``encode_param_value`` for a received PARAM_VALUE."""
    fmt = _INT_PARAM_FORMATS.get(param_type)
    if fmt is None:
        return float(raw)
    b = struct.pack("<f", raw)[: struct.calcsize(fmt)]
    return float(struct.unpack(fmt, b)[0])


def _check_param_name(name: str) -> bytes:
    try:
        b = name.encode("ascii")
    except UnicodeEncodeError:
        raise ValueError(f"parameter name must be ASCII, got {name!r}") from None
    if not 1 <= len(b) <= PARAM_ID_MAX_LEN:
        raise ValueError(f"parameter name must be 1..16 characters, got {name!r}")
    return b


@dataclass(frozen=True, slots=True)
class ParamSend:
    """A PARAM_REQUEST_READ (``set_value is None``) or PARAM_SET to put on the wire."""

    op_id: int
    name: bytes
    set_value: float | None  # already encoded for the wire
    param_type: int


@dataclass(slots=True)
class _ParamOp:
    op_id: int
    name: str
    set_value: float | None  # requested value (decoded units)
    param_type: int
    attempts: int = 0
    deadline_s: float = 0.0
    sends: list[ParamSend] = field(default_factory=list)


class ParamManager:
    """PARAM_REQUEST_READ / PARAM_SET with timeout and retries; one op per name at a time."""

    def __init__(
        self, config: CommandConfig | None = None, op_ids: Iterator[int] | None = None
    ) -> None:
        """``op_ids``: share one counter with a ``CommandManager`` so op ids never collide."""
        self.config = config or CommandConfig()
        self._active: dict[str, _ParamOp] = {}
        self._op_ids = itertools.count(1) if op_ids is None else op_ids
        self._sends: list[ParamSend] = []

    def read(self, name: str, now_s: float) -> int:
        _check_param_name(name)
        return self._start(_ParamOp(0, name, None, MAV_PARAM_TYPE_REAL32), now_s)

    def set(
        self, name: str, value: float, now_s: float, param_type: int = MAV_PARAM_TYPE_REAL32
    ) -> int:
        _check_param_name(name)
        encode_param_value(value, param_type)  # validate now, not at send time
        return self._start(_ParamOp(0, name, float(value), param_type), now_s)

    def _start(self, op: _ParamOp, now_s: float) -> int:
        if op.name in self._active:
            raise ValueError(f"parameter {op.name!r} already has an operation in flight")
        op.op_id = next(self._op_ids)
        self._active[op.name] = op
        self._send(op, now_s)
        return op.op_id

    def _send(self, op: _ParamOp, now_s: float) -> None:
        wire = None if op.set_value is None else encode_param_value(op.set_value, op.param_type)
        self._sends.append(ParamSend(op.op_id, _check_param_name(op.name), wire, op.param_type))
        op.attempts += 1
        op.deadline_s = now_s + self.config.param_timeout_s

    def on_param_value(self, pv: ParamValue, now_s: float) -> list[ParamResult]:
        op = self._active.get(pv.name)
        if op is None:
            return []
        del self._active[pv.name]
        value = pv.value  # the session decodes by pv.param_type
        if op.set_value is None or math.isclose(value, op.set_value, rel_tol=1e-6, abs_tol=1e-9):
            outcome = CommandOutcome.ACCEPTED
        else:
            outcome = CommandOutcome.REJECTED
        return [ParamResult(now_s, op.name, outcome, value, op.attempts, op.op_id)]

    def poll(self, now_s: float) -> tuple[list[ParamSend], list[ParamResult]]:
        done: list[ParamResult] = []
        for op in list(self._active.values()):
            if now_s + _TIME_EPS_S < op.deadline_s:
                continue
            if op.attempts < self.config.param_tries:
                self._send(op, now_s)
            else:
                del self._active[op.name]
                done.append(
                    ParamResult(now_s, op.name, CommandOutcome.TIMEOUT, None, op.attempts, op.op_id)
                )
        return self.take_sends(), done

    def take_sends(self) -> list[ParamSend]:
        out, self._sends = self._sends, []
        return out

    @property
    def pending(self) -> int:
        return len(self._active)
