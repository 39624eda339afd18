"""Hostile MAVLink into the running app (issue 18, "Hostile input" and "Security"): the app
flying tests/runtime/data/short.yaml against the fake PX4 over real UDP on 127.0.0.1 (virtual
clock) while an attacker's socket on 127.0.0.1 sends datagrams to the app's port.

Which senders the app accepts: its ``udpout`` link takes datagrams from ANY address (as
pymavlink's udpout; docs/link.md), so the filter is MAVLink's: telemetry and replies only from
the configured autopilot (sysid, compid), obstacles only from ``obstacles.mavlink.sources``,
our own ids are echoes. An attacker that forges the autopilot's ids is stopped only by signing;
here such frames carry absurd values (NaN poses, stamps going back) and must be dropped.

Accounting: the app's ``MavlinkSession._receive`` (one datagram: decode + dispatch) is wrapped
to measure, per datagram, how the drop counters moved (``Ledger``). Every hostile datagram must
be either dropped (≥ 1 drop counted, nothing accepted) or, for the one class that is valid by
design (obstacles from a configured source), accepted; and the summary's ``drops.total`` must
equal the sum over every datagram, hostile and genuine.
"""

from __future__ import annotations

import asyncio
import collections
import math
import random
import socket
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from stt_offboard.link import px4_modes
from stt_offboard.link.codec import MavlinkCodec
from stt_offboard.link.commands import set_mode_request
from stt_offboard.mission.loader import load_mission

N_FUZZ = 100_000
BATCH = 200  # datagrams per burst
BATCH_PERIOD_S = 0.01  # 500 bursts: 5 s of the 6 s leg
OURS = (1, 191)
AUTOPILOT = (1, 1)
PERCEPTION = ((1, 197), (2, 197))  # the configured obstacle sources
MSG_LOCAL_POSITION_NED = 32
# Drop counters: codec (bad bytes, pre-filtered ids), session, tracker. "accepted" is derived.
DROP_KEYS = ("codec_bad", "codec_filtered", "not_from_target", "echo", "unhandled",
             "obstacles_rejected", "pose_rejected", "pose_out_of_order")
RESULT_KEYS = ("success", "reached", "failsafe", "final_mode", "landed", "collisions",
               "tube_exits", "certificate_violations")


# ====================================================================== plumbing
def _snap(session: Any) -> tuple[int, ...]:
    c, st, tr = session.codec.counters, session.stats, session.tracker
    return (c.rx_messages, c.rx_bad, c.rx_filtered, st.rx_ignored, st.rx_echo,
            st.rx_unhandled, st.obstacles_rejected, tr.rejected, tr.out_of_order)


class Ledger:
    """Per-datagram fate inside the app: wraps ``session._receive`` (instance attribute; the
    session itself is unchanged). Hostile datagrams are recognised by their bytes."""

    def __init__(self) -> None:
        self.pending: dict[bytes, collections.deque[str]] = collections.defaultdict(
            collections.deque)
        self.sent: collections.Counter[str] = collections.Counter()
        # class -> Counter of (drops, accepted) outcomes; "genuine" is everything else
        self.fates: dict[str, collections.Counter[tuple[int, int]]] = collections.defaultdict(
            collections.Counter)
        self.drops_by_class: dict[str, collections.Counter[str]] = collections.defaultdict(
            collections.Counter)
        self.total_drops = 0
        self.recent_poses: collections.deque[tuple[float, bytes]] = collections.deque(
            maxlen=64)

    def expect(self, cls: str, data: bytes) -> bytes:
        self.pending[data].append(cls)
        self.sent[cls] += 1
        return data

    def attach(self, session: Any) -> None:
        # a fate per datagram needs the one-by-one path; the batched path gives the same
        # events and counters (tests/link/test_batch_receive.py)
        session.codec.batch_min_datagrams = 10**9
        orig = session._receive

        def receive(data: bytes, now_s: float, datagram: bool) -> None:
            q = self.pending.get(data)
            cls = q.popleft() if q else "genuine"
            if q is not None and not q:
                del self.pending[data]
            before = _snap(session)
            orig(data, now_s, datagram)
            d = [a - b for a, b in zip(_snap(session), before, strict=True)]
            drops = d[1:]
            n_drop = sum(drops)
            self.total_drops += n_drop
            accepted = d[0] - sum(drops[2:])  # decoded frames not dropped by session/tracker
            self.fates[cls][(min(n_drop, 1), accepted)] += 1
            for k, v in zip(DROP_KEYS, drops, strict=True):
                if v:
                    self.drops_by_class[cls][k] += v
            if cls == "genuine" and len(data) > 9 and data[0] == 0xFD and (
                    data[7] | data[8] << 8 | data[9] << 16) == MSG_LOCAL_POSITION_NED:
                self.recent_poses.append((now_s, data))

        session._receive = receive


