"""The fault matrix over real UDP: our ``MavlinkSession`` ↔ the fake PX4 on 127.0.0.1.

Topology as with PX4 SITL's onboard link: the companion listens (``udpin:127.0.0.1:0``, the OS
picks the port) and the fake sends to it, so the fake's very first HEARTBEAT discovers it.
One pump task moves bytes transport → session → transport and runs ``tick()`` (and an optional
50 Hz acceleration setpoint stream) every 20 ms on the loop clock; each test then reads as a
script of commands and waits on the session's typed events. Every wait is bounded by
``asyncio.timeout``.

Each fault test schedules exactly one fault from ``faults.FAULT_KINDS`` and asserts only what
the *companion* can observe (events, ``session.state``, codec counters), plus the fake's own
counters where they are the ground truth of the fault (frames it dropped, setpoints it took).

Timing: the fake's clock is the same event loop clock, so ``ev.t_s - server.fake.boot_s`` is
the event's arrival in the fake's boot time. Assertions are on order and generous lower/upper
bounds from the protocol (a 200 ms latency cannot give a 100 ms round trip), never on speed.
Loss and latency are seeded, but which datagram a draw hits depends on scheduling, so loss
tests assert outcomes whose failure probability is below 1e-5 (computed next to each).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import itertools
import math
import statistics
from collections.abc import AsyncIterator, Awaitable, Callable, Coroutine
from pathlib import Path
from typing import Any, TypeVar

import pytest

from stt_offboard.fake_px4.autopilot import (
    MAV_STATE_ACTIVE,
    MAV_STATE_CRITICAL,
    S_BATTERY,
    S_GPS,
    S_PREARM,
    S_RC,
    FakePx4Config,
)
from stt_offboard.fake_px4.faults import FAULT_KINDS, FaultSchedule, Scenario, parse_scenario
from stt_offboard.fake_px4.server import FakePx4Server, running_fake_px4
from stt_offboard.link import px4_modes as pm
from stt_offboard.link.codec import MavlinkCodec
from stt_offboard.link.commands import CommandConfig, CommandManager, set_mode_request
from stt_offboard.link.events import (
    CommandAckEvent,
    CommandOutcome,
    CommandResult,
    EkfReset,
    EstimatorFlags,
    EstimatorStatus,
    Event,
    Heartbeat,
    LinkLost,
    LinkRegained,
    LocalPosition,
    MavResult,
    ObstacleReport,
    Odometry,
    ParamResult,
    StatusText,
    SysStatus,
    VehicleDiscovered,
)
from stt_offboard.link.protocol import MavlinkSession, SessionConfig
from stt_offboard.link.setpoints import accel_setpoint
from stt_offboard.link.state import TelemetryState
from stt_offboard.link.transport import UdpTransport, open_transport

TICK_S = 0.02  # the companion's control tick: session.tick() and setpoints at 50 Hz
EKF_READY_S = 0.3  # the fake's EKF converges this long after boot: faults can start early
FAULT_AT_S = 1.0  # boot time at which most faults start (after discovery and EKF ready)
SEED = 7
MAV_CMD_DO_SET_MODE = 176
MAV_SEVERITY_CRITICAL, MAV_SEVERITY_WARNING = 2, 4
MSG_ATTITUDE, MSG_AUTOPILOT_VERSION = 30, 148
POSITION_OK = EstimatorFlags.POS_HORIZ_REL | EstimatorFlags.VELOCITY_HORIZ

# COM_OBL_RC_ACT → the mode PX4 falls back to on offboard loss (failsafe.cpp
# fromOffboardLossActParam; 6/7 terminate / disarm).
OFFBOARD_LOSS_MODE = {
    0: pm.POSCTL,
    1: pm.ALTCTL,
    2: pm.STABILIZED,
    3: pm.AUTO_RTL,
    4: pm.AUTO_LAND,
    5: pm.AUTO_LOITER,
}

E = TypeVar("E")


class Companion:
    """Our session on a real UDP socket, pumped by one task; every event is kept in order."""

    def __init__(self, server: FakePx4Server, transport: UdpTransport,
                 session: MavlinkSession) -> None:
        self.server = server
        self.tr = transport
        self.session = session
        self.events: list[Event] = []
        self.accel_ned_mps2: tuple[float, float, float] | None = None  # None: no stream
        self.setpoints_sent = 0
        self._new = asyncio.Event()
        self._loop = asyncio.get_running_loop()
        self._pump_task = self._loop.create_task(self._pump(), name="companion-pump")

    # ---------------------------------------------------------------- clocks
    @property
    def now(self) -> float:
        return self._loop.time()

    def boot_t(self, t_s: float | None = None) -> float:
        """Loop time → the fake's boot time (same clock)."""
        assert self.server.fake is not None
        return (self.now if t_s is None else t_s) - self.server.fake.boot_s

    @property
    def state(self) -> TelemetryState:
        return self.session.state

    # ---------------------------------------------------------------- pump
    async def _pump(self) -> None:
        s, tr = self.session, self.tr
        next_tick = self.now
        while True:
            now = self.now
            while (data := tr.recv_nowait()) is not None:
                s.receive_data(data, now, datagram=True)
            out = s.data_to_send()  # TIMESYNC answers, command frames started by ACKs
            if now >= next_tick:
                out += s.tick(now)
                if self.accel_ned_mps2 is not None and s.vehicle_known:
                    out += s.encode_setpoint(accel_setpoint(now, self.accel_ned_mps2))
                    self.setpoints_sent += 1
                next_tick += TICK_S
                if next_tick <= now:  # fell behind: no burst of ticks
                    next_tick = now + TICK_S
            tr.send(out)
            new = list(s.events())
            if new:
                self.events += new
                self._new.set()
            try:
                async with asyncio.timeout(max(0.0, next_tick - self.now)):
                    data = await tr.recv()
                s.receive_data(data, self.now, datagram=True)
            except TimeoutError:
                pass

    def flush(self) -> None:
        """Send what a command call queued now rather than at the next tick."""
        self.tr.send(self.session.data_to_send())

    async def close(self) -> None:
        self._pump_task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._pump_task
        self.tr.close()

    # ---------------------------------------------------------------- waiting
    def mark(self) -> int:
        """Index of the next event: ``wait(..., since=c.mark())`` sees only later ones."""
        return len(self.events)

    def of_type(self, typ: type[E], since: int = 0) -> list[E]:
        return [e for e in self.events[since:] if isinstance(e, typ)]

    async def wait(self, typ: type[E], pred: Callable[[E], bool] = lambda e: True, *,
                   timeout_s: float = 3.0, since: int = 0) -> E:
        """The first event of ``typ`` at index ≥ ``since`` satisfying ``pred``."""
        i = since
        async with asyncio.timeout(timeout_s):
            while True:
                if self._pump_task.done():
                    self._pump_task.result()  # re-raise the pump's failure
                    raise AssertionError("companion pump stopped")
                while i < len(self.events):
                    e = self.events[i]
                    i += 1
                    if isinstance(e, typ) and pred(e):
                        return e
                self._new.clear()
                await self._new.wait()

    async def until_boot(self, t_boot_s: float) -> None:
        """Sleep until the fake's boot clock reads ``t_boot_s``."""
        await asyncio.sleep(max(0.0, t_boot_s - self.boot_t()))

    async def command(self, start: Callable[[float], int], timeout_s: float = 6.0
                      ) -> tuple[CommandResult, float]:
        """Start a command op; returns its final result and the time it was submitted."""
        t0 = self.now
        op = start(t0)
        self.flush()
        r = await self.wait(CommandResult, lambda e: e.op_id == op, timeout_s=timeout_s)
        return r, t0

    async def param_read(self, name: str, timeout_s: float = 4.0) -> ParamResult:
        op = self.session.param_read(name, self.now)
        self.flush()
        return await self.wait(ParamResult, lambda e: e.op_id == op, timeout_s=timeout_s)


