"""tools/bench_tick.py --json on a reduced case: one well-formed row per (method, dim, n_o)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_bench_tick_json_reduced() -> None:
    cmd = [
        sys.executable,
        str(ROOT / "tools" / "bench_tick.py"),
        "--json",
        "--ticks",
        "60",
        "--counts",
        "1",
        "10",
        "--dims",
        "2",
        "3",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = json.loads(proc.stdout.strip().splitlines()[-1])
    assert isinstance(rows, list)
    cases = {(r["method"], r["dim"], r["n_obstacles"]) for r in rows}
    assert cases == {(m, d, n) for m in ("stt", "apf") for d in (2, 3) for n in (1, 10)}
    for r in rows:
        assert r["ticks"] == 60
        for key in ("mean_us", "p99_us"):
            assert math.isfinite(r[key]) and r[key] > 0.0
        assert r["p99_us"] >= r["median_us"] * 0.999
    stt = [r for r in rows if r["method"] == "stt"]
    assert all(r["tube_mean_us"] > 0 and r["funnel_mean_us"] > 0 for r in stt)
    # the look-ahead is inside the tube's share (it may be 0 in a scene that never narrows)
    assert all(0.0 <= r["lookahead_mean_us"] <= r["tube_mean_us"] for r in stt)
    # the collision guard (C7) is timed on every tick and counted in the total
    assert all(r["guard_mean_us"] > 0 for r in stt)
    assert all(r["mean_us"] >= r["tube_mean_us"] + r["funnel_mean_us"] + r["guard_mean_us"]
               - 1e-6 for r in stt)


def test_bench_tick_rejects_bad_ticks() -> None:
    cmd = [sys.executable, str(ROOT / "tools" / "bench_tick.py"), "--json", "--ticks", "0"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    assert "--ticks" in proc.stderr
