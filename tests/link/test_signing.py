"""MAVLink 2 signing: signed <-> signed works, wrong key rejected, unsigned rejected when
required, key files validated, and a caller-given clock gives deterministic frames."""

from __future__ import annotations

from pathlib import Path

import pytest

from stt_offboard.link.codec import MavlinkCodec
from stt_offboard.link.events import BadData, BadDataKind
from stt_offboard.link.signing import SigningConfig, SigningError, load_key, signing_timestamp

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
T0 = 1_765_000_000.0  # a fixed UNIX time (Dec 2025)


def _hb(c: MavlinkCodec) -> bytes:
    return c.encode(c.mav.heartbeat_encode(2, 12, 0, 0, 3))


def _msgs(out: list) -> list:
    return [m for m in out if not isinstance(m, BadData)]


def test_signed_to_signed() -> None:
    tx = MavlinkCodec(1, 1, signing=SigningConfig(KEY, link_id=3, initial_unix_time_s=T0))
    rx = MavlinkCodec(
        1, 191, signing=SigningConfig(KEY, require_signed=True, initial_unix_time_s=T0)
    )
    frame = _hb(tx)
    assert frame[2] & 1 and len(frame) == 12 + 9 + 13  # header + payload + crc, + signature
    (m,) = rx.receive(frame)
    assert m.get_type() == "HEARTBEAT" and m._signed and m._link_id == 3
    assert rx.counters.rx_bad == 0


def test_wrong_key_rejected_even_when_unsigned_allowed() -> None:
    tx = MavlinkCodec(1, 1, signing=SigningConfig(OTHER_KEY, initial_unix_time_s=T0))
    rx = MavlinkCodec(
        1, 191, signing=SigningConfig(KEY, require_signed=False, initial_unix_time_s=T0)
    )
    (bad,) = rx.receive(_hb(tx))
    assert isinstance(bad, BadData) and bad.kind is BadDataKind.SIGNATURE
    assert rx.counters.rx_rejected_signature == 1 and rx.counters.rx_messages == 0


def test_unsigned_rejected_when_required_and_allowed_otherwise() -> None:
    plain = MavlinkCodec(1, 1)
    strict = MavlinkCodec(1, 191, signing=SigningConfig(KEY, require_signed=True))
    (bad,) = strict.receive(_hb(plain))
    assert isinstance(bad, BadData) and bad.kind is BadDataKind.UNSIGNED
    assert strict.counters.rx_rejected_unsigned == 1
    lenient = MavlinkCodec(1, 191, signing=SigningConfig(KEY, require_signed=False))
    assert len(_msgs(lenient.receive(_hb(plain)))) == 1
    allow_hb = MavlinkCodec(
        1,
        191,
        signing=SigningConfig(KEY, require_signed=True, unsigned_allowed_msg_ids=frozenset({0})),
    )
    assert len(_msgs(allow_hb.receive(_hb(plain)))) == 1


def test_replayed_frame_rejected() -> None:
    tx = MavlinkCodec(1, 1, signing=SigningConfig(KEY, initial_unix_time_s=T0))
    rx = MavlinkCodec(
        1, 191, signing=SigningConfig(KEY, require_signed=True, initial_unix_time_s=T0)
    )
    frame = _hb(tx)
    assert len(_msgs(rx.receive(frame))) == 1
    (bad,) = rx.receive(frame)  # same timestamp again
    assert isinstance(bad, BadData) and bad.kind is BadDataKind.SIGNATURE


def test_forged_frame_cannot_poison_replay_protection() -> None:
    """pymavlink stores a frame's timestamp before verifying it; the codec undoes that."""
    good = MavlinkCodec(1, 1, signing=SigningConfig(KEY, initial_unix_time_s=T0))
    forger = MavlinkCodec(1, 1, signing=SigningConfig(OTHER_KEY, initial_unix_time_s=T0 + 3600))
    rx = MavlinkCodec(
        1, 191, signing=SigningConfig(KEY, require_signed=True, initial_unix_time_s=T0)
    )
    assert len(_msgs(rx.receive(_hb(good)))) == 1
    (bad,) = rx.receive(_hb(forger))  # same stream (link 0, 1/1), timestamp an hour ahead
    assert isinstance(bad, BadData) and bad.kind is BadDataKind.SIGNATURE
    assert len(_msgs(rx.receive(_hb(good)))) == 1  # the genuine stream still gets through
    fresh = MavlinkCodec(
        1, 191, signing=SigningConfig(KEY, require_signed=True, initial_unix_time_s=T0)
    )
    fresh.receive(_hb(forger))  # forged first frame of a new stream
    assert len(_msgs(fresh.receive(_hb(good)))) == 1


def test_deterministic_timestamps_from_the_caller() -> None:
    a = MavlinkCodec(1, 1, signing=SigningConfig(KEY, initial_unix_time_s=T0))
    b = MavlinkCodec(1, 1, signing=SigningConfig(KEY, initial_unix_time_s=T0))
    assert _hb(a) == _hb(b)  # no clock read: identical bytes
    ts = int.from_bytes(_hb(a)[-12:-6], "little")
    assert ts == signing_timestamp(T0) + 1  # one tick per signed frame
    a.advance_signing_clock(T0 + 10.0)
    assert int.from_bytes(_hb(a)[-12:-6], "little") == signing_timestamp(T0 + 10.0)
    a.advance_signing_clock(T0)  # never goes back
    assert int.from_bytes(_hb(a)[-12:-6], "little") == signing_timestamp(T0 + 10.0) + 1


def test_key_files(tmp_path: Path) -> None:
    hexfile = tmp_path / "key.hex"
    hexfile.write_text(KEY.hex() + "\n")
    assert load_key(hexfile) == KEY
    raw = tmp_path / "key.bin"
    raw.write_bytes(KEY)
    assert load_key(raw) == KEY
    short = tmp_path / "short.hex"
    short.write_text("abcd")
    with pytest.raises(SigningError, match=r"short\.hex.*got 4 bytes"):
        load_key(short)
    with pytest.raises(SigningError, match="missing"):
        load_key(tmp_path / "missing")
    assert SigningConfig.from_key_file(hexfile, link_id=2).link_id == 2


def test_config_validation() -> None:
    with pytest.raises(SigningError, match="32 bytes, got 31"):
        SigningConfig(KEY[:31])
    with pytest.raises(SigningError, match="link_id"):
        SigningConfig(KEY, link_id=256)
    with pytest.raises(SigningError, match="finite"):
        SigningConfig(KEY, initial_unix_time_s=float("nan"))
    assert "key=" not in repr(SigningConfig(KEY))  # secrets stay out of logs


def test_session_with_signing_talks_to_signed_vehicle() -> None:
    from stt_offboard.link.protocol import MavlinkSession, SessionConfig

    cfg = SigningConfig(KEY, require_signed=True, initial_unix_time_s=T0)
    session = MavlinkSession(SessionConfig(signing=cfg))
    vehicle = MavlinkCodec(1, 1, signing=SigningConfig(KEY, initial_unix_time_s=T0))
    unsigned = MavlinkCodec(1, 1)
    session.receive_data(_hb(unsigned), 0.0, datagram=True)
    assert not session.vehicle_known  # an unsigned heartbeat cannot even discover us a vehicle
    session.receive_data(_hb(vehicle), 0.0, datagram=True)
    assert session.vehicle_known
    out = vehicle.receive_datagram(session.tick(0.0))
    assert out and all(not isinstance(m, BadData) and m._signed for m in out)
