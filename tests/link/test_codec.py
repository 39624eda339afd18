"""MavlinkCodec: whole / byte-by-byte / garbage before and after; CRC errors are counted
BadData, never exceptions; datagram truncation; resynchronisation after a false marker."""

from __future__ import annotations

import pytest

from stt_offboard.link.codec import MavlinkCodec
from stt_offboard.link.events import BadData, BadDataKind


def _frames(v: MavlinkCodec) -> list[bytes]:
    mav = v.mav
    return [
        v.encode(mav.heartbeat_encode(2, 12, 129, 0x00060000, 4)),
        v.encode(mav.local_position_ned_encode(1000, 1.0, -2.0, -3.0, 0.1, 0.2, -0.3)),
        v.encode(mav.command_ack_encode(176, 0)),
        v.encode(mav.statustext_encode(4, b"Preflight Fail: x")),
    ]


def _msgs(out: list) -> list:
    return [m for m in out if not isinstance(m, BadData)]


def _types(out: list) -> list[str]:
    return [m.get_type() for m in _msgs(out)]


EXPECTED = ["HEARTBEAT", "LOCAL_POSITION_NED", "COMMAND_ACK", "STATUSTEXT"]


def test_whole_buffer(vehicle: MavlinkCodec, companion: MavlinkCodec) -> None:
    out = companion.receive(b"".join(_frames(vehicle)))
    assert _types(out) == EXPECTED
    assert companion.counters.rx_messages == 4 and companion.counters.rx_bad == 0
    hb = out[0]
    assert (hb.get_srcSystem(), hb.get_srcComponent(), hb.custom_mode) == (1, 1, 0x00060000)


def test_byte_by_byte(vehicle: MavlinkCodec, companion: MavlinkCodec) -> None:
    data = b"".join(_frames(vehicle))
    out: list = []
    for i in range(len(data)):
        out += companion.receive(data[i : i + 1])
    assert _types(out) == EXPECTED
    assert companion.counters.rx_bad == 0 and companion.buffered_bytes == 0


@pytest.mark.parametrize("garbage", [b"\x00\x01\x02hello", b"\xff" * 40, bytes(range(0, 250, 7))])
def test_garbage_before_and_after(
    vehicle: MavlinkCodec, companion: MavlinkCodec, garbage: bytes
) -> None:
    data = garbage + b"".join(_frames(vehicle)) + garbage
    out = companion.receive_datagram(data)
    assert _types(out) == EXPECTED
    c = companion.counters
    assert c.rx_bad >= 1
    assert c.rx_message_bytes + c.rx_bad_bytes == c.rx_bytes == len(data)


def test_trailing_partial_frame_waits_in_stream_mode(
    vehicle: MavlinkCodec, companion: MavlinkCodec
) -> None:
    f = _frames(vehicle)
    out = companion.receive(f[0] + f[1][:5])
    assert _types(out) == ["HEARTBEAT"]
    assert companion.buffered_bytes == 5
    assert _types(companion.receive(f[1][5:])) == ["LOCAL_POSITION_NED"]


def test_truncated_datagram_is_bad_data_and_not_carried_over(
    vehicle: MavlinkCodec, companion: MavlinkCodec
) -> None:
    f = _frames(vehicle)
    out = companion.receive_datagram(f[0] + f[1][:-3])
    assert _types(out) == ["HEARTBEAT"]
    bad = [e for e in out if isinstance(e, BadData)]
    assert bad[0].kind is BadDataKind.TRUNCATED  # the cut frame's marker; its body rescans as noise
    assert sum(len(b.data) for b in bad) == len(f[1]) - 3
    assert companion.buffered_bytes == 0
    assert _types(companion.receive_datagram(f[2])) == ["COMMAND_ACK"]


@pytest.mark.parametrize("offset", [3, 10, -1, -2])
def test_crc_corruption_is_counted_bad_data(
    vehicle: MavlinkCodec, companion: MavlinkCodec, offset: int
) -> None:
    f = _frames(vehicle)
    bad = bytearray(f[1])
    bad[offset] ^= 0x40
    out = companion.receive_datagram(f[0] + bytes(bad) + f[2])
    assert _types(out) == ["HEARTBEAT", "COMMAND_ACK"]
    kinds = {e.kind for e in out if isinstance(e, BadData)}
    assert kinds & {BadDataKind.CRC, BadDataKind.LENGTH}
    c = companion.counters
    assert c.rx_message_bytes + c.rx_bad_bytes == c.rx_bytes


