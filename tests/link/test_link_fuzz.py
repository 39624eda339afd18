"""Fuzz: 10^5 random and mutated datagrams into MavlinkSession. Nothing raises, and every
datagram is accounted for: each byte lands in a decoded message or in a counted BadData."""

from __future__ import annotations

import math
import random

import pytest
from link_fakes import FakeVehicle, Pair

from stt_offboard.link.events import ObstacleReport
from stt_offboard.link.protocol import SessionConfig

N_DATAGRAMS = 100_000


def _corpus(v: FakeVehicle) -> list[bytes]:
    m = v.mav
    nan21 = [float("nan")] + [0.0] * 20
    d = [65535] * 72
    d[3] = 150
    return [
        v.heartbeat(),
        v.enc(m.local_position_ned_encode(1, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3)),
        v.enc(m.attitude_encode(2, 0.1, 0.2, 0.3, 0, 0, 0)),
        v.enc(
            m.odometry_encode(
                3, 1, 12, 1, 2, 3, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, nan21, nan21, 7, 1, 90
            )
        ),
        v.enc(m.command_ack_encode(176, 1)),
        v.enc(m.statustext_encode(6, b"fuzz me")),
        v.enc(m.extended_sys_state_encode(0, 2)),
        v.enc(m.sys_status_encode(1, 1, 1, 100, 16000, 100, 50, 0, 0, 0, 0, 0, 0)),
        v.enc(m.estimator_status_encode(1, 3, 0, 0, 0, 0, 0, 0, 0, 0)),
        v.enc(m.param_value_encode(b"MPC_XY_VEL_MAX", 12.0, 9, 900, 3)),
        v.enc(m.timesync_encode(0, 42)),
        v.enc(m.stt_obstacle_encode(1, 1, 2, 3, 0, 0, 0, 0.5, 0, 0, 4, 1, 0)),
        v.enc(m.obstacle_distance_3d_encode(1, 0, 12, 5, 2.0, 0.0, 0.0, 0.1, 20)),
        v.enc(m.obstacle_distance_encode(5, 0, d, 5, 20, 2000, 0.0, 0.0, 0)),
    ]


def _mutate(rng: random.Random, frame: bytes) -> bytes:
    b = bytearray(frame)
    op = rng.randrange(7)
    if op == 0:  # bit flips
        for _ in range(rng.randint(1, 4)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
    elif op == 1:  # truncation
        del b[rng.randrange(1, len(b)) :]
    elif op == 2:  # length byte
        b[1] = rng.randrange(256)
    elif op == 3:  # incompat flags (claims a signature, or unknown flags)
        b[2] = rng.randrange(256)
    elif op == 4:  # garbage around
        b = (
            bytearray(rng.randbytes(rng.randint(0, 8)))
            + b
            + bytearray(rng.randbytes(rng.randint(0, 8)))
        )
    elif op == 5:  # two frames glued, second cut
        other = frame[: rng.randrange(1, len(frame))]
        b += other
    else:  # message id bytes
        b[7 + rng.randrange(3)] = rng.randrange(256)
    return bytes(b)


@pytest.mark.slow  # ~5 s CPU for 10^5 datagrams
@pytest.mark.parametrize("prefilter", [True, False])
def test_fuzz_session_never_raises_and_accounts_for_every_byte(prefilter: bool) -> None:
    rng = random.Random(20240613)
    p = Pair(SessionConfig(prefilter=prefilter)).discovered()
    session = p.session
    c = session.codec.counters
    corpus = _corpus(p.vehicle)
    markers = (b"\xfd", b"\xfe")
    empty = 0
    for i in range(N_DATAGRAMS):
        kind = rng.random()
        if kind < 0.6:
            data = _mutate(rng, rng.choice(corpus))
        elif kind < 0.8:
            data = rng.randbytes(rng.randint(0, 300))
        elif kind < 0.9:  # noise with start markers sprinkled in
            data = b"".join(
                rng.choice(markers) + rng.randbytes(rng.randint(0, 20)) for _ in range(4)
            )
        else:
            data = rng.choice(corpus)
        before = (c.rx_messages, c.rx_bad, c.rx_filtered)
        session.receive_data(data, i * 0.001, datagram=True)
        if i % 64 == 0:
            session.tick(i * 0.001)
        for _ in session.events():
            pass
        assert c.rx_message_bytes + c.rx_bad_bytes + c.rx_filtered_bytes == c.rx_bytes, (
            f"datagram {i}: {data.hex()}"
        )
        if data:
            assert (c.rx_messages, c.rx_bad, c.rx_filtered) != before, (
                f"datagram {i} vanished: {data.hex()}"
            )
        else:
            empty += 1
        assert session.codec.buffered_bytes == 0
    assert c.rx_messages > N_DATAGRAMS // 10  # the valid share really decoded
    assert c.rx_bad > N_DATAGRAMS // 2
    assert (c.rx_filtered > 0) == prefilter  # mutated ids of unhandled messages


_INT_RANGES = {
    "uint8_t": (0, 2**8 - 1),
    "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}
_FLOATS = (float("nan"), float("inf"), -float("inf"), 0.0, -0.0, 3e38, -3e38, 1e-40)


def _random_value(rng: random.Random, ftype: str, length: int) -> object:
    if ftype == "char":
        return rng.randbytes(rng.randint(0, length))

    def one() -> object:
        if ftype in ("float", "double"):
            return rng.choice(_FLOATS) if rng.random() < 0.3 else rng.uniform(-1e3, 1e3)
        lo, hi = _INT_RANGES[ftype]
        return rng.choice((lo, hi, 0, rng.randint(lo, hi)))

    return [one() for _ in range(length)] if length else one()


def test_valid_frames_with_hostile_field_values_never_raise() -> None:
    """CRC-valid frames with NaN, inf, extreme and random values in every handled message."""
    rng = random.Random(99)
    p = Pair().discovered()
    d = p.session.codec.dialect
    names = [
        "heartbeat",
        "local_position_ned",
        "odometry",
        "attitude",
        "extended_sys_state",
        "sys_status",
        "estimator_status",
        "statustext",
        "timesync",
        "command_ack",
        "param_value",
        "stt_obstacle",
        "obstacle_distance_3d",
        "obstacle_distance",
    ]
    classes = [getattr(d, f"MAVLink_{n}_message") for n in names]
    sources = [p.vehicle, FakeVehicle(1, 195)]
    decoded = 0
    for i in range(5000):
        cls = rng.choice(classes)
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
        values = [
            _random_value(rng, t, lengths[f])
            for f, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)
        ]
        src = rng.choice(sources)
        frame = src.enc(cls(*values))
        p.session.receive_data(frame, 1.0 + i * 0.01, datagram=True)
        for e in p.session.events():
            decoded += 1
            if isinstance(e, ObstacleReport):  # what reaches the tube must be finite
                for b in e.balls:
                    vals = (*b.centre_ned_m, *b.velocity_ned_mps, b.radius_m, b.radius_rate_mps)
                    assert all(math.isfinite(v) and abs(v) < 2e5 for v in vals), b
                    assert b.radius_m >= 0, b
        p.session.tick(1.0 + i * 0.01)
    c = p.session.codec.counters
    assert c.rx_bad == 0 and c.rx_messages == 5000 + 1
    st = p.session.state
    for vec in (st.pos_ned_m, st.vel_ned_mps):
        assert vec is None or all(math.isfinite(v) for v in vec)
    assert st.yaw_rad is None or math.isfinite(st.yaw_rad)
    assert decoded > 1000  # most frames really reached a handler and produced events
