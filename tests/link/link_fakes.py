"""Fakes for the link tests: a codec acting as the vehicle (PX4, sysid 1 comp 1) and a session
wired to it in lock-step time (like h11's ConnectionPair, no sockets).

A uniquely named module, not conftest.py: other test directories have their own conftest and
``from conftest import`` would pick whichever was imported first."""

from __future__ import annotations

from collections.abc import Iterable

from stt_offboard.link.codec import MavlinkCodec
from stt_offboard.link.events import BadData, Event
from stt_offboard.link.protocol import MavlinkSession, SessionConfig
from stt_offboard.link.px4_modes import AUTO_LOITER, Px4Mode

VEHICLE_SYSID = 1
VEHICLE_COMPID = 1
GCS_SYSID = 245
GCS_COMPID = 191
MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_PX4 = 12


class FakeVehicle:
    """Just enough PX4 to produce frames and read what the session sent."""

    def __init__(self, sysid: int = VEHICLE_SYSID, compid: int = VEHICLE_COMPID) -> None:
        self.codec = MavlinkCodec(sysid, compid)
        self.mav = self.codec.mav

    def enc(self, msg: object) -> bytes:
        return self.codec.encode(msg)

    def heartbeat(
        self,
        mode: Px4Mode = AUTO_LOITER,
        armed: bool = False,
        vehicle_type: int = MAV_TYPE_QUADROTOR,
        autopilot: int = MAV_AUTOPILOT_PX4,
    ) -> bytes:
        base = 1 | (128 if armed else 0)
        return self.enc(
            self.mav.heartbeat_encode(vehicle_type, autopilot, base, mode.custom_mode, 4)
        )

    def ack(self, command: int, result: int, progress: int = 0) -> bytes:
        return self.enc(self.mav.command_ack_encode(command, result, progress))

    def read(self, data: bytes) -> list:
        """Decode what the session sent (messages only)."""
        return [m for m in self.codec.receive_datagram(data) if not isinstance(m, BadData)]


class Pair:
    """A session and a fake vehicle with a shared simulated clock."""

    def __init__(self, config: SessionConfig | None = None) -> None:
        self.session = MavlinkSession(config)
        self.vehicle = FakeVehicle()
        self.now_s = 0.0
        self.inbox: list[Event] = []  # events drained by feed() and not yet take()n

    def feed(self, *frames: bytes) -> list[Event]:
        """Deliver frames at ``now_s``; returns the events they caused (also kept for take())."""
        for f in frames:
            self.session.receive_data(f, self.now_s, datagram=True)
        evs = list(self.session.events())
        self.inbox += evs
        return evs

    def take(self) -> list[Event]:
        """Every event since the last take()."""
        out = self.inbox + list(self.session.events())
        self.inbox = []
        return out

    def tick(self, dt_s: float = 0.0) -> list:
        self.now_s += dt_s
        return self.vehicle.read(self.session.tick(self.now_s))

    def discovered(self) -> Pair:
        self.feed(self.vehicle.heartbeat())
        assert self.session.vehicle_known
        self.take()
        return self

    def sent(self, kind: str, msgs: Iterable) -> list:
        return [m for m in msgs if m.get_type() == kind]