def test_false_marker_does_not_swallow_following_frames(
    vehicle: MavlinkCodec, companion: MavlinkCodec
) -> None:
    """A lone 0xFD with a large length byte must not eat the good frames behind it."""
    f = _frames(vehicle)
    noise = b"\xfd\xf0\x00\x00\x00"
    assert _types(companion.receive_datagram(noise + b"".join(f))) == EXPECTED
    # On a stream the parser must wait for the claimed 252 bytes, then rescan all of them.
    stream = MavlinkCodec(2, 2)
    out = stream.receive(noise + b"".join(f))
    while stream.buffered_bytes:
        out += stream.receive(b"\x00" * 16)
    assert _types(out) == EXPECTED


def test_unknown_message_id_is_a_message_not_bad_data(companion: MavlinkCodec) -> None:
    from pymavlink.dialects.v20 import ardupilotmega

    apm = ardupilotmega.MAVLink(None, 1, 1)
    frame = apm.ahrs_encode(0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7).pack(apm)  # id 163, not in ours
    (m,) = companion.receive(frame)
    assert m.get_type().startswith("UNKNOWN_")
    assert companion.counters.rx_unknown == 1 and companion.counters.rx_bad == 0


def test_encode_owns_sequence_numbers(vehicle: MavlinkCodec, companion: MavlinkCodec) -> None:
    frames = [vehicle.encode(vehicle.mav.heartbeat_encode(2, 12, 0, 0, 3)) for _ in range(300)]
    seqs = [m.get_seq() for m in _msgs(companion.receive(b"".join(frames)))]
    assert seqs == [i % 256 for i in range(300)]
    assert companion.counters.rx_seq_lost == 0
    companion.receive(vehicle.encode(vehicle.mav.heartbeat_encode(2, 12, 0, 0, 3)))
    vehicle.mav.seq = (vehicle.mav.seq + 5) % 256  # five frames "lost"
    companion.receive(vehicle.encode(vehicle.mav.heartbeat_encode(2, 12, 0, 0, 3)))
    assert companion.counters.rx_seq_lost == 5


def test_rejects_invalid_ids() -> None:
    with pytest.raises(ValueError, match="src_system"):
        MavlinkCodec(0, 1)
    with pytest.raises(ValueError, match="src_component"):
        MavlinkCodec(1, 256)


def test_false_unknown_id_frame_does_not_swallow_valid_frames(vehicle: MavlinkCodec) -> None:
    """pymavlink accepts unknown ids without a CRC check; noise must not hide real frames."""
    f = _frames(vehicle)
    # 0xFD, length 40, no flags, seq, sys, comp, msgid 0xABCDEF (unknown) + 40 payload + 2 crc,
    # but only 5 bytes of it precede the real frames: the real frames sit inside its span.
    noise = bytes([0xFD, 40, 0, 0, 1, 1, 0xEF, 0xCD, 0xAB])
    for feed in ("receive", "receive_datagram"):
        c = MavlinkCodec(2, 2)
        out = getattr(c, feed)(noise + b"".join(f))
        assert _types(out) == EXPECTED, feed
        assert c.counters.rx_unknown == 0
        assert c.counters.bad_by_kind.get(BadDataKind.UNVERIFIED) == 1


def test_any_fragmentation_of_a_stream_gives_the_same_messages(vehicle: MavlinkCodec) -> None:
    """Serial links fragment arbitrarily: 200 seeded random splittings, identical output."""
    import random

    data = b"\x00junk" + b"".join(_frames(vehicle)) * 3
    rng = random.Random(7)
    for _ in range(200):
        c = MavlinkCodec(2, 2)
        cuts = sorted(rng.sample(range(1, len(data)), rng.randint(1, 30)))
        out: list = []
        for a, b in zip([0, *cuts], [*cuts, len(data)], strict=True):
            out += c.receive(data[a:b])
        assert _types(out) == EXPECTED * 3
        assert c.counters.rx_bad_bytes == 5 and c.buffered_bytes == 0