@contextlib.asynccontextmanager
async def companion(scenario: Scenario, session_config: SessionConfig | None = None,
                    **fake: Any) -> AsyncIterator[Companion]:
    """A fake PX4 sending to our listening session; yields once the vehicle is discovered."""
    tr = await open_transport("udpin:127.0.0.1:0")
    assert isinstance(tr, UdpTransport)
    port = tr.local_address[1]
    cfg = FakePx4Config(ekf_converge_s=EKF_READY_S, seed=SEED, **fake)
    try:
        async with running_fake_px4(cfg, scenario, peer=f"udpout:127.0.0.1:{port}") as server:
            c = Companion(server, tr, MavlinkSession(session_config))
            try:
                d = await c.wait(VehicleDiscovered, timeout_s=3.0)
                assert (d.system_id, d.component_id, d.autopilot) == (1, 1, 12)  # PX4 on 1/1
                yield c
            finally:
                await c.close()
    finally:
        tr.close()


def run(body: Callable[[], Coroutine[Any, Any, None]], timeout_s: float) -> None:
    async def main() -> None:
        async with asyncio.timeout(timeout_s):
            await body()

    asyncio.run(main())


def one_fault(kind: str, **spec: Any) -> Scenario:
    data: dict[str, Any] = {"seed": SEED, "faults": [{"kind": kind, **spec}]}
    if kind == "obstacle_stream_stop":  # something to stop: one obstacle at 20 Hz
        data["obstacles"] = [{"id": 1, "kind": "constant_velocity", "radius_m": 0.3,
                              "start_m": [4.0, 0.0, -2.0], "velocity_mps": [0.0, 0.0, 0.0]}]
    return parse_scenario(data, f"{kind}.yaml")


async def ekf_ready(c: Companion) -> LocalPosition:
    """LOCAL_POSITION_NED is sent only once the (fake) EKF has a position."""
    return await c.wait(LocalPosition, timeout_s=3.0)


