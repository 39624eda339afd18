"""The codec's datagram pre-filter and STT_OBSTACLE fast path: unwanted ids dropped on the
header (counted, sequence accounting kept), frames of interest decoded in wire order, anything
that does not tile into frames parsed as before, the signing rules untouched, and the fast
path's values equal to pymavlink's decode on random messages."""

from __future__ import annotations

import math
import random

import pytest
from link_fakes import Pair

from stt_offboard.link.codec import FastFrame, MavlinkCodec
from stt_offboard.link.events import BadData, BadDataKind, ObstacleReport
from stt_offboard.link.protocol import MavlinkSession, SessionConfig
from stt_offboard.link.signing import SigningConfig

KEY = bytes(range(32))
T0 = 1_765_000_000.0


def _codec(wanted: set[int], fast: frozenset[int] = frozenset()) -> MavlinkCodec:
    c = MavlinkCodec(1, 191)
    c.wanted_msg_ids = frozenset(wanted)
    c.fast_msg_ids = frozenset(fast)
    return c


def _nvf(v: MavlinkCodec, i: int) -> bytes:
    return v.encode(v.mav.named_value_float_encode(i, b"traffic", float(i)))


def _lpos(v: MavlinkCodec, i: int) -> bytes:
    return v.encode(v.mav.local_position_ned_encode(i, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3))


def _stt(v: MavlinkCodec, oid: int, x: float = 1.0, action: int = 1) -> bytes:
    return v.encode(v.mav.stt_obstacle_encode(7, x, 2.0, -3.0, 0.1, 0.0, 0.0, 0.5, 0.0, 0.0,
                                              oid, 1, action))


LPOS, NVF, STT = 32, 251, 59200


def test_unwanted_frames_are_counted_not_decoded_and_keep_sequence_accounting() -> None:
    v, c = MavlinkCodec(1, 1), _codec({LPOS})
    out = []
    for i in range(10):
        out += c.receive_datagram(_nvf(v, i) if i % 3 else _lpos(v, i))
    assert [m.get_type() for m in out] == ["LOCAL_POSITION_NED"] * 4
    k = c.counters
    assert (k.rx_filtered, k.rx_messages, k.rx_bad) == (6, 4, 0)
    assert k.rx_message_bytes + k.rx_filtered_bytes == k.rx_bytes
    assert k.rx_seq_lost == 0  # the filtered frames' sequence numbers were seen
    v.encode(v.mav.named_value_float_encode(0, b"lost", 0.0))  # one frame never delivered
    c.receive_datagram(_nvf(v, 11))
    assert k.rx_seq_lost == 1


def test_mixed_datagram_keeps_wanted_frames_in_order() -> None:
    v, c = MavlinkCodec(1, 1), _codec({LPOS, 0}, frozenset({STT}))
    hb = v.encode(v.mav.heartbeat_encode(2, 12, 0, 0, 4))
    blob = _nvf(v, 1) + hb + _stt(v, 5) + _nvf(v, 2) + _lpos(v, 3) + _nvf(v, 4)
    out = c.receive_datagram(blob)
    kinds = [o.msg_id if isinstance(o, FastFrame) else o.get_type() for o in out]
    assert kinds == ["HEARTBEAT", STT, "LOCAL_POSITION_NED"]
    k = c.counters
    assert k.rx_filtered == 3 and k.rx_messages == 3
    assert k.rx_message_bytes + k.rx_filtered_bytes + k.rx_bad_bytes == k.rx_bytes


def test_datagram_that_does_not_tile_goes_whole_to_the_robust_parser() -> None:
    v, c = MavlinkCodec(1, 1), _codec({LPOS})
    out = c.receive_datagram(_nvf(v, 1) + b"\x00junk")  # trailing bytes: no exact tiling
    assert [m.get_type() for m in out if not isinstance(m, BadData)] == ["NAMED_VALUE_FLOAT"]
    assert c.counters.rx_filtered == 0 and c.counters.rx_bad >= 1
    frame = bytearray(_stt(v, 3))
    frame[-1] ^= 0xFF  # CRC broken: the fast path must not trust it
    c2 = _codec({STT}, frozenset({STT}))
    out = c2.receive_datagram(bytes(frame))
    assert all(isinstance(o, BadData) for o in out) and out
    assert c2.counters.rx_messages == 0 and c2.counters.bad_by_kind.get(BadDataKind.CRC) == 1


def test_signed_link_still_rejects_unsigned_frames_of_interest() -> None:
    cfg = SigningConfig(KEY, require_signed=True, initial_unix_time_s=T0)
    s = MavlinkSession(SessionConfig(signing=cfg))
    assert not s.codec.fast_msg_ids  # no fast path with signing: pymavlink verifies
    plain = MavlinkCodec(1, 1)
    s.receive_data(plain.encode(plain.mav.heartbeat_encode(2, 12, 0, 0, 4)), 0.0, datagram=True)
    s.receive_data(_nvf(plain, 1), 0.0, datagram=True)  # not of interest: filtered
    s.receive_data(_stt(plain, 1), 0.0, datagram=True)
    bad = [e for e in s.events() if isinstance(e, BadData)]
    assert [b.kind for b in bad] == [BadDataKind.UNSIGNED, BadDataKind.UNSIGNED]
    assert s.codec.counters.rx_filtered == 1 and not s.vehicle_known


