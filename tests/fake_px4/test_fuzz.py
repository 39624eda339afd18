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
