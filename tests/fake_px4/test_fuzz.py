"""10⁵ random and mutated datagrams through the fake's receive path: no crash, all counted."""

from __future__ import annotations

import random

import pytest

from stt_offboard.fake_px4.autopilot import FakePx4, FakePx4Config
from stt_offboard.link.codec import MavlinkCodec


def _seeds(mav) -> list[bytes]:
    """Valid frames of every message type the fake handles, to mutate."""
    msgs = [
        mav.command_long_encode(1, 1, c, 0, 1, 6, 0, 0, 0, 0, 0)
        for c in (176, 400, 22, 21, 20, 511, 512, 520, 410, 31000)
    ]
    msgs += [
        mav.command_int_encode(1, 1, 0, 176, 0, 0, 1, 6, 0, 0, 0, 0, 0),
        mav.set_position_target_local_ned_encode(0, 1, 1, 1, 3135, 0, 0, 0, 0, 0, 0, 1, 0, -1,
                                                 0, 0),
        mav.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1),
        mav.param_request_list_encode(1, 1),
        mav.param_set_encode(1, 1, b"MPC_XY_VEL_MAX", 5.0, 9),
        mav.timesync_encode(0, 42),
        mav.heartbeat_encode(18, 8, 0, 0, 0, 3),
    ]
    return [m.pack(mav) for m in msgs]


@pytest.mark.slow
def test_fuzz_receive_path_never_crashes():
    rng = random.Random(1234)
    sender = MavlinkCodec(255, 190)
    seeds = _seeds(sender.mav)
    rx = MavlinkCodec(1, 1)
    fake = FakePx4(FakePx4Config(ekf_converge_s=0.0), mav=rx.mav)
    n = 100_000
    t = 0.0
    messages = 0
    for i in range(n):
        r = rng.random()
        if r < 0.3:  # random bytes
            data = bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 80)))
        else:  # a valid frame with a few bytes flipped, truncated or extended
            buf = bytearray(rng.choice(seeds))
            for _ in range(rng.randint(0, 4)):
                buf[rng.randrange(len(buf))] = rng.getrandbits(8)
            if rng.random() < 0.2:
                buf = buf[: rng.randrange(len(buf) + 1)]
            if rng.random() < 0.1:
                buf += bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 20)))
            data = bytes(buf)
        for m in rx.receive_datagram(data):
            fake.receive(m, t)
            messages += 1
        if i % 50 == 0:
            t += 0.01
            for out in fake.step(t):
                rx.encode(out)  # every reply must still encode
    assert fake.counters["rx_total"] == messages
    assert messages > 0.5 * n  # mutated frames mostly still parse into *something*
    assert fake.counters["rx_bad_data"] > 0
    assert rx.counters.rx_bad > 0


_HOSTILE = (0.0, -0.0, 1.0, -1.0, 0.5, 21196.0, 1e38, -1e38, 3.4e38, float("nan"),
            float("inf"), float("-inf"), 1e-45, 65535.0, 4294967296.0)


def _hostile(rng: random.Random) -> float:
    return rng.choice(_HOSTILE) if rng.random() < 0.5 else rng.uniform(-1e6, 1e6)


def test_fuzz_crc_valid_frames_with_hostile_values():
    """Valid frames whose fields are hostile (NaN, ±inf, 3.4e38, magic numbers): the fake must
    answer every command, never crash and never put a non-finite value into the vehicle."""
    import numpy as np

    rng = random.Random(99)
    sender = MavlinkCodec(255, 190)
    mav = sender.mav
    rx = MavlinkCodec(1, 1)
    fake = FakePx4(FakePx4Config(ekf_converge_s=0.0), mav=rx.mav)
    names = [b"COM_OF_LOSS_T", b"COM_OBL_RC_ACT", b"MPC_XY_VEL_MAX", b"NOPE", b""]
    cmds = (176, 400, 22, 21, 20, 511, 512, 520, 410, 0, 65535)
    expected_acks = 0
    acks = 0
    t = 0.0
    for i in range(20_000):
        k = rng.randrange(6)
        if k == 0:
            c, comp = rng.choice(cmds), rng.choice((0, 1, 5))
            m = mav.command_long_encode(1, comp, c, 0, *(_hostile(rng) for _ in range(7)))
            expected_acks += 0 if comp == 5 else 2 if c == 176 else 1
        elif k == 1:
            m = mav.set_position_target_local_ned_encode(
                0, 1, 1, rng.choice((1, 8, 7, 0, 255)), rng.getrandbits(16),
                *(_hostile(rng) for _ in range(11)))
        elif k == 2:
            m = mav.param_set_encode(1, 1, rng.choice(names), _hostile(rng), rng.randrange(12))
        elif k == 3:
            m = mav.param_request_read_encode(1, 1, rng.choice(names),
                                              rng.randrange(-32768, 32768))
        elif k == 4:
            m = mav.timesync_encode(rng.getrandbits(63) - 2**62, rng.getrandbits(63))
        else:
            c = rng.choice(cmds)
            m = mav.command_int_encode(1, 1, rng.randrange(20), c, 0, 0,
                                       *(_hostile(rng) for _ in range(4)),
                                       rng.getrandbits(31), rng.getrandbits(31), _hostile(rng))
            expected_acks += 2 if c == 176 else 1
        for msg in rx.receive_datagram(sender.encode(m)):
            fake.receive(msg, t)
        if i % 20 == 0:
            t += 0.02
            for out in fake.step(t):
                rx.encode(out)
                acks += out.get_type() == "COMMAND_ACK"
            assert np.all(np.isfinite(fake.position_ned_m))
            assert np.all(np.isfinite(fake.velocity_ned_mps))
    acks += sum(out.get_type() == "COMMAND_ACK" for out in fake.step(t + 0.1))
    assert acks == expected_acks  # every command for us answered, DO_SET_MODE twice
    assert fake.counters["nonfinite_command"] == 0
