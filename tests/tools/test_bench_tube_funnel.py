"""tools/bench_tube.py and tools/bench_funnel.py still run, on reduced cases, and what they
report besides times holds: the tube's kernels compiled and as plain Python take the same
sub-steps and see the same active ticks; the funnel's kernel compiled and as plain Python gives
the same commands and flags."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _json_rows(tool: str, *args: str, env: dict[str, str] | None = None) -> Any:
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / tool), "--json", *args],
                          capture_output=True, text=True, timeout=180, cwd=ROOT,
                          env=None if env is None else {**os.environ, **env})
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_bench_tube_reduced_compiled_and_plain_python_agree() -> None:
    """The tube's one kernel source, compiled and (STT_OFFBOARD_NO_NUMBA) uncompiled: the
    same sub-steps and active ticks."""
    args = ("--ticks", "200", "--dims", "2", "--counts", "1", "10", "--kinds", "quiet", "busy")
    by_kernel = {"compiled": _json_rows("bench_tube.py", *args),
                 "python": _json_rows("bench_tube.py", *args, env={"STT_OFFBOARD_NO_NUMBA": "1"})}
    for rows in by_kernel.values():
        assert [(r["kind"], r["dim"]) for r in rows] == [("quiet", 2)] * 2 + [("busy", 2)] * 2
        for r in rows:
            assert 1 <= r["m"] <= 10
            assert math.isfinite(r["best"]) and 0.0 < r["best"] <= r["mean"] * (1 + 1e-9)
        assert all(r["subs"] == 1.0 and r["active"] == 0.0 for r in rows[:2])  # quiet
        assert rows[3]["active"] > 0.5  # busy with 10 obstacles: avoidance most ticks
    assert {r["kernel"] for r in by_kernel["python"]} == {"python"}
    facts = {k: [(r["m"], r["subs"], r["max_subs"], r["active"]) for r in rows]
             for k, rows in by_kernel.items()}
    assert facts["python"] == facts["compiled"]


@pytest.mark.slow
def test_bench_funnel_reduced_compiled_and_plain_identical() -> None:
    out = _json_rows("bench_funnel.py", "--repeats", "1")
    rows = out["rows"]
    assert {(r["kernel"], r["dim"], r["order"]) for r in rows} == {
        (k, d, o) for k in ("python", "numba") for d in (2, 3) for o in (1, 2)}
    for r in rows:
        assert r["ticks"] > 500 and r["best_us"] > 0.0
        assert r["flags_e_identical"] is True
        assert r["max_command_diff"] <= 1e-12
