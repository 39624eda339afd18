#!/usr/bin/env python3
"""CPU cost of the app's receive path per datagram, for the load of ``tools/bench_fly.py``.

    python3 tools/bench_rx.py [--seconds 5] [--obstacles 1000] [--traffic 5000] [--repeat 3]

A benchmark, not a test. It builds ``--seconds`` of the bench's traffic as the fake PX4 sends
it (one MAVLink frame per UDP datagram, as PX4 v1.16 does: ``Mavlink::send_finish`` is one
``sendto`` per message): ``--obstacles`` STT_OBSTACLE updates at 10 Hz, ``--traffic`` msg/s of
filler NAMED_VALUE_FLOAT, LOCAL_POSITION_NED at 50 Hz and a 1 Hz HEARTBEAT, interleaved in
time order. Then it times, in process CPU seconds (best of ``--repeat``):

* ``session``: ``MavlinkSession.receive_datagrams`` over the datagrams in the app's batches
  (``RX_BATCH``), every event drained, obstacle reports applied to an ``ObstacleTable``: what
  the app's receive task does after the socket;
``--loss`` drops a seeded share of the datagrams first (gaps in the sequence numbers).

* ``udp``: the same behind a real ``UdpTransport`` on 127.0.0.1 (the kernel's recvfrom, the
  transport's queue): the datagrams are sent in bursts that fit the socket buffer.

and prints µs per datagram and the share of one core that this load costs (µs per datagram ×
datagrams per second). bench_fly's "CPU of the app" target (≤ 15 % of a core) is this plus
the 50 Hz tick (``tools/bench_app_tick.py``) and the flight-log rows.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import random
import socket
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from stt_offboard.link.codec import MavlinkCodec  # noqa: E402
from stt_offboard.link.events import ObstacleReport  # noqa: E402
from stt_offboard.link.protocol import MavlinkSession, SessionConfig  # noqa: E402
from stt_offboard.link.px4_modes import OFFBOARD  # noqa: E402
from stt_offboard.link.state import ObstacleTable  # noqa: E402
from stt_offboard.link.transport import UdpTransport, parse_address  # noqa: E402
from stt_offboard.runtime.app import RX_BATCH  # noqa: E402

MAV_FRAME_LOCAL_NED = 1


def traffic(seconds: float, n_obstacles: int, filler_per_s: float) -> list[bytes]:
    """The datagrams of ``seconds`` of the bench load, in send order, from one sender (bench_fly's
    fake PX4 publishes the obstacles as the autopilot: one sequence number for all)."""
    px4 = MavlinkCodec(1, 1)
    m, d = px4.mav, px4.dialect
    due: list[tuple[float, int, int]] = []  # (send time s, kind, index)
    due += [(i / 10.0 + j * 1e-5, 0, i * n_obstacles + j)
            for i in range(int(seconds * 10)) for j in range(n_obstacles)]
    due += [(i / filler_per_s, 1, i) for i in range(int(seconds * filler_per_s))]
    due += [(i / 50.0, 2, i) for i in range(int(seconds * 50))]
    due += [(float(i), 3, i) for i in range(int(seconds))]
    due.sort()
    out: list[bytes] = []
    for t, kind, i in due:
        if kind == 0:
            j = i % n_obstacles
            msg = m.stt_obstacle_encode(
                int(t * 1e6), 5.0 + 0.01 * j, -3.0, -2.0, 0.5, 0.0, 0.0, 0.3, 0.0, 0.05, 1 + j,
                MAV_FRAME_LOCAL_NED, d.STT_OBSTACLE_ACTION_UPDATE)
        elif kind == 1:
            msg = m.named_value_float_encode(int(t * 1e3), b"fill", float(i))
        elif kind == 2:
            msg = m.local_position_ned_encode(int(t * 1e3), 1.0, 2.0, -3.0, 0.1, 0.2, 0.3)
        else:
            msg = m.heartbeat_encode(2, 12, 129, OFFBOARD.custom_mode, 4)
        out.append(px4.encode(msg))
    return out


def _consumer() -> tuple[MavlinkSession, ObstacleTable]:
    return MavlinkSession(SessionConfig(target_system=1, target_component=1)), \
        ObstacleTable(dim=3)


def _drain(session: MavlinkSession, table: ObstacleTable) -> None:
    session.data_to_send()
    for ev in session.events():
        if isinstance(ev, ObstacleReport):
            table.apply(ev)


def time_session(datagrams: list[bytes]) -> float:
    """CPU s for the datagrams through session + table, in RX_BATCH batches."""
    session, table = _consumer()
    t0 = time.process_time()
    for i in range(0, len(datagrams), RX_BATCH):
        session.receive_datagrams(datagrams[i:i + RX_BATCH], i * 1e-5)
        _drain(session, table)
    return time.process_time() - t0


async def _time_udp(datagrams: list[bytes], burst: int) -> tuple[float, int]:
    rx = await UdpTransport(parse_address("udpin:127.0.0.1:0")).open()
    host, port = rx.local_address
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    session, table = _consumer()
    got = 0
    cpu = 0.0
    try:
        for i in range(0, len(datagrams), burst):
            for d in datagrams[i:i + burst]:
                tx.sendto(d, (host, port))
            want = min(len(datagrams), i + burst)
            t0 = time.process_time()
            while got < want:  # as App._rx_task: a wait, then the queue in RX_BATCH slices
                await asyncio.wait_for(rx.wait_data(), 2.0)
                while (taken := rx.take_datagrams(RX_BATCH)) is not None:
                    t_s, batch = taken
                    got += len(batch)
                    session.receive_datagrams(batch, t_s)
                    _drain(session, table)
            cpu += time.process_time() - t0
    except TimeoutError:
        pass  # datagrams the kernel dropped: counted by the shortfall below
    finally:
        tx.close()
        rx.close()
    return cpu, got


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--obstacles", type=int, default=1000)
    ap.add_argument("--traffic", type=float, default=5000.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--burst", type=int, default=500, help="datagrams sent per UDP burst")
    ap.add_argument("--loss", type=float, default=0.0,
                    help="fraction of datagrams lost before the app (seeded; the kernel's drops "
                         "when the app is starved, or a lossy radio)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    data = traffic(a.seconds, a.obstacles, a.traffic)
    if a.loss > 0.0:
        rng = random.Random(17)
        data = [d for d in data if rng.random() >= a.loss]
    per_s = len(data) / a.seconds
    s_best = min(time_session(data) for _ in range(a.repeat))
    udp = [asyncio.run(_time_udp(data, a.burst)) for _ in range(a.repeat)]
    u_best, u_got = min(udp)
    out = {
        "datagrams": len(data), "datagrams_per_s": round(per_s),
        "session_us_per_datagram": 1e6 * s_best / len(data),
        "session_core_pct": 100.0 * s_best / a.seconds,
        "udp_us_per_datagram": 1e6 * u_best / max(u_got, 1),
        "udp_core_pct": 100.0 * u_best / max(u_got, 1) * per_s,
        "udp_received": u_got,
    }
    print(f"load: {len(data)} datagrams over {a.seconds:g} s ({per_s:.0f}/s): "
          f"{a.obstacles} obstacles at 10 Hz, {a.traffic:g}/s filler, 50 Hz pose, 1 Hz HEARTBEAT"
          f"{f', {100 * a.loss:g} % lost' if a.loss else ''}")
    print(f"  session + obstacle table   {out['session_us_per_datagram']:6.2f} us/datagram  "
          f"= {out['session_core_pct']:5.1f} % of a core")
    print(f"  + UDP socket and transport {out['udp_us_per_datagram']:6.2f} us/datagram  "
          f"= {out['udp_core_pct']:5.1f} % of a core  ({u_got} of {len(data)} received)")
    if a.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
