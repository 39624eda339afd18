"""Telemetry stream scheduling, as PX4's MAVLink module runs its streams (pure).

Default rates are PX4's ONBOARD link mode (src/modules/mavlink/mavlink_main.cpp,
``configure_streams_to_default``), trimmed to what a companion uses; measured on v1.16 SITL:
LOCAL_POSITION_NED / ODOMETRY 29.5 Hz, ATTITUDE 98 Hz, EXTENDED_SYS_STATE 5 Hz,
ESTIMATOR_STATUS 1 Hz, HEARTBEAT 1 Hz. MAV_CMD_SET_MESSAGE_INTERVAL changes a configured stream
(ACCEPTED); HEARTBEAT is not configurable on PX4 and answers FAILED, as does an unknown id.
A stream that falls behind does not burst to catch up (PX4 neither).
"""

from __future__ import annotations

import math

HEARTBEAT = 0
SYS_STATUS = 1
GPS_RAW_INT = 24
ATTITUDE = 30
LOCAL_POSITION_NED = 32
GLOBAL_POSITION_INT = 33
ALTITUDE = 141
ESTIMATOR_STATUS = 230
EXTENDED_SYS_STATE = 245
HOME_POSITION = 242
ODOMETRY = 331
BATTERY_STATUS = 147

DEFAULT_RATES_HZ: dict[int, float] = {
    HEARTBEAT: 1.0,
    SYS_STATUS: 5.0,
    GPS_RAW_INT: 5.0,
    ATTITUDE: 100.0,
    LOCAL_POSITION_NED: 30.0,
    GLOBAL_POSITION_INT: 50.0,
    ALTITUDE: 10.0,
    ESTIMATOR_STATUS: 1.0,
    EXTENDED_SYS_STATE: 5.0,
    HOME_POSITION: 0.5,
    ODOMETRY: 30.0,
}
NOT_CONFIGURABLE = frozenset({HEARTBEAT})


class StreamScheduler:
    """Per-message next-due times; :meth:`due` returns what to send now."""

    def __init__(self, rates_hz: dict[int, float] | None = None, start_s: float = 0.0) -> None:
        self._defaults = dict(DEFAULT_RATES_HZ)
        self._defaults.update(rates_hz or {})
        self._interval_s: dict[int, float] = {}
        self._next_s: dict[int, float] = {}
        for msg_id, hz in self._defaults.items():
            self._set_hz(msg_id, hz, start_s)

    def _set_hz(self, msg_id: int, hz: float, now_s: float) -> None:
        if hz <= 0.0 or not math.isfinite(hz):
            self._interval_s.pop(msg_id, None)
            self._next_s.pop(msg_id, None)
            return
        self._interval_s[msg_id] = 1.0 / hz
        self._next_s[msg_id] = now_s

    def interval_s(self, msg_id: int) -> float | None:
        return self._interval_s.get(msg_id)

    def set_message_interval(self, msg_id: int, interval_us: float, now_s: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL semantics: −1 off, 0 default, > 0 interval in µs.

        Returns False (→ MAV_RESULT_FAILED) for streams PX4 does not let you configure.
        """
        if msg_id in NOT_CONFIGURABLE or msg_id not in self._defaults:
            return False
        if not math.isfinite(interval_us):
            return False
        if interval_us < 0:
            self._set_hz(msg_id, 0.0, now_s)
        elif interval_us == 0:
            self._set_hz(msg_id, self._defaults[msg_id], now_s)
        else:
            self._set_hz(msg_id, 1e6 / interval_us, now_s)
        return True

    def due(self, now_s: float) -> list[int]:
        out = []
        for msg_id, t_next in self._next_s.items():
            if now_s + 1e-9 >= t_next:
                out.append(msg_id)
                nxt = t_next + self._interval_s[msg_id]
                # fell behind by more than one period: resynchronise, no burst
                self._next_s[msg_id] = nxt if nxt > now_s else now_s + self._interval_s[msg_id]
        return out
