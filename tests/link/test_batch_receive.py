"""The batched receive path (``MavlinkCodec.receive_datagrams`` → ``FastBatch`` →
``MavlinkSession._dispatch_fast_batch`` → ``ObstacleBlock`` → ``ObstacleTable.apply``) against
the one-by-one path as the oracle: on seeded random streams of everything a link can carry
(valid, invalid, removed, trimmed and aliased obstacles from several sources, our own echo,
filler, telemetry, corrupted, truncated, joined and noisy datagrams, lost, duplicated and
reordered frames), both give the same events in the same order, the same counters and
sequence accounting, the same id ownership and the same obstacle table."""

from __future__ import annotations

import math
import random
from typing import Any

import numpy as np
import pytest

from stt_offboard.link import obstacles as obs
from stt_offboard.link.codec import FastBatch, MavlinkCodec
from stt_offboard.link.events import ObstacleBlock, ObstacleReport
from stt_offboard.link.protocol import MavlinkSession, SessionConfig
from stt_offboard.link.state import ObstacleTable

STT = 59200
P, V, R = obs.MAX_ABS_POSITION_M, obs.MAX_SPEED_MPS, obs.MAX_RADIUS_M


def _f32_above(x: float) -> float:
    return float(np.nextafter(np.float32(x), np.float32(np.inf)))


EDGES = (P, -P, _f32_above(P), V, -V, _f32_above(V), R, _f32_above(R), 0.0, -0.0, math.nan,
         math.inf, -math.inf, 3e38, -1e-30)


