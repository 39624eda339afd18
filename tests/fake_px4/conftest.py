"""Lock-step harness for the pure FakePx4: a scripted 'companion' and exact simulated time."""

from __future__ import annotations

import math
from typing import Any

import pytest

from stt_offboard.fake_px4.autopilot import FakePx4, FakePx4Config
from stt_offboard.fake_px4.faults import Scenario
from stt_offboard.link.dialect import load_dialect
from stt_offboard.link.px4_modes import Px4Mode

DT_S = 0.004  # 250 Hz, as the server steps it
ACCEL_ONLY = 3135


class Harness:
    def __init__(self, config: FakePx4Config | None = None, scenario: Scenario | None = None):
        self.fake = FakePx4(config or FakePx4Config(), scenario)
        self.gcs = load_dialect().MAVLink(None, 255, 190)
        self.wire = load_dialect().MAVLink(None, 1, 1)  # packs outbound as the server would
        self.t = 0.0
        self.log: list[tuple[float, Any]] = []
        self._stream: tuple[float, tuple[Any, ...]] | None = None
        self._next_sp_t = 0.0

    # time ------------------------------------------------------------
    def run(self, duration_s: float, until: Any = None) -> list[Any]:
        """Step the fake for ``duration_s`` (stopping early when ``until(h)`` is true)."""
        out: list[Any] = []
        end = self.t + duration_s
        while self.t < end - 1e-9:
            if self._stream is not None and self.t >= self._next_sp_t - 1e-9:
                period, sp = self._stream
                self.send_setpoint(*sp)
                self._next_sp_t = self.t + period
            self.t = round(self.t + DT_S, 9)
            msgs = self.fake.step(self.t)
            for m in msgs:
                m.pack(self.wire)  # every message must survive encoding; stamps src ids
            self.log += [(self.t, m) for m in msgs]
            out += msgs
            if until is not None and until(self):
                break
        return out

    # companion side ---------------------------------------------------
    def command(self, cmd: int, *params: float, target: tuple[int, int] = (1, 1)) -> list[Any]:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.fake.receive(self.gcs.command_long_encode(target[0], target[1], cmd, 0, *p), self.t)
        out = self.run(0.02)
        return [m for m in out if m.get_type() == "COMMAND_ACK" and m.command == cmd]

    def set_mode(self, mode: Px4Mode) -> list[int]:
        return [a.result for a in self.command(176, *mode.set_mode_params())]

    def arm(self, force: bool = False) -> int:
        acks = self.command(400, 1.0, 21196.0 if force else 0.0)
        assert len(acks) == 1
        return int(acks[0].result)

    def disarm(self, force: bool = False) -> int:
        acks = self.command(400, 0.0, 21196.0 if force else 0.0)
        assert len(acks) == 1
        return int(acks[0].result)

    def send_setpoint(self, mask: int = ACCEL_ONLY, frame: int = 1, pos=(0.0, 0.0, 0.0),
                      vel=(0.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0), yaw: float = 0.0) -> None:
        m = self.gcs.set_position_target_local_ned_encode(
            0, 1, 1, frame, mask, *pos, *vel, *acc, yaw, 0.0)
        self.fake.receive(m, self.t)

    def stream(self, rate_hz: float | None, *sp: Any) -> None:
        """Start (or stop with None) a periodic setpoint stream sent from :meth:`run`."""
        self._stream = None if rate_hz is None else (1.0 / rate_hz, sp)
        self._next_sp_t = self.t

    # observation --------------------------------------------------------
    def last(self, mtype: str) -> Any:
        for _, m in reversed(self.log):
            if m.get_type() == mtype:
                return m
        return None

    def of_type(self, mtype: str, since_s: float = -math.inf) -> list[tuple[float, Any]]:
        return [(t, m) for t, m in self.log if m.get_type() == mtype and t >= since_s]

    def boot_until_ready(self) -> None:
        self.run(self.fake.cfg.ekf_converge_s + 0.1)
        assert self.fake.ekf_ready


@pytest.fixture
def h() -> Harness:
    return Harness()


@pytest.fixture
def make_harness():
    return Harness