# ==================================================================== nominal flight
@pytest.mark.slow
def test_offboard_refused_without_stream_then_accel_flight_and_offboard_loss_failsafe() -> None:
    """Discovery, param read, arm, OFFBOARD refused without a stream (armed) then accepted
    with one, acceleration flight, and the COM_OBL_RC_ACT fallback when our stream stops."""
    sc = parse_scenario({"seed": SEED, "params": {"COM_OBL_RC_ACT": 5}}, "flight.yaml")

    async def body() -> None:
        async with companion(sc) as c:
            await ekf_ready(c)
            act = await c.param_read("COM_OBL_RC_ACT")
            loss_t = await c.param_read("COM_OF_LOSS_T")
            assert act.ok and loss_t.ok and loss_t.value is not None
            assert act.value == 5  # bytewise INT32 on the wire, decoded by the link
            fallback = OFFBOARD_LOSS_MODE[int(act.value)]

            r, _ = await c.command(c.session.arm)  # in AUTO.LOITER, on the ground
            assert r.ok and c.state.armed and c.state.mode == pm.AUTO_LOITER

            # armed, no setpoint ever sent: PX4 ACKs ACCEPTED (receiver), then Commander's
            # TEMPORARILY_REJECTED; the mode does not change
            m = c.mark()
            r, _ = await c.command(lambda t: c.session.set_mode(pm.OFFBOARD, t))
            assert r.outcome is CommandOutcome.REJECTED
            assert r.result is MavResult.TEMPORARILY_REJECTED
            acks = [a.result for a in c.of_type(CommandAckEvent, m)
                    if a.command == MAV_CMD_DO_SET_MODE]
            assert acks == [MavResult.ACCEPTED, MavResult.TEMPORARILY_REJECTED]
            hb = await c.wait(Heartbeat, since=c.mark())
            assert hb.mode == pm.AUTO_LOITER and hb.armed

            # with a 50 Hz stream (proof of life) the same request succeeds, confirmed by
            # the HEARTBEAT, not by the (meaningless) first ACK
            c.accel_ned_mps2 = (0.5, 0.0, -1.5)  # north, and up (z down; gravity excluded)
            await asyncio.sleep(0.5)
            r, _ = await c.command(lambda t: c.session.set_mode(pm.OFFBOARD, t))
            assert r.ok and "HEARTBEAT shows OFFBOARD" in r.detail
            assert c.state.mode == pm.OFFBOARD

            lp = await c.wait(LocalPosition, lambda e: e.pos_ned_m[2] < -0.5,
                              since=c.mark(), timeout_s=5.0)
            assert lp.pos_ned_m[0] > 0.1 and lp.vel_ned_mps[0] > 0.0 and lp.vel_ned_mps[2] < 0

            # our stream stops: after COM_OF_LOSS_T PX4 falls back to COM_OBL_RC_ACT's mode;
            # the intended mode stays OFFBOARD, so HEARTBEAT says CRITICAL (failsafe)
            c.accel_ned_mps2 = None
            t_stop = c.now
            hb = await c.wait(Heartbeat, lambda e: e.mode != pm.OFFBOARD, since=c.mark(),
                              timeout_s=loss_t.value + 3.0)
            assert hb.mode == fallback and hb.armed
            assert hb.system_status == MAV_STATE_CRITICAL
            assert hb.t_s - t_stop >= loss_t.value  # not before the loss timeout
            assert c.state.mode == fallback

    run(body, 20.0)


def test_command_and_param_results_are_found_by_op_id_alone() -> None:
    """One op-id space per session: a runtime (or test) that waits for "the result with op_id
    N" must not pick up a ParamResult for a command (ids used to restart at 1 for each)."""

    async def body() -> None:
        async with companion(Scenario()) as c:
            await ekf_ready(c)
            p_op = c.session.param_read("COM_OF_LOSS_T", c.now)
            c_op = c.session.request_message(MSG_AUTOPILOT_VERSION, c.now)
            c.flush()
            assert p_op != c_op
            for op, typ in ((p_op, ParamResult), (c_op, CommandResult)):
                def is_op(e: CommandResult | ParamResult, op: int = op) -> bool:
                    return e.op_id == op

                r = await c.wait(CommandResult | ParamResult, is_op)  # type: ignore[arg-type]
                assert isinstance(r, typ) and r.ok

    run(body, 10.0)


def test_sequence_numbers_reordered_frames_are_late_not_lost() -> None:
    """Serial-number arithmetic on the 8-bit MAVLink seq: a frame behind the newest is late
    (reordered / duplicated), not a ~255-frame gap; a late frame fills the gap it left."""
    vehicle, ours = MavlinkCodec(1, 1), MavlinkCodec(1, 191)
    frames = [vehicle.encode(vehicle.mav.heartbeat_encode(2, 12, 0, 0, 3)) for _ in range(300)]
    order = [*range(250), 252, 250, 251, 253, 253, *range(254, 260), 265, 266]
    for i in order:
        ours.receive_datagram(frames[i])
    assert ours.counters.rx_seq_late == 3  # 250, 251 reordered; the second 253 duplicated
    assert ours.counters.rx_seq_lost == 5  # 260..264 only (the 255 → 0 wrap is no gap)
    ours.receive_datagram(frames[263])  # late, after 265 and 266 overtook it
    assert (ours.counters.rx_seq_late, ours.counters.rx_seq_lost) == (4, 4)
    ours.receive_datagram(frames[266])  # a repeat of the newest: duplicate, not loss
    assert (ours.counters.rx_seq_late, ours.counters.rx_seq_lost) == (5, 4)
    # seq 200 is 66 behind the newest (10) but was never missing: in 8 bits that is also
    # an outage of 189 frames, and counted as one
    for i in (200, 201, 202):
        ours.receive_datagram(frames[i])
    assert (ours.counters.rx_seq_late, ours.counters.rx_seq_lost) == (5, 4 + 189)


