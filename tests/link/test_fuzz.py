"""Fuzz: 10^5 random and mutated datagrams into MavlinkSession. Nothing raises, and every
datagram is accounted for: each byte lands in a decoded message or in a counted BadData."""

from __future__ import annotations

import random

import pytest
from conftest import FakeVehicle, Pair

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
def test_fuzz_session_never_raises_and_accounts_for_every_byte() -> None:
    rng = random.Random(20240613)
    p = Pair().discovered()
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
        before = (c.rx_messages, c.rx_bad)
        session.receive_data(data, i * 0.001, datagram=True)
        if i % 64 == 0:
            session.tick(i * 0.001)
        for _ in session.events():
            pass
        assert c.rx_message_bytes + c.rx_bad_bytes == c.rx_bytes, f"datagram {i}: {data.hex()}"
        if data:
            assert (c.rx_messages, c.rx_bad) != before, f"datagram {i} vanished: {data.hex()}"
        else:
            empty += 1
        assert session.codec.buffered_bytes == 0
    assert c.rx_messages > N_DATAGRAMS // 10  # the valid share really decoded
    assert c.rx_bad > N_DATAGRAMS // 2