class Attacker:
    """A UDP socket on 127.0.0.1 sending raw datagrams to the app's link."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.to: tuple[str, int] | None = None

    def send(self, datagrams: list[bytes]) -> None:
        assert self.to is not None
        for d in datagrams:
            self.sock.sendto(d, self.to)

    def close(self) -> None:
        self.sock.close()


class Wire:
    """What reached the fake PX4: every SET_POSITION_TARGET_LOCAL_NED / SET_ATTITUDE_TARGET
    (source ids and fields), by wrapping ``fake.receive`` like conftest's FakeTap."""

    def __init__(self, fake: Any) -> None:
        self.setpoints: list[tuple[int, int, int, tuple[float, ...]]] = []
        self.attitude_targets = 0
        recv = fake.receive

        def receive(msg: Any, now_s: float) -> None:
            t = msg.get_type() if hasattr(msg, "get_type") else ""
            if t == "SET_POSITION_TARGET_LOCAL_NED":
                self.setpoints.append((msg.get_srcSystem(), msg.get_srcComponent(),
                                       int(msg.type_mask), tuple(float(v) for v in (
                                           msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz,
                                           msg.afx, msg.afy, msg.afz, msg.yaw, msg.yaw_rate))))
            elif t == "SET_ATTITUDE_TARGET":
                self.attitude_targets += 1
            recv(msg, now_s)

        fake.receive = receive

    def check(self, limits: Any) -> None:
        """All ours, all finite, accelerations within the profile's limits (float32 slack)."""
        assert self.setpoints and self.attitude_targets == 0
        assert {(s, c) for s, c, _, _ in self.setpoints} == {OURS}
        eps = 1e-5
        for _, _, mask, v in self.setpoints:
            assert all(math.isfinite(x) for x in v), v
            if not mask & 0x1C0:  # acceleration fields used
                afx, afy, afz = v[6:9]
                assert math.hypot(afx, afy) <= limits.accel_max_xy_mps2 + eps, v
                assert -limits.accel_max_up_mps2 - eps <= afz <= limits.accel_max_down_mps2 + eps


def _fly(e2e: Any, mission: Any, ledger: Ledger,
         inject: Callable[[Any, Any, Attacker, asyncio.Event], Any],
         stop_on_failsafe: bool = False) -> tuple[Any, Wire]:
    """Fly with the ledger attached at the app's "start" event and ``inject`` running as the
    ``during`` task (it gets an asyncio.Event set at the leg's start). ``stop_on_failsafe``:
    a SIGINT 1 s after FAILSAFE (a yielding app otherwise waits for the pilot for ever)."""
    box: dict[str, Any] = {}

    def on_event(app: Any, t_s: float, kind: str, fields: dict[str, Any]) -> None:
        if stop_on_failsafe and kind == "state" and fields.get("state") == "FAILSAFE":
            asyncio.get_running_loop().call_later(1.0, app.request_stop, "SIGINT")
        if kind == "start":
            ledger.attach(app.run_state.session)
        if "leg" not in box:
            return
        if app.run_state.link is not None:
            box["linked"].set()
        if kind == "leg_start":
            box["leg"].set()

    async def during(app: Any, server: Any, tap: Any) -> Any:
        box["wire"] = Wire(server.fake)
        box["leg"], box["linked"] = asyncio.Event(), asyncio.Event()
        attacker = Attacker()
        try:
            await box["linked"].wait()  # the first event after the app's link opened
            attacker.to = ("127.0.0.1", app.run_state.link.local_address[1])
            return await inject(app, server, attacker, box["leg"])
        finally:
            attacker.close()

    flight = e2e.fly(mission, during=during, on_event=on_event)
    return flight, box["wire"]


