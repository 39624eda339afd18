"""The project's companion link (MavlinkSession) against the fake, byte for byte, in lock step.

No sockets: each side's bytes are handed to the other every 4 ms of simulated time, so this is
deterministic and exercises both MAVLink implementations end to end.
"""

from __future__ import annotations

from stt_offboard.fake_px4.autopilot import FakePx4, FakePx4Config
from stt_offboard.fake_px4.faults import parse_scenario
from stt_offboard.link.codec import MavlinkCodec
from stt_offboard.link.events import CommandOutcome, CommandResult, ObstacleReport, ParamResult
from stt_offboard.link.protocol import MavlinkSession
from stt_offboard.link.px4_modes import AUTO_LOITER, OFFBOARD
from stt_offboard.link.setpoints import accel_setpoint

DT_S = 0.004


class Pair:
    def __init__(self) -> None:
        sc = parse_scenario({"params": {"COM_OBL_RC_ACT": 5}, "obstacles": [
            {"id": 7, "kind": "constant_velocity", "radius_m": 0.5, "start_m": [5, 0, -2],
             "velocity_mps": [-1, 0, 0]}]}, "pair.yaml")
        self.wire = MavlinkCodec(1, 1)
        self.fake = FakePx4(FakePx4Config(ekf_converge_s=0.5), sc, mav=self.wire.mav)
        self.sess = MavlinkSession()
        self.t = 0.0
        self.events: list = []
        self.accel: tuple[float, float, float] | None = None
        self._next_sp = 0.0

    def run(self, duration_s: float) -> None:
        end = self.t + duration_s
        while self.t < end - 1e-9:
            self.t = round(self.t + DT_S, 9)
            for m in self.fake.step(self.t):
                self.sess.receive_data(self.wire.encode(m), self.t, datagram=True)
            self.events += list(self.sess.events())
            out = self.sess.tick(self.t) + self.sess.data_to_send()
            if self.accel is not None and self.sess.vehicle_known and self.t >= self._next_sp:
                out += self.sess.encode_setpoint(accel_setpoint(self.t, self.accel))
                self._next_sp = self.t + 0.02  # 50 Hz
            if out:
                for m in self.wire.receive_datagram(out):
                    self.fake.receive(m, self.t)

    def result(self, op: int, timeout_s: float = 3.0):
        end = self.t + timeout_s
        while self.t < end:
            for e in self.events:
                if isinstance(e, CommandResult | ParamResult) and e.op_id == op:
                    return e
            self.run(0.02)
        raise AssertionError(f"no result for op {op}")


def test_session_flies_the_fake():
    p = Pair()
    p.run(1.0)
    assert p.sess.vehicle_known and (p.sess.target_system, p.sess.target_component) == (1, 1)
    r = p.result(p.sess.param_read("COM_OBL_RC_ACT", p.t))
    assert r.ok and r.value == 5  # bytewise INT32 decoded by the link
    p.accel = (0.0, 0.0, -1.5)
    p.run(0.5)
    assert p.result(p.sess.set_mode(OFFBOARD, p.t)).outcome is CommandOutcome.ACCEPTED
    assert p.result(p.sess.arm(p.t)).outcome is CommandOutcome.ACCEPTED
    p.run(2.0)
    assert p.sess.state.armed and p.fake.nav_mode == OFFBOARD
    assert -p.fake.position_ned_m[2] > 1.0
    reports = [e for e in p.events if isinstance(e, ObstacleReport)]
    assert reports and reports[-1].balls[0].obstacle_id == 7
    p.accel = None  # companion stops streaming: PX4 falls back to Hold (COM_OBL_RC_ACT = 5)
    p.run(1.2)
    assert p.fake.nav_mode == AUTO_LOITER
    p.run(1.0)  # the companion learns it from the next 1 Hz HEARTBEAT
    assert p.sess.state.mode == AUTO_LOITER