def test_reordering_when_a_latency_window_ends_is_not_loss() -> None:
    """When 200 ms latency stops, new datagrams overtake the delayed ones (UDP may reorder
    anyway). The codec used to count every overtaken frame as a ~255-frame gap: thousands
    of phantom losses with nothing lost."""
    sc = one_fault("latency", at_s=0.5, duration_s=0.5, ms=200, direction="out")

    async def body() -> None:
        async with companion(sc) as c:
            await c.until_boot(1.4)
            await c.wait(LocalPosition, since=c.mark())
            assert c.server.stats.tx_dropped_loss == 0 and c.tr.stats.rx_dropped == 0
            counters = c.session.codec.counters
            assert counters.rx_seq_late > 0  # the reordering did happen ...
            assert counters.rx_seq_lost == 0  # ... and nothing was lost

    run(body, 10.0)


def test_late_acks_for_a_retransmission_cannot_fail_the_next_op() -> None:
    """Round trip 0.6 s > the 0.5 s ACK timeout: set_mode is sent twice, the first copy's
    TEMPORARILY_REJECTED ends it, and the second copy's ACKs are still in flight. They used
    to be matched to the next set_mode(OFFBOARD) (by command id), reporting REJECTED while
    the vehicle did switch to OFFBOARD."""
    mgr = CommandManager(CommandConfig())
    first = mgr.submit(set_mode_request(pm.OFFBOARD), 0.0)
    assert [s.confirmation for s in mgr.take_sends()] == [0]
    sends, _ = mgr.poll(0.5)
    assert [s.confirmation for s in sends] == [1]  # no ACK yet: retransmitted
    acks = [CommandAckEvent(0.6, MAV_CMD_DO_SET_MODE, r, 0, 0)
            for r in (MavResult.ACCEPTED, MavResult.TEMPORARILY_REJECTED)]
    done = mgr.on_ack(acks[0], 0.6) + mgr.on_ack(acks[1], 0.6)
    assert [(r.op_id, r.outcome) for r in done] == [(first, CommandOutcome.REJECTED)]
    second = mgr.submit(set_mode_request(pm.OFFBOARD), 0.65)
    assert mgr.take_sends() == []  # held back: copy 1's ACKs are due until ~1.1 s
    for t in (1.1, 1.104):  # they arrive: dropped, not matched to the second op
        assert mgr.on_ack(CommandAckEvent(t, MAV_CMD_DO_SET_MODE, acks[1].result, 0, 0), t) == []
        assert mgr.poll(t) == ([], [])
    sends, _ = mgr.poll(1.45)
    assert [(s.op_id, s.confirmation) for s in sends] == [(second, 0)]
    assert mgr.on_ack(CommandAckEvent(1.5, MAV_CMD_DO_SET_MODE, MavResult.ACCEPTED, 0, 0),
                      1.5) == []
    hb = Heartbeat(2.0, True, pm.OFFBOARD, True, MAV_STATE_ACTIVE, 157,
                   pm.OFFBOARD.custom_mode, 2, 12)
    (r,) = mgr.on_heartbeat(hb, 2.0)
    assert (r.op_id, r.outcome) == (second, CommandOutcome.ACCEPTED)


def test_offboard_entry_over_a_slow_link_is_reported_as_it_happened() -> None:
    """The same over UDP with 300 ms latency each way: what the session reports must match
    the mode the vehicle is in."""
    sc = one_fault("latency", at_s=0.0, ms=300, direction="both")

    async def body() -> None:
        async with companion(sc) as c:
            assert c.server.fake is not None
            await ekf_ready(c)
            r, _ = await c.command(c.session.arm)
            assert r.ok
            r, _ = await c.command(lambda t: c.session.set_mode(pm.OFFBOARD, t))
            assert r.outcome is CommandOutcome.REJECTED and r.attempts == 2  # no stream yet
            c.accel_ned_mps2 = (0.0, 0.0, 0.0)
            await asyncio.sleep(0.05)
            r, _ = await c.command(lambda t: c.session.set_mode(pm.OFFBOARD, t))
            assert c.server.fake.nav_mode == pm.OFFBOARD
            assert r.ok, r

    run(body, 15.0)


