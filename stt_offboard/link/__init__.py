"""MAVLink link layer: a sans-IO protocol core and thin asyncio transports.

Layout (h11-like): ``dialect`` (generated pymavlink module for ``dialects/stt.xml``),
``codec`` (bytes <-> messages), ``protocol`` (``MavlinkSession``: events, heartbeat, liveness),
``commands`` (command/parameter state machines), ``setpoints`` (SET_POSITION_TARGET_LOCAL_NED),
``obstacles`` (obstacle messages -> balls), ``state`` (telemetry snapshot, obstacle table),
``signing``, ``events``, and ``transport`` (asyncio; the only code here that does I/O).
See docs/link.md.
"""

from stt_offboard.link.codec import CodecCounters, MavlinkCodec
from stt_offboard.link.commands import CommandConfig
from stt_offboard.link.obstacles import ObstacleConfig
from stt_offboard.link.protocol import LocalProtocolError, MavlinkSession, SessionConfig
from stt_offboard.link.signing import SigningConfig, load_key
from stt_offboard.link.state import ObstacleTable, TelemetryState, TelemetryTracker

__all__ = [
    "CodecCounters",
    "CommandConfig",
    "LocalProtocolError",
    "MavlinkCodec",
    "MavlinkSession",
    "ObstacleConfig",
    "ObstacleTable",
    "SessionConfig",
    "SigningConfig",
    "TelemetryState",
    "TelemetryTracker",
    "load_key",
]
