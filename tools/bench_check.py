"""Wall time of ``stt-offboard check`` per file, as an operator sees it (a fresh process each
time, so the import cost counts): every example mission, every file of the hostile corpus
(tests/mission/corpus) and a generated 50 MB file. The issue's bound is 1 s per file.

    python tools/bench_check.py [--repeat 3] [--json]

Prints one line per file (best of --repeat, exit code) and a summary; exit 1 if any file
took longer than --bound-s (default 1.0) or a file got the wrong exit code (examples 0, corpus
2). Not run in CI: wall time depends on the machine and its load.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def _cmd() -> list[str]:
    script = Path(sys.executable).parent / "stt-offboard"
    return [str(script)] if script.exists() else [sys.executable, "-m", "stt_offboard.cli"]


def _child_cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _time_check(path: Path, repeat: int) -> tuple[float, float, int]:
    """Best wall and best CPU (user + sys of the child) over ``repeat`` runs, exit code."""
    best, best_cpu, code = float("inf"), float("inf"), -1
    for _ in range(repeat):
        c0, t0 = _child_cpu_s(), time.perf_counter()
        res = subprocess.run([*_cmd(), "check", "-q", str(path)], capture_output=True,
                             timeout=60)
        best = min(best, time.perf_counter() - t0)
        best_cpu = min(best_cpu, _child_cpu_s() - c0)
        code = res.returncode
    return best, best_cpu, code


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=1, help="runs per file; the best is kept")
    ap.add_argument("--bound-s", type=float, default=1.0, help="the per-file bound")
    ap.add_argument("--json", action="store_true", help="one JSON object as the last line")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        big = Path(tmp) / "fifty_mb.yaml"
        with big.open("wb") as f:
            f.write(b"name: big\n#" + b"x" * (50 << 20) + b"\n")
        files = [(p, 0) for p in sorted((ROOT / "missions").glob("*.yaml"))]
        files += [(p, 2) for p in sorted((ROOT / "tests/mission/corpus").glob("*.yaml"))]
        files += [(big, 2)]
        rows: list[dict[str, Any]] = []
        walls: list[float] = []
        cpus: list[float] = []
        for path, want in files:
            wall_s, cpu_s, code = _time_check(path, args.repeat)
            walls.append(round(wall_s, 3))
            cpus.append(round(cpu_s, 3))
            rows.append({"file": path.name, "wall_s": round(wall_s, 3),
                         "cpu_s": round(cpu_s, 3), "exit": code, "expected_exit": want})
            flag = "" if code == want and wall_s <= args.bound_s else "  <-- FAIL"
            print(f"{path.name:40s} wall {wall_s * 1000:6.0f} ms  cpu {cpu_s * 1000:6.0f} ms"
                  f"  exit {code}{flag}", flush=True)
    bad = [r for r in rows if r["exit"] != r["expected_exit"] or r["wall_s"] > args.bound_s]
    summary = {"files": len(rows), "median_s": round(statistics.median(walls), 3),
               "max_s": max(walls), "max_file": rows[walls.index(max(walls))]["file"],
               "cpu_median_s": round(statistics.median(cpus), 3), "cpu_max_s": max(cpus),
               "over_bound_or_wrong_exit": len(bad), "bound_s": args.bound_s,
               "load_avg_1min": round(os.getloadavg()[0], 2), "cpus": os.cpu_count()}
    print(f"{summary['files']} files: median {summary['median_s'] * 1000:.0f} ms, max "
          f"{summary['max_s'] * 1000:.0f} ms ({summary['max_file']}); "
          f"{summary['over_bound_or_wrong_exit']} over {args.bound_s:g} s or wrong exit; CPU "
          f"median {summary['cpu_median_s'] * 1000:.0f} ms, max {summary['cpu_max_s'] * 1000:.0f}"
          f" ms; load average {summary['load_avg_1min']} on {summary['cpus']} CPUs")
    if args.json:
        print(json.dumps({"summary": summary, "rows": rows}))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