# ==================================================================== one fault each
async def check_packet_loss(c: Companion, f: dict[str, Any]) -> None:
    """30 % both ways: every op still succeeds through retries; each frame the fake dropped
    is exactly one sequence-number gap in our codec."""
    await c.until_boot(f["at_s"] + 0.05)
    assert c.server.fake is not None
    names = c.server.fake.params.names[:16]
    ops: list[tuple[str, int]] = []
    for name in names:  # one frame per datagram, so losses are independent
        ops.append(("param", c.session.param_read(name, c.now)))
        c.flush()
        await asyncio.sleep(0.01)
    ops.append(("cmd", c.session.set_message_interval(MSG_ATTITUDE, 50.0, c.now)))
    c.flush()
    ops.append(("cmd", c.session.request_message(MSG_AUTOPILOT_VERSION, c.now)))
    c.flush()
    attempts = 0
    for kind, op in ops:
        def is_op(e: CommandResult | ParamResult, op: int = op) -> bool:
            return e.op_id == op

        if kind == "param":
            pr = await c.wait(ParamResult, is_op, timeout_s=12.0)
            assert pr.ok, pr
            # the vehicle's value (REAL32 on the wire)
            assert pr.value == pytest.approx(c.server.fake.params.get(pr.name), rel=1e-6)
            attempts += pr.attempts
        else:
            cr = await c.wait(CommandResult, is_op, timeout_s=12.0)
            assert cr.ok and cr.result is MavResult.ACCEPTED, cr
            attempts += cr.attempts
    # a round trip survives with p = 0.7² = 0.49: all 18 on the first try has p ≈ 3e-6
    assert attempts > len(ops)
    st = c.server.stats
    assert st.rx_dropped_loss > 0 and st.tx_dropped_loss > 0

    # after the window, with a frame received since: gaps == drops (nothing else lost)
    await c.until_boot(f["at_s"] + f["duration_s"] + 0.1)
    await c.wait(LocalPosition, since=c.mark())
    assert c.tr.stats.rx_dropped == 0
    assert c.session.codec.counters.rx_seq_lost == st.tx_dropped_loss
    assert st.tx_dropped_cut == 0


async def check_latency(c: Companion, f: dict[str, Any]) -> None:
    """200 ms each way: commands and params still succeed (round trip ≥ 400 ms), positions
    arrive ≥ 200 ms after the vehicle stamped them, and the link is never declared lost."""
    assert c.server.fake is not None
    lat_s = f["ms"] / 1000.0
    await c.until_boot(f["at_s"] + 0.3)  # positions sent before the fault have arrived

    r, t0 = await c.command(c.session.arm)
    assert r.ok and c.state.armed
    assert r.t_s - t0 >= 2 * lat_s  # confirmed by a HEARTBEAT sent after the command arrived
    pr_t0 = c.now
    pr = await c.param_read("COM_OF_LOSS_T")
    assert pr.ok and pr.t_s - pr_t0 >= 2 * lat_s
    r, t0 = await c.command(c.session.disarm)
    assert r.ok and not c.state.armed and r.t_s - t0 >= 2 * lat_s

    def delay_s(e: LocalPosition) -> float:
        return c.boot_t(e.t_s) - e.time_boot_ms / 1000.0

    lps = c.of_type(LocalPosition)
    before = [delay_s(e) for e in lps if e.time_boot_ms / 1000.0 < f["at_s"] - 0.05]
    during = [delay_s(e) for e in lps if e.time_boot_ms / 1000.0 >= f["at_s"]]
    assert before and len(during) > 10
    assert min(during) >= lat_s - 1e-3  # ms stamps truncate, so the delay only looks longer
    assert min(before) < lat_s  # the delay is the fault's, not the link's
    assert statistics.median(during) > statistics.median(before) + 0.5 * lat_s
    assert not c.of_type(LinkLost) and c.state.link_up


async def check_link_cut(c: Companion, f: dict[str, Any]) -> None:
    """Nothing crosses: a param read times out, LinkLost (link_timeout_s) then LinkRegained
    with the outage, and the same read succeeds afterwards."""
    at, dur = f["at_s"], f["duration_s"]
    timeout_s = c.session.config.link_timeout_s
    assert dur > timeout_s + 0.5  # the cut outlasts the liveness timeout
    await c.until_boot(at + 0.1)
    pr = await c.param_read("COM_OF_LOSS_T")
    assert pr.outcome is CommandOutcome.TIMEOUT and pr.attempts == 3
    lost = await c.wait(LinkLost, timeout_s=dur + 1.0)
    assert not c.state.link_up and not c.session.link_up
    assert c.boot_t(lost.last_heartbeat_t_s) <= at + 0.05  # the last one before the cut
    assert lost.t_s - lost.last_heartbeat_t_s > timeout_s
    assert c.boot_t(lost.t_s) < at + dur  # detected during the cut
    i_lost = c.events.index(lost)
    regained = await c.wait(LinkRegained, since=i_lost, timeout_s=dur + 2.0)
    assert c.boot_t(regained.t_s) >= at + dur
    assert regained.outage_s >= dur - 0.05 and c.state.link_up
    assert len(c.of_type(LinkLost)) == 1 and c.session.stats.link_losses == 1
    silent = [e for e in c.of_type(LocalPosition)
              if at + 0.05 < c.boot_t(e.t_s) < at + dur]
    assert silent == []
    pr = await c.param_read("COM_OF_LOSS_T")
    assert pr.ok and pr.value == 1.0