def _same_outcome(flight: Any, nominal: Any) -> None:
    r, n = flight.result, nominal.result
    assert {k: r[k] for k in RESULT_KEYS} == {k: n[k] for k in RESULT_KEYS}, r["reason"]
    assert r["truth"]["mode"] == n["truth"]["mode"]
    assert [c for _, c in flight.commands()] == [c for _, c in nominal.commands()]


def _logged_drops(flight: Any, ledger: Ledger) -> dict[str, Any]:
    """The flight log's summary carries the drop counters, and they add up to the ledger."""
    drops = flight.log.summary["drops"]
    assert drops == flight.result["drops"]
    assert drops["total"] == ledger.total_drops
    assert drops["transport_queue"] == drops["transport_truncated"] == 0
    assert drops["kernel"] in (0, None)
    assert not ledger.pending, "hostile datagrams that never reached the session"
    return drops


# ====================================================================== hostile frames
class Forge:
    """Valid frames from any (sysid, compid): one codec per source, MAVLink 2 or 1."""

    def __init__(self) -> None:
        self._codecs: dict[tuple[int, int], MavlinkCodec] = {}

    def codec(self, src: tuple[int, int]) -> MavlinkCodec:
        if src not in self._codecs:
            self._codecs[src] = MavlinkCodec(*src)
        return self._codecs[src]

    def frame(self, src: tuple[int, int], build: Callable[[Any], Any], v1: bool = False) -> bytes:
        c = self.codec(src)
        msg = build(c.mav)
        if v1:
            data = bytes(msg.pack(c.mav, force_mavlink1=True))
            c.mav.seq = (c.mav.seq + 1) % 256
            return data
        return c.encode(msg)


def _heartbeat_posctl(m: Any) -> Any:
    # a quadrotor PX4 in POSCTL, disarmed: "the vehicle" if it were believed
    return m.heartbeat_encode(2, 12, 1, px4_modes.POSCTL.custom_mode, 4)


def _far_pose(m: Any) -> Any:
    return m.local_position_ned_encode(1, 500.0, -300.0, -50.0, 9.0, 9.0, 0.0)


def _acks_denied(m: Any) -> list[Any]:
    # DENIED for arm, set mode, takeoff, land, addressed to us
    return [m.command_ack_encode(c, 2, 0, 0, OURS[0], OURS[1]) for c in (400, 176, 22, 21)]


def _gcs_setpoints(m: Any) -> list[Any]:
    return [
        m.set_position_target_local_ned_encode(0, 1, 1, 1, 3135, 0, 0, 0, 0, 0, 0,
                                               30.0, 30.0, -30.0, 0, 0),
        m.set_position_target_local_ned_encode(0, 1, 1, 1, 3576, 100.0, 100.0, -100.0, 0, 0,
                                               0, 0, 0, 0, 0, 0),
        m.set_attitude_target_encode(0, 1, 1, 0, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 1.0),
    ]


def _spoof_corpus(forge: Forge) -> list[tuple[str, bytes]]:
    """Valid messages from systems that are not the autopilot (and our own ids: echoes)."""
    out: list[tuple[str, bytes]] = []
    for src in ((2, 1), (1, 2), (255, 190), OURS):
        for v1 in (False, True):
            out.append(("spoof_heartbeat", forge.frame(src, _heartbeat_posctl, v1)))
            out.append(("spoof_pose", forge.frame(src, _far_pose, v1)))
            for ack in _acks_denied(forge.codec(src).mav):
                out.append(("spoof_ack", forge.frame(src, lambda m, a=ack: a, v1)))
    for sp in _gcs_setpoints(forge.codec((255, 190)).mav):
        out.append(("gcs_setpoint", forge.frame((255, 190), lambda m, s=sp: s)))
    return out


def _absurd_pose(rng: random.Random, forge: Forge) -> bytes:
    bad = rng.choice((math.nan, math.inf, -math.inf, 3e38, 2e5))
    i = rng.randrange(6)
    vals = [0.0, 3.0, -1.5, 0.0, 0.5, 0.0]
    vals[i] = bad
    return forge.frame(AUTOPILOT, lambda m: m.local_position_ned_encode(
        rng.randrange(2**32), *vals), rng.random() < 0.3)


def _absurd_attitude(rng: random.Random, forge: Forge) -> bytes:
    return forge.frame(AUTOPILOT, lambda m: m.attitude_encode(
        rng.randrange(2**32), rng.choice((math.nan, math.inf, 1e9)), 0.0, 0.0, 0, 0, 0))