class _Stream:
    """Seeded datagrams from a vehicle, two obstacle sources, our own echo and a stranger."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)
        self.vehicle = MavlinkCodec(1, 1)
        self.senders = [MavlinkCodec(1, 196), MavlinkCodec(2, 196), MavlinkCodec(1, 191),
                        MavlinkCodec(9, 9), self.vehicle]

    def _value(self, lo: float, hi: float) -> float:
        r = self.rng.random()
        if r < 0.03:
            return self.rng.choice(EDGES)
        return self.rng.uniform(lo, hi)

    def stt(self, v: MavlinkCodec, action: int | None = None) -> bytes:
        rng = self.rng
        oid = rng.randrange(40) if rng.random() < 0.97 else rng.randrange(2**16)
        frame = 1 if rng.random() < 0.97 else rng.choice((0, 7, 12, 255))
        if action is None:
            action = rng.choices((1, 0, 2, 5), (90, 4, 4, 2))[0]
        pos = [self._value(-50, 50) for _ in range(3)]
        vel = [self._value(-5, 5) for _ in range(3)]
        radius, rate = self._value(0, 3), self._value(-0.1, 0.1)
        std = self._value(0, 1) if rng.random() < 0.9 else math.nan
        return bytes(v.encode(v.mav.stt_obstacle_encode(
            rng.randrange(2**40), *pos, *vel, radius, rate, std, oid, frame, action)))

    def one(self) -> list[bytes]:
        rng, veh = self.rng, self.vehicle
        k = rng.random()
        if k < 0.55:
            v = rng.choices(self.senders, (50, 20, 3, 3, 24))[0]
            return [self.stt(v)]
        if k < 0.75:
            return [bytes(veh.encode(veh.mav.named_value_float_encode(1, b"traffic", 1.0)))]
        if k < 0.82:
            return [bytes(veh.encode(veh.mav.local_position_ned_encode(
                rng.randrange(10**6), 1.0, 2.0, -3.0, 0.1, 0.2, 0.3)))]
        if k < 0.84:
            return [bytes(veh.encode(veh.mav.heartbeat_encode(2, 12, 157, 393216, 4)))]
        d = self.stt(rng.choice(self.senders))
        if k < 0.88:  # a corrupted byte
            b = bytearray(d)
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
            return [bytes(b)]
        if k < 0.90:  # truncated
            return [d[: rng.randrange(1, len(d))]]
        if k < 0.93:  # two frames in one datagram
            return [d + self.stt(self.senders[0])]
        if k < 0.95:  # noise, or noise before a frame
            noise = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 20)))
            return [noise if rng.random() < 0.5 else noise + d]
        if k < 0.97:  # lost: encoded (its sequence number used) and never delivered
            return []
        return [d, d]  # duplicated

    def batches(self, n: int) -> list[list[bytes]]:
        datagrams: list[bytes] = [bytes(self.vehicle.encode(
            self.vehicle.mav.heartbeat_encode(2, 12, 157, 393216, 4)))]
        while len(datagrams) < n:
            datagrams += self.one()
            if self.rng.random() < 0.02 and len(datagrams) > 2:  # reordered
                datagrams[-1], datagrams[-2] = datagrams[-2], datagrams[-1]
        out, i = [], 0
        while i < len(datagrams):
            size = self.rng.choice((1, 3, 7, 8, 9, 25, 100, 150))
            out.append(datagrams[i : i + size])
            i += size
        return out


def _norm(ev: Any) -> Any:
    """Events comparable with NaN inside (a ball's position_std may be NaN)."""
    if isinstance(ev, ObstacleReport):
        return ("ObstacleReport", ev.t_s, ev.source, ev.sender_time_us, ev.removed_ids,
                tuple((b.obstacle_id, *map(repr, (*b.centre_ned_m, *b.velocity_ned_mps,
                                                  b.radius_m, b.radius_rate_mps,
                                                  b.position_std_m))) for b in ev.balls))
    return ev


def _fly(config: SessionConfig, batches: list[list[bytes]], batched: bool
         ) -> tuple[MavlinkSession, list[Any], list[ObstacleReport]]:
    s = MavlinkSession(config)
    if not batched:
        s.codec.batch_min_datagrams = 10**9
    events: list[Any] = []
    for i, b in enumerate(batches):
        s.receive_datagrams(b, 0.01 * (i // 2))  # two batches share a time now and then
        events += s.events()
    return s, events, [e for e in events if isinstance(e, ObstacleReport)]


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
@pytest.mark.parametrize("sources", [None, frozenset({(1, 196), (2, 196), (1, 1)})])
def test_batched_receive_equals_one_by_one(seed: int, sources: Any) -> None:
    config = SessionConfig(obstacle_sources=sources)
    batches = _Stream(seed).batches(4000)
    a, ev_a, rep_a = _fly(config, batches, batched=True)
    b, ev_b, rep_b = _fly(config, batches, batched=False)
    assert [_norm(e) for e in ev_a] == [_norm(e) for e in ev_b]
    assert a.codec.counters == b.codec.counters
    assert a.stats == b.stats
    assert (a.codec._last_seq, a.codec._seq_missing) == (b.codec._last_seq, b.codec._seq_missing)
    assert (a._obstacle_owner, a._obstacle_alias) == (b._obstacle_owner, b._obstacle_alias)
    # the batch path did run, and did not just hand everything to the one-by-one path
    assert sum(len(r.balls) for r in rep_a if isinstance(r.balls, ObstacleBlock)) > 1000
    assert not any(isinstance(r.balls, ObstacleBlock) for r in rep_b)
    k = a.codec.counters
    assert k.rx_message_bytes + k.rx_bad_bytes + k.rx_filtered_bytes == k.rx_bytes
    assert k.rx_seq_lost > 0 and k.rx_seq_late > 0 and k.rx_bad > 0 and k.rx_filtered > 0
    assert a.stats.obstacles_rejected > 0 and a.stats.rx_echo > 0
    assert a.stats.obstacle_ids_remapped > 0
    ta, tb = ObstacleTable(), ObstacleTable()
    for r in rep_a:
        ta.apply(r)
    for r in rep_b:
        tb.apply(r)
    sa, sb = ta.snapshot(50.0, 1e9), tb.snapshot(50.0, 1e9)
    assert len(sa.ids) > 40
    assert sa.ids.tolist() == sb.ids.tolist()
    for name in ("centres_m", "velocities_mps", "radii_m", "radius_rates_mps"):
        assert np.array_equal(getattr(sa, name), getattr(sb, name)), name


def test_a_run_of_clean_updates_is_one_batch_and_one_block() -> None:
    s = MavlinkSession()
    src = MavlinkCodec(1, 196)
    st = _Stream(7)
    first = [st.stt(src, action=1) for _ in range(40)]
    s.receive_datagrams(first, 1.0)  # claims the ids (one by one: new ids)
    list(s.events())
    again = [st.stt(src, action=1) for _ in range(40)]
    items = s.codec.receive_datagrams(again)
    assert len(items) == 1 and isinstance(items[0], FastBatch) and len(items[0].payload) == 40


def test_short_batches_go_one_by_one() -> None:
    s = MavlinkSession()
    st = _Stream(8)
    src = MavlinkCodec(1, 196)
    few = [st.stt(src, action=1) for _ in range(s.codec.batch_min_datagrams - 1)]
    assert not any(isinstance(i, FastBatch) for i in s.codec.receive_datagrams(few))


def _fields(rows: list[tuple[Any, ...]]) -> np.ndarray:
    c = MavlinkCodec(1, 191)
    c.fast_msg_ids = frozenset({STT})
    return np.array(rows, dtype=c._fast[STT].dtype)


def _payload(f: np.ndarray) -> np.ndarray:
    return f.view(np.uint8).reshape(len(f), f.dtype.itemsize)


def test_accept_rule_equals_from_stt_obstacle_on_edges() -> None:
    """``stt_obstacle_columns`` says yes exactly where ``from_stt_obstacle`` builds a ball
    for an update, on values at, just beyond and far beyond every bound (float32, as on the
    wire), NaN and ±inf in every field."""
    rng = random.Random(11)
    rows = []
    for _ in range(6000):
        vals = [rng.choice(EDGES) if rng.random() < 0.1 else rng.uniform(-10, 10)
                for _ in range(9)]
        vals[6] = abs(vals[6]) if rng.random() < 0.7 else vals[6]  # radius mostly >= 0
        rows.append((rng.randrange(2**40), *vals, rng.randrange(2**16),
                     rng.choice((1, 1, 1, 0, 7)), rng.choice((0, 1, 1, 2, 9))))
    f = _fields(rows)
    got = obs.stt_obstacle_columns(_payload(f), f.dtype)[0].tolist()
    for row, ok in zip(f.tolist(), got, strict=True):
        _, x, y, z, vx, vy, vz, r, rr, std, oid, frame, action = row
        try:
            obs.from_stt_obstacle(oid, frame, action, (x, y, z), (vx, vy, vz), r, rr, std)
            want = action != 2
        except obs.ObstacleRejected:
            want = False
        assert ok == want, row
    assert 0.1 < sum(got) / len(got) < 0.6  # both verdicts well represented


def test_block_balls_equal_from_stt_obstacle() -> None:
    rng = random.Random(12)
    rows = [(rng.randrange(2**40), *(rng.uniform(-9, 9) for _ in range(6)), rng.uniform(0, 2),
             rng.uniform(-1, 1), rng.uniform(0, 1), i, 1, 1) for i in range(50)]
    f = _fields(rows)
    ok, block = obs.stt_obstacle_columns(_payload(f), f.dtype)
    assert ok.all()
    for row, ball in zip(f.tolist(), block, strict=True):
        _, x, y, z, vx, vy, vz, r, rr, std, oid, frame, action = row
        want = obs.from_stt_obstacle(oid, frame, action, (x, y, z), (vx, vy, vz), r, rr, std)
        assert ball == want
    assert not block.state.flags.writeable


def test_table_keeps_the_later_ball_of_an_id_reported_twice() -> None:
    t = ObstacleTable(capacity=1)  # grows inside one report
    state = np.zeros((4, 8))
    state[:, 0] = [1.0, 2.0, 3.0, 4.0]
    t.apply(ObstacleReport(0.0, "STT_OBSTACLE", 0,
                           ObstacleBlock(np.array([5, 6, 5, 7]), state, np.zeros(4))))
    snap = t.snapshot(0.0, 1.0)
    assert snap.ids.tolist() == [5, 6, 7]
    assert snap.centres_m[:, 0].tolist() == [3.0, 2.0, 4.0]


def test_the_decoder_refuses_a_layout_it_was_not_written_for() -> None:
    f = _fields([(0, *range(9), 0, 1, 1)])
    names = list(f.dtype.names or ())
    names[1], names[2] = names[2], names[1]  # y before x on the wire
    swapped = np.dtype({"names": names, "formats": [f.dtype.fields[n][0] for n in names]})
    with pytest.raises(ValueError, match="not float32 side by side"):
        obs.stt_obstacle_columns(_payload(f), swapped)