async def check_pose_stream_stop(c: Companion, f: dict[str, Any]) -> None:
    """LOCAL_POSITION_NED and ODOMETRY stop for the window while ESTIMATOR_STATUS still
    reports a good position: the companion can tell a stopped stream from a bad estimate."""
    at, dur = f["at_s"], f["duration_s"]
    await c.until_boot(at + 0.5)
    assert not c.state.position_fresh(c.now, 0.1)
    assert c.state.pos_ned_m is not None  # the last value is kept, it just goes stale
    await c.until_boot(at + dur + 0.3)
    lps = c.of_type(LocalPosition)
    assert any(e.time_boot_ms / 1000.0 < at for e in lps)
    assert any(e.time_boot_ms / 1000.0 >= at + dur for e in lps)  # the stream came back
    assert not [e for e in lps if at <= e.time_boot_ms / 1000.0 < at + dur]
    assert not [e for e in c.of_type(Odometry) if at <= e.time_usec / 1e6 < at + dur]
    arrivals = [c.boot_t(e.t_s) for e in lps]
    assert max(b - a for a, b in itertools.pairwise(arrivals)) >= dur - 0.1
    est = [e for e in c.of_type(EstimatorStatus) if at < c.boot_t(e.t_s) < at + dur]
    assert est and all(POSITION_OK in e.flags for e in est)
    assert c.state.position_fresh(c.now, 0.1)


async def check_obstacle_stream_stop(c: Companion, f: dict[str, Any]) -> None:
    """STT_OBSTACLE stops for the window (the obstacle source died) while the pose streams
    go on; it resumes afterwards."""
    at, dur = f["at_s"], f["duration_s"]
    await c.until_boot(at + dur + 0.3)
    arrivals = [c.boot_t(e.t_s) for e in c.of_type(ObstacleReport)
                if e.source == "STT_OBSTACLE"]
    assert any(t < at for t in arrivals) and any(t >= at + dur for t in arrivals)
    assert not [t for t in arrivals if at + 0.05 < t < at + dur]
    assert [e for e in c.of_type(LocalPosition) if at < c.boot_t(e.t_s) < at + dur]
    assert c.server.fake is not None
    assert c.server.fake.counters["obstacle_reports_suppressed"] >= 0.9 * dur * 20.0


async def check_position_jump(c: Companion, f: dict[str, Any]) -> None:
    """One EKF reset: ODOMETRY.reset_counter + 1 → EkfReset, and the estimate moved by the
    offset (the vehicle itself sits disarmed on the ground)."""
    offset = f["offset_m"]
    reset = await c.wait(EkfReset, timeout_s=f["at_s"] + 2.0)
    assert reset.resets == 1 and reset.reset_counter == (reset.previous_counter + 1) % 256
    assert c.boot_t(reset.t_s) >= f["at_s"]
    i = c.events.index(reset)
    odoms_before = [e for e in c.events[:i] if isinstance(e, Odometry)]
    old, new = odoms_before[-2], odoms_before[-1]  # new: the one that carried the counter
    assert old.reset_counter == reset.previous_counter and new.reset_counter == reset.reset_counter
    for k in range(3):
        assert new.pos_m[k] - old.pos_m[k] == pytest.approx(offset[k], abs=0.02)
    lp = await c.wait(LocalPosition, since=i)
    lp_old = [e for e in c.of_type(LocalPosition) if e.t_s <= old.t_s][-1]
    for k in range(3):
        assert lp.pos_ned_m[k] - lp_old.pos_ned_m[k] == pytest.approx(offset[k], abs=0.02)
    assert c.state.ekf_reset_count == 1 and c.state.ekf_reset_t_s == reset.t_s
    await asyncio.sleep(0.3)
    assert len(c.of_type(EkfReset)) == 1  # one-shot: later ODOMETRY keeps the new counter


async def check_estimator_invalid(c: Companion, f: dict[str, Any]) -> None:
    """ESTIMATOR_STATUS loses the position flags, positions stop, SYS_STATUS GPS unhealthy,
    arming refused; all recover after the window."""
    at, dur = f["at_s"], f["duration_s"]
    await ekf_ready(c)  # before it, ESTIMATOR_STATUS has no position flags either (booting)
    bad = await c.wait(EstimatorStatus, lambda e: POSITION_OK not in e.flags,
                       since=c.mark(), timeout_s=at + 2.0)
    assert at <= c.boot_t(bad.t_s) < at + dur + 0.05
    assert EstimatorFlags.ATTITUDE in bad.flags and c.state.estimator_flags == bad.flags
    ss = await c.wait(SysStatus, since=c.events.index(bad))
    assert not ss.sensors_health & S_GPS
    r, _ = await c.command(c.session.arm)
    assert r.outcome is CommandOutcome.REJECTED and r.result is MavResult.TEMPORARILY_REJECTED
    assert not c.state.armed
    good = await c.wait(EstimatorStatus, lambda e: POSITION_OK in e.flags,
                        since=c.events.index(bad), timeout_s=dur + 2.0)
    assert c.boot_t(good.t_s) >= at + dur
    lps = c.of_type(LocalPosition)
    assert not [e for e in lps if at <= e.time_boot_ms / 1000.0 < at + dur]
    await c.wait(LocalPosition, since=c.events.index(good))


