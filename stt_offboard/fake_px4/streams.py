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
SYSTEM_TIME = 2
PING = 4
GPS_RAW_INT = 24
SCALED_PRESSURE = 29
ATTITUDE = 30
ATTITUDE_QUATERNION = 31
SERVO_OUTPUT_RAW = 36
MISSION_CURRENT = 42
VFR_HUD = 74
ATTITUDE_TARGET = 83
POSITION_TARGET_LOCAL_NED = 85
HIGHRES_IMU = 105
TIMESYNC = 111
DISTANCE_SENSOR = 132
VIBRATION = 241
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
    GPS_RAW_INT: 8.0,  # PX4 sends it per GPS fix; SIH SITL measured 6.2-7.6 Hz
    ATTITUDE: 100.0,
    LOCAL_POSITION_NED: 30.0,
    GLOBAL_POSITION_INT: 50.0,
    ALTITUDE: 10.0,
    ESTIMATOR_STATUS: 1.0,
    EXTENDED_SYS_STATE: 5.0,
    HOME_POSITION: 0.5,
    ODOMETRY: 30.0,
    # The rest of PX4's ONBOARD defaults as measured on v1.16.0 SITL (SIH); a companion need
    # not read them, but they are load on its link, and TIMESYNC requests want an answer.
    ATTITUDE_QUATERNION: 50.0,
    HIGHRES_IMU: 50.0,
    TIMESYNC: 10.0,  # PX4 initiates: tc1 = 0, ts1 = its time (mavlink_timesync.cpp)
    VFR_HUD: 10.0,
    POSITION_TARGET_LOCAL_NED: 10.0,
    ATTITUDE_TARGET: 10.0,
    SERVO_OUTPUT_RAW: 10.0,
    DISTANCE_SENSOR: 10.0,  # SIH has a downward range sensor
    SYSTEM_TIME: 1.0,
    PING: 1.0,
    MISSION_CURRENT: 1.0,
    SCALED_PRESSURE: 1.0,
    BATTERY_STATUS: 0.5,
    VIBRATION: 0.5,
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