def _bad_obstacle(rng: random.Random, forge: Forge) -> bytes:
    nan = math.nan
    x, y, z, r = 30.0, 30.0, -2.0, 0.5
    which = rng.randrange(5)
    if which == 0:
        r = -rng.uniform(0.1, 10.0)
    elif which == 1:
        r = nan
    elif which == 2:
        x = nan
    elif which == 3:
        y = math.inf
    else:
        r = 2e4
    return forge.frame(rng.choice(PERCEPTION), lambda m: m.stt_obstacle_encode(
        0, x, y, z, 0, 0, 0, r, 0, nan, rng.randrange(5), 1, 0))


def _good_obstacle(src: tuple[int, int], forge: Forge, oid: int, t_us: int) -> bytes:
    """Valid, far away (40 m east of the leg), the same ids from both configured sources."""
    east = 40.0 if src == PERCEPTION[0] else -40.0
    return forge.frame(src, lambda m: m.stt_obstacle_encode(
        t_us, 0.0, east, -1.5, 0, 0, 0, 0.5, 0, math.nan, oid, 1, 0))


def _mutate(rng: random.Random, frame: bytes) -> tuple[str, bytes]:
    b = bytearray(frame)
    op = rng.randrange(4)
    if op == 0:
        bits = rng.sample(range(8 * len(b)), rng.randint(1, 3))  # distinct: never a no-op
        for bit in bits:  # X.25 detects every error of up to 3 bits
            b[bit // 8] ^= 1 << (bit % 8)
        return "bitflip", bytes(b)
    if op == 1:
        return "truncated", bytes(b[: rng.randrange(1, len(b))])
    if op == 2:
        b[-1] ^= rng.randrange(1, 256)
        return "bad_crc", bytes(b)
    n = b[1]
    b[1] = rng.choice([v for v in range(256) if v != n])
    return "bad_length", bytes(b)


def _fuzz_datagram(rng: random.Random, forge: Forge, valid: list[bytes],
                   spoof: list[tuple[str, bytes]]) -> tuple[str, bytes]:
    k = rng.random()
    if k < 0.15:
        return "random", rng.randbytes(rng.randint(1, 300))
    if k < 0.20:
        return "random_markers", b"".join(
            rng.choice((b"\xfd", b"\xfe")) + rng.randbytes(rng.randint(0, 30)) for _ in range(4))
    if k < 0.65:
        return _mutate(rng, rng.choice(valid))
    if k < 0.80:
        return rng.choice(spoof)
    if k < 0.88:
        return "absurd_pose", _absurd_pose(rng, forge)
    if k < 0.92:
        return "absurd_attitude", _absurd_attitude(rng, forge)
    return "bad_obstacle", _bad_obstacle(rng, forge)


def _valid_corpus(forge: Forge) -> list[bytes]:
    """Well-formed frames to mutate, MAVLink 2 and 1, from the autopilot and others."""
    out = []
    for src in (AUTOPILOT, (2, 1), PERCEPTION[0]):
        for v1 in (False, True):
            out.append(forge.frame(src, _heartbeat_posctl, v1))
            out.append(forge.frame(src, _far_pose, v1))
            out.append(forge.frame(src, lambda m: m.command_ack_encode(176, 0), v1))
            out.append(forge.frame(src, lambda m: m.statustext_encode(6, b"hostile"), v1))
            out.append(forge.frame(src, lambda m: m.attitude_encode(1, 0.1, 0.1, 0.1, 0, 0, 0),
                                   v1))
        out.append(forge.frame(src, lambda m: m.stt_obstacle_encode(
            0, 0.0, 0.5, -1.5, 0, 0, 0, 0.5, 0, math.nan, 3, 1, 0)))
    return out


def _hostile_mission(tmp_path: Path, e2e: Any) -> Any:
    """short.yaml with the two perception sources configured (obstacles only from them)."""
    doc = yaml.safe_load(e2e.SHORT.read_text())
    doc["obstacles"] = {"mavlink": {"sources": [list(s) for s in PERCEPTION]}}
    path = tmp_path / "short_hostile.yaml"
    path.write_text(yaml.safe_dump(doc))
    return load_mission(str(path))


# ====================================================================== tests
@pytest.mark.slow  # ~10 s: 10^5 datagrams through the running app
def test_fuzz_10e5_hostile_datagrams_during_the_leg(e2e: Any, short_nominal: Any,
                                                    tmp_path: Path) -> None:
    """10^5 random, mutated, spoofed and absurd datagrams during the leg: no exception escapes,
    the mission flies as the nominal one, every hostile datagram is dropped and counted (or,
    valid obstacles from the configured sources, accepted), the counts are in the flight log,
    and every setpoint on the wire is ours, finite and within the profile's limits."""
    rng = random.Random(18_2026)
    forge = Forge()
    valid, spoof = _valid_corpus(forge), _spoof_corpus(forge)
    ledger = Ledger()
    mission = _hostile_mission(tmp_path, e2e)
    max_obstacles = {"n": 0}

    async def inject(app: Any, server: Any, attacker: Attacker, leg: asyncio.Event) -> None:
        await leg.wait()
        await asyncio.sleep(0.2)
        loop = asyncio.get_running_loop()
        sent = 0
        k = 0
        while app.run_state.stream == "leg":
            batch: list[bytes] = []
            if sent < N_FUZZ:
                for _ in range(min(BATCH, N_FUZZ - sent)):
                    cls, data = _fuzz_datagram(rng, forge, valid, spoof)
                    batch.append(ledger.expect(cls, data))
                now = loop.time()
                old = [d for t, d in ledger.recent_poses if 0.2 <= now - t <= 0.8]
                if old:  # a genuine pose replayed 0.2-0.8 s late (its stamp goes back)
                    batch.append(ledger.expect("replayed_pose", rng.choice(old)))
                sent += len(batch)
            t_us = int(loop.time() * 1e6)
            for src in PERCEPTION:  # the obstacle sources' own (valid) stream, ids 0 and 1
                for oid in (0, 1):
                    batch.append(ledger.expect("obstacle_ok",
                                               _good_obstacle(src, forge, oid, t_us)))
            attacker.send(batch)
            k += 1
            await asyncio.sleep(BATCH_PERIOD_S)
            max_obstacles["n"] = max(max_obstacles["n"], len(app.run_state.table))

    flight, wire = _fly(e2e, mission, ledger, inject)
    r = flight.result
    assert r["reason"] and not r["reason"].startswith("crash"), r["reason"]
    _same_outcome(flight, short_nominal)
    hostile = {c: n for c, n in ledger.sent.items()}
    assert sum(n for c, n in hostile.items() if c != "obstacle_ok") >= N_FUZZ
    # every hostile datagram: dropped and counted, nothing accepted ...
    for cls, fates in ledger.fates.items():
        if cls in ("genuine", "obstacle_ok"):
            continue
        assert dict(fates) == {(1, 0): hostile[cls]}, (cls, dict(fates))
    # ... except the configured sources' valid obstacles: accepted, each one ball
    assert dict(ledger.fates["obstacle_ok"]) == {(0, 1): hostile["obstacle_ok"]}
    # ids 0 and 1 of two sources are four balls, not two that jump 80 m every datagram
    assert max_obstacles["n"] == 4
    assert flight.app.run_state.session.stats.obstacle_ids_remapped == 2
    # which counter each class lands in
    by = ledger.drops_by_class
    assert set(by["spoof_heartbeat"]) <= {"not_from_target", "echo"}
    assert set(by["spoof_ack"]) <= {"not_from_target", "echo"}
    assert set(by["gcs_setpoint"]) == {"codec_filtered"}
    assert set(by["absurd_pose"]) == {"pose_rejected"}
    assert set(by["absurd_attitude"]) == {"pose_rejected"}
    assert set(by["bad_obstacle"]) == {"obstacles_rejected"}
    assert set(by["replayed_pose"]) == {"pose_out_of_order"}
    for cls in ("bitflip", "truncated", "bad_crc", "bad_length", "random"):
        assert by[cls]["codec_bad"] > 0
    drops = _logged_drops(flight, ledger)
    wire.check(flight.app.mission.profile.limits)
    assert len(wire.setpoints) == r["setpoints_sent"]
    print(f"\nhostile datagrams sent by class: {dict(sorted(hostile.items()))}")
    print("drops by class: " + "; ".join(f"{c}: {dict(v)}" for c, v in sorted(by.items())))
    print(f"summary drops: {drops}")


def test_spoofed_heartbeat_pose_and_acks_from_other_systems_change_nothing(
        e2e: Any, short_nominal: Any, tmp_path: Path) -> None:
    """From the first second to the landing, HEARTBEATs (POSCTL, disarmed), far-away
    LOCAL_POSITION_NED and COMMAND_ACK DENIED for arm / set mode / takeoff / land, from three
    other systems and from our own ids: each ignored and counted, the flight is the nominal
    one (same commands, same modes, same outcome)."""
    forge = Forge()
    corpus = [(c, d) for c, d in _spoof_corpus(forge) if c != "gcs_setpoint"]
    ledger = Ledger()

    async def inject(app: Any, server: Any, attacker: Attacker, leg: asyncio.Event) -> None:
        while app.run_state.supervisor.state.name not in ("LANDING", "DONE"):
            attacker.send([ledger.expect(c, d) for c, d in corpus])
            await asyncio.sleep(0.1)

    flight, wire = _fly(e2e, _hostile_mission(tmp_path, e2e), ledger, inject)
    _same_outcome(flight, short_nominal)
    modes = [e["mode"] for e in flight.events("mode")]
    assert modes == [e["mode"] for e in short_nominal.events("mode")]
    assert "POSCTL" not in modes
    for cls in ("spoof_heartbeat", "spoof_pose", "spoof_ack"):
        assert ledger.sent[cls] > 100
        assert dict(ledger.fates[cls]) == {(1, 0): ledger.sent[cls]}, cls
        assert set(ledger.drops_by_class[cls]) == {"not_from_target", "echo"}
    _logged_drops(flight, ledger)
    wire.check(flight.app.mission.profile.limits)


def test_gcs_mode_change_is_a_takeover_but_its_setpoints_never_reach_px4(
        e2e: Any, tmp_path: Path) -> None:
    """A GCS (255, 190) sends SET_POSITION_TARGET_LOCAL_NED (30 m/s² and a position 170 m
    away) and SET_ATTITUDE_TARGET to the app during the leg: dropped and counted, nothing is
    forwarded (the fake receives only our setpoints, all (1, 191), as many as we sent). Then it
    sends DO_SET_MODE AUTO.LOITER to PX4 (on PX4's GCS link: bytes into the fake's codec): a pilot
    takeover, the app yields."""
    forge = Forge()
    gcs = [d for c, d in _spoof_corpus(forge) if c == "gcs_setpoint"]
    ledger = Ledger()
    box: dict[str, float] = {}

    async def inject(app: Any, server: Any, attacker: Attacker, leg: asyncio.Event) -> None:
        await leg.wait()
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        while loop.time() < t0 + 1.5:
            attacker.send([ledger.expect("gcs_setpoint", d) for d in gcs])
            await asyncio.sleep(0.02)
        c = forge.codec((255, 190))
        req = set_mode_request(px4_modes.AUTO_LOITER)  # QGC's "Hold" (POSCTL needs RC)
        data = c.encode(c.mav.command_long_encode(1, 1, req.command, 0, *req.params))
        box["t"] = loop.time()
        for m in server.codec.receive_datagram(data):
            server.fake.receive(m, loop.time())

    flight, wire = _fly(e2e, _hostile_mission(tmp_path, e2e), ledger, inject,
                        stop_on_failsafe=True)
    r = flight.result
    assert r["failsafe"] == "pilot_takeover", r["reason"]
    assert r["reason"] == "pilot_takeover: exit on SIGINT"
    assert [c for t, c in flight.commands() if t >= box["t"]] == []  # yield: no command
    assert r["final_mode"] == "AUTO.LOITER"
    assert ledger.sent["gcs_setpoint"] >= 150
    assert dict(ledger.fates["gcs_setpoint"]) == {(1, 0): ledger.sent["gcs_setpoint"]}
    assert set(ledger.drops_by_class["gcs_setpoint"]) == {"codec_filtered"}
    wire.check(flight.app.mission.profile.limits)
    assert len(wire.setpoints) == r["setpoints_sent"]
    assert flight.tap.first_mode_after(box["t"], "AUTO.LOITER") is not None
    stopped_ms = (max(flight.tap.setpoint_t_s) - box["t"]) * 1e3
    assert stopped_ms <= 1100.0  # seen on PX4's next HEARTBEAT (1 Hz)
    print(f"\nGCS DO_SET_MODE Hold: streaming stopped {stopped_ms:.0f} ms after it")
    _logged_drops(flight, ledger)