async def check_battery_low(c: Companion, f: dict[str, Any]) -> None:
    """SYS_STATUS battery values and health bit, a warning STATUSTEXT, arming refused."""
    first = await c.wait(SysStatus, timeout_s=2.0)
    assert first.remaining_pct is not None and first.remaining_pct > 50
    assert first.sensors_health & S_BATTERY
    low = await c.wait(SysStatus, lambda e: e.remaining_pct == f["remaining_percent"],
                       timeout_s=f["at_s"] + 2.0)
    assert c.boot_t(low.t_s) >= f["at_s"]
    assert low.voltage_v == pytest.approx(f["voltage_v"], abs=1e-3)
    assert low.sensors_present & S_BATTERY and not low.sensors_health & S_BATTERY
    assert c.state.battery_remaining_pct == f["remaining_percent"]
    txt = await c.wait(StatusText, lambda e: "battery" in e.text.lower())
    assert txt.severity == MAV_SEVERITY_WARNING
    r, _ = await c.command(c.session.arm)
    assert r.outcome is CommandOutcome.REJECTED and r.result is MavResult.TEMPORARILY_REJECTED


async def check_pilot_mode_change(c: Companion, f: dict[str, Any]) -> None:
    """In OFFBOARD, armed, streaming: the pilot flips to Position. HEARTBEAT shows POSCTL (an
    intended mode, so ACTIVE, not a failsafe) while our setpoints keep being accepted.

    The scenario schedules the takeover far in the future; once the setup is confirmed it
    is moved to 0.2 s from now, so a slow setup (a loaded machine) cannot race it: the test
    used to fail with "setup too slow for the fault time" when setup took > 2 s of wall clock.
    """
    fake = c.server.fake
    assert fake is not None
    c.accel_ned_mps2 = (0.0, 0.0, -1.0)
    await ekf_ready(c)
    # both at once (PX4 takes them in order: OFFBOARD while disarmed, then arm in OFFBOARD
    # with a stream), so one HEARTBEAT confirms both
    mode_op = c.session.set_mode(pm.OFFBOARD, c.now)
    arm_op = c.session.arm(c.now)
    c.flush()
    for op in (mode_op, arm_op):
        r = await c.wait(CommandResult, lambda e, op=op: e.op_id == op)  # type: ignore[misc]
        assert r.ok, r
    assert c.state.mode == pm.OFFBOARD and c.state.armed
    (scheduled,) = fake.faults.faults
    assert scheduled.kind == "pilot_mode_change" and c.boot_t() < scheduled.at_s
    at = c.boot_t() + 0.2
    f = {**f, "at_s": at}
    fake.faults = FaultSchedule([dataclasses.replace(scheduled, at_s=at)])
    hb = await c.wait(Heartbeat, lambda e: e.mode != pm.OFFBOARD, since=c.mark(),
                      timeout_s=f["at_s"] + 2.0)
    assert hb.mode == pm.POSCTL and hb.armed and c.boot_t(hb.t_s) >= f["at_s"]
    assert hb.system_status == MAV_STATE_ACTIVE
    accepted = c.server.fake.counters["setpoint_accepted"]
    hb2 = await c.wait(Heartbeat, since=c.events.index(hb) + 1)
    assert hb2.mode == pm.POSCTL and c.state.mode == pm.POSCTL  # the stream does not undo it
    assert c.accel_ned_mps2 is not None
    assert c.server.fake.counters["setpoint_accepted"] > accepted + 10
    txt = await c.wait(StatusText, lambda e: "pilot" in e.text.lower())
    assert txt.severity == MAV_SEVERITY_WARNING
    ss = await c.wait(SysStatus, lambda e: bool(e.sensors_present & S_RC))
    assert c.boot_t(ss.t_s) >= f["at_s"]


async def check_arming_denied(c: Companion, f: dict[str, Any]) -> None:
    """arm() → REJECTED TEMPORARILY_REJECTED on the first ACK (no retry), a critical
    STATUSTEXT, SYS_STATUS pre-arm unhealthy; arming works once the window has passed."""
    await ekf_ready(c)
    m = c.mark()
    r, _ = await c.command(c.session.arm)
    assert r.outcome is CommandOutcome.REJECTED and r.result is MavResult.TEMPORARILY_REJECTED
    assert r.attempts == 1 and not c.state.armed
    txt = await c.wait(StatusText, lambda e: "arming denied" in e.text.lower(), since=m)
    assert txt.severity == MAV_SEVERITY_CRITICAL
    ss = await c.wait(SysStatus, since=c.mark())
    assert not ss.sensors_health & S_PREARM
    await c.until_boot(f["at_s"] + f["duration_s"] + 0.05)
    ss = await c.wait(SysStatus, since=c.mark())
    assert ss.sensors_health & S_PREARM
    r, _ = await c.command(c.session.arm)
    assert r.ok and c.state.armed
    r, _ = await c.command(c.session.disarm)
    assert r.ok and not c.state.armed


