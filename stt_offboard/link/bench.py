"""Throughput of the link layer on this machine: ``python -m stt_offboard.link.bench``.

Measures (wall clock, best of ``--repeat``): codec decode of a PX4-like telemetry mix, the full
session (decode + events + state), and encoding acceleration setpoints. Not used by tests
(tests never assert speed).
"""

from __future__ import annotations

import argparse
import time

from stt_offboard.link.codec import MavlinkCodec
from stt_offboard.link.protocol import MavlinkSession
from stt_offboard.link.px4_modes import OFFBOARD
from stt_offboard.link.setpoints import accel_setpoint


def _telemetry(n: int) -> list[bytes]:
    v = MavlinkCodec(1, 1)
    m = v.mav
    nan21 = [float("nan")] + [0.0] * 20
    mix = [
        lambda i: m.attitude_encode(i, 0.01, 0.02, 0.3, 0, 0, 0),
        lambda i: m.local_position_ned_encode(i, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3),
        lambda i: m.odometry_encode(
            i, 1, 1, 1, 2, 3, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0, nan21, nan21, 0, 1, 90
        ),
        lambda i: m.heartbeat_encode(2, 12, 129, OFFBOARD.custom_mode, 4),
    ]
    return [v.encode(mix[i % len(mix)](i)) for i in range(n)]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("-n", type=int, default=50_000, help="messages per run")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    frames = _telemetry(a.n)

    best = float("inf")
    for _ in range(a.repeat):
        c = MavlinkCodec(1, 191)
        t0 = time.perf_counter()
        for f in frames:
            c.receive_datagram(f)
        best = min(best, time.perf_counter() - t0)
    print(f"codec decode   : {a.n / best:10.0f} msg/s  ({a.n} datagrams, 1 msg each)")

    blob = b"".join(frames)
    best = float("inf")
    for _ in range(a.repeat):
        c = MavlinkCodec(1, 191)
        t0 = time.perf_counter()
        c.receive(blob)
        best = min(best, time.perf_counter() - t0)
    print(f"codec stream   : {a.n / best:10.0f} msg/s  (one {len(blob)} byte buffer)")

    best = float("inf")
    for _ in range(a.repeat):
        s = MavlinkSession()
        t0 = time.perf_counter()
        for i, f in enumerate(frames):
            s.receive_data(f, i * 1e-3, datagram=True)
            for _e in s.events():
                pass
        best = min(best, time.perf_counter() - t0)
    print(f"session        : {a.n / best:10.0f} msg/s  (decode + events + state)")

    s = MavlinkSession()
    s.receive_data(frames[3], 0.0, datagram=True)
    best = float("inf")
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        for i in range(a.n):
            s.encode_setpoint(accel_setpoint(i * 0.02, (0.1, -0.2, -0.3)))
        best = min(best, time.perf_counter() - t0)
    print(f"setpoint encode: {a.n / best:10.0f} msg/s  (validate + encode, type_mask 3135)")


if __name__ == "__main__":
    main()