def test_filtered_forged_frame_does_not_move_the_signing_timestamps() -> None:
    tx = MavlinkCodec(1, 1, signing=SigningConfig(KEY, initial_unix_time_s=T0))
    forger = MavlinkCodec(1, 1, signing=SigningConfig(KEY, initial_unix_time_s=T0 + 1e6))
    cfg = SigningConfig(KEY, require_signed=True, initial_unix_time_s=T0)
    s = MavlinkSession(SessionConfig(signing=cfg))
    s.receive_data(_nvf(forger, 1), 0.0, datagram=True)  # far-future timestamp, not wanted
    assert s.codec.mav.signing.stream_timestamps == {}
    s.receive_data(tx.encode(tx.mav.heartbeat_encode(2, 12, 0, 0, 4)), 0.0, datagram=True)
    assert s.vehicle_known and s.codec.counters.rx_rejected_signature == 0


def test_session_wants_exactly_its_handled_ids_and_can_decode_everything() -> None:
    s = MavlinkSession()
    d = s.codec.dialect
    assert d.MAVLINK_MSG_ID_HEARTBEAT in s.codec.wanted_msg_ids
    assert d.MAVLINK_MSG_ID_STT_OBSTACLE in s.codec.wanted_msg_ids
    assert d.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT not in s.codec.wanted_msg_ids
    assert s.codec.fast_msg_ids == {d.MAVLINK_MSG_ID_STT_OBSTACLE}
    assert MavlinkSession(SessionConfig(prefilter=False)).codec.wanted_msg_ids is None


def _random_stt(rng: random.Random, v: MavlinkCodec) -> bytes:
    def f() -> float:
        r = rng.random()
        if r < 0.05:
            return rng.choice((math.nan, math.inf, -math.inf, 0.0, -0.0, 3e38))
        return rng.uniform(-1e4, 1e4)

    return v.encode(v.mav.stt_obstacle_encode(
        rng.randrange(2**64), *(f() for _ in range(9)), rng.randrange(2**16),
        rng.randrange(256), rng.choice((0, 0, 1, 2, rng.randrange(256)))))


def test_fast_path_equals_pymavlink_decode_on_random_messages() -> None:
    """Random field values (zero trailing bytes trimmed by MAVLink 2 included)."""
    rng = random.Random(59200)
    v = MavlinkCodec(rng.randrange(1, 256), rng.randrange(256))
    fast, ref = _codec({STT}, frozenset({STT})), MavlinkCodec(1, 191)
    names = ref.dialect.MAVLink_stt_obstacle_message.fieldnames
    for _ in range(2000):
        frame = _random_stt(rng, v)
        (a,) = fast.receive_datagram(frame)
        (b,) = ref.receive_datagram(frame)
        assert isinstance(a, FastFrame) and a.msg_id == STT
        assert (a.src_system, a.src_component, a.seq) == (
            b.get_srcSystem(), b.get_srcComponent(), b.get_seq())
        for name, x in zip(names, a.values, strict=True):
            y = getattr(b, name)
            assert type(x) is type(y) and (x == y or (x != x and y != y)), name
    assert fast.counters.rx_message_bytes == ref.counters.rx_message_bytes
    assert fast.counters.rx_seq_lost == ref.counters.rx_seq_lost == 0


def test_fast_path_batch_becomes_one_report_and_keeps_event_order() -> None:
    p = Pair().discovered()
    v = p.vehicle.codec
    frames = [_stt(v, 1), _stt(v, 2), _lpos(v, 9), _stt(v, 3), _stt(v, 3, action=2), _stt(v, 4)]
    p.session.receive_datagrams(frames, 1.0)
    evs = list(p.session.events())
    kinds = [(type(e).__name__, tuple(b.obstacle_id for b in e.balls), e.removed_ids)
             if isinstance(e, ObstacleReport) else (type(e).__name__,) for e in evs]
    assert kinds == [("ObstacleReport", (1, 2), ()), ("LocalPosition",),
                     ("ObstacleReport", (3,), ()), ("ObstacleReport", (), (3,)),
                     ("ObstacleReport", (4,), ())]
    assert all(e.t_s == 1.0 for e in evs)
    p.session.receive_data(_stt(v, 6, x=float("nan")), 2.0, datagram=True)
    assert p.session.stats.obstacles_rejected == 1  # same validation as the pymavlink path
    assert not [e for e in p.session.events() if isinstance(e, ObstacleReport)]


@pytest.mark.parametrize("prefilter", [True, False])
def test_same_obstacle_table_with_and_without_prefilter(prefilter: bool) -> None:
    from stt_offboard.link.state import ObstacleTable

    p = Pair(SessionConfig(prefilter=prefilter)).discovered()
    v = p.vehicle.codec
    table = ObstacleTable()
    frames = [_stt(v, i % 7, x=float(i)) for i in range(30)] + [_nvf(v, 1), _stt(v, 2, action=2)]
    p.session.receive_datagrams(frames, 1.0)
    for e in p.session.events():
        if isinstance(e, ObstacleReport):
            table.apply(e)
    snap = table.snapshot(1.0, 1.0)
    assert snap.ids.tolist() == [0, 1, 3, 4, 5, 6]
    assert snap.centres_m[:, 0].tolist() == [28.0, 29.0, 24.0, 25.0, 26.0, 27.0]