async def check_offboard_denied(c: Companion, f: dict[str, Any]) -> None:
    """Armed and streaming, set_mode(OFFBOARD) fails on Commander's (second) ACK; it is
    accepted once the window has passed."""
    c.accel_ned_mps2 = (0.0, 0.0, 0.0)  # proof of life; with the hover bias it stays down
    await ekf_ready(c)
    r, _ = await c.command(c.session.arm)
    assert r.ok
    m = c.mark()
    r, _ = await c.command(lambda t: c.session.set_mode(pm.OFFBOARD, t))
    assert r.outcome is CommandOutcome.REJECTED and r.result is MavResult.TEMPORARILY_REJECTED
    acks = [a.result for a in c.of_type(CommandAckEvent, m) if a.command == MAV_CMD_DO_SET_MODE]
    assert acks == [MavResult.ACCEPTED, MavResult.TEMPORARILY_REJECTED]
    hb = await c.wait(Heartbeat, since=c.mark())
    assert hb.mode == pm.AUTO_LOITER and hb.armed
    await c.until_boot(f["at_s"] + f["duration_s"] + 0.05)
    r, _ = await c.command(lambda t: c.session.set_mode(pm.OFFBOARD, t))
    assert r.ok and c.state.mode == pm.OFFBOARD


Check = Callable[[Companion, dict[str, Any]], Awaitable[None]]
# kind → (fault spec, session config, check, slow?)
CASES: dict[str, tuple[dict[str, Any], SessionConfig | None, Check, bool]] = {
    "packet_loss": (
        {"at_s": FAULT_AT_S, "duration_s": 3.0, "percent": 30, "direction": "both"},
        # 10 tries × 0.5 s outlast the 3 s window, so every op ends ACCEPTED
        SessionConfig(commands=CommandConfig(tries=10, param_tries=10)),
        check_packet_loss, False),
    "latency": ({"at_s": FAULT_AT_S, "ms": 200, "direction": "both"}, None, check_latency,
                False),
    # link_timeout_s 1.5 s instead of 3 s keeps the cut short; the rule is the same
    "link_cut": ({"at_s": FAULT_AT_S, "duration_s": 2.5}, SessionConfig(link_timeout_s=1.5),
                 check_link_cut, False),
    "pose_stream_stop": ({"at_s": FAULT_AT_S, "duration_s": 1.5}, None,
                         check_pose_stream_stop, False),
    "obstacle_stream_stop": ({"at_s": FAULT_AT_S, "duration_s": 1.0}, None,
                             check_obstacle_stream_stop, False),
    "position_jump": ({"at_s": FAULT_AT_S, "offset_m": [1.5, -0.5, 0.0]}, None,
                      check_position_jump, False),
    "estimator_invalid": ({"at_s": FAULT_AT_S, "duration_s": 1.5}, None,
                          check_estimator_invalid, False),
    "battery_low": ({"at_s": FAULT_AT_S, "remaining_percent": 12, "voltage_v": 14.0}, None,
                    check_battery_low, False),
    # far in the future: the check moves it to just after its setup (no wall-clock race)
    "pilot_mode_change": ({"at_s": 600.0}, None, check_pilot_mode_change, False),
    "arming_denied": ({"at_s": 0.0, "duration_s": 1.5}, None, check_arming_denied, False),
    "offboard_denied": ({"at_s": 0.0, "duration_s": 2.0}, None, check_offboard_denied, False),
}


def test_every_fault_kind_has_a_udp_case() -> None:
    """Each fault kind runs over UDP: a case here, or an end-to-end test (the app against the
    fake over UDP, tests/runtime/test_e2e_*.py) that injects it by its ``--fault`` spec."""
    assert set(CASES) <= set(FAULT_KINDS)
    e2e = "".join(p.read_text() for p in
                  (Path(__file__).resolve().parents[1] / "runtime").glob("test_e2e_*.py"))
    missing = [k for k in FAULT_KINDS if k not in CASES
               and f"{k.replace('_', '-')}@" not in e2e and f"{k}@" not in e2e]
    assert missing == [], f"fault kinds never injected over UDP: {missing}"


@pytest.mark.parametrize(
    "kind",
    [pytest.param(k, marks=[pytest.mark.slow] if CASES[k][3] else []) for k in CASES],
)
def test_fault_over_udp(kind: str) -> None:
    spec, session_config, check, _ = CASES[kind]

    async def body() -> None:
        async with companion(one_fault(kind, **spec), session_config) as c:
            await check(c, spec)
            assert not [e for e in c.events if type(e).__name__ == "BadData"]
            assert all(math.isfinite(e.t_s) for e in c.events)

    run(body, 25.0)
