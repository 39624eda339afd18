"""tools/bench_rx.py still runs on a reduced load, and its traffic is what it says: every
datagram reaches the session over real UDP, and the obstacle table ends with every obstacle."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))

import bench_rx  # noqa: E402


def test_traffic_mix_and_one_sequence() -> None:
    data = bench_rx.traffic(0.5, 20, 400.0)
    assert len(data) == 5 * 20 + 200 + 25 + 0  # 10 Hz obstacles, filler, 50 Hz pose, 1 Hz HB
    seqs = [d[4] for d in data]
    assert all((b - a) & 0xFF == 1 for a, b in itertools.pairwise(seqs))
    session, table = bench_rx._consumer()
    session.receive_datagrams(data, 1.0)
    bench_rx._drain(session, table)
    assert session.codec.counters.rx_seq_lost == 0
    assert table.snapshot(1.0, 10.0).count == 20


def test_reduced_run_receives_everything() -> None:
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "bench_rx.py"), "--seconds",
                           "0.3", "--obstacles", "30", "--traffic", "500", "--repeat", "1",
                           "--json"], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["udp_received"] == out["datagrams"] == 3 * 30 + 150 + 15
    assert out["session_us_per_datagram"] > 0 and out["udp_us_per_datagram"] > 0
