#!/usr/bin/env python3
"""How often the STT leaves the arena [0, 9]ⁿ in the benchmark scenes (a check, not a test).

    python3 tools/_arena_check.py [--methods stt apf dwa cbf] [--no-table3]

The generator's obstacles bounce inside the arena, but nothing keeps a *method* inside it: the
arena is not a constraint of the tube (the paper's workspace X) nor of the runner's success
rule. This flies the STT on the Table-2 scenes (2D quad, seeds 0-99, nominal + disturbed) and
the 2D Table-3 cells (first-order robot, n_o 10/50/100/500, 50 trials), and prints per batch
how many runs went more than 0.1 m outside the arena, how many of those counted as successes,
and the largest excursion. Found 2026-12-15 while inspecting the n_o = 500 cell (docs/benchmark.md).
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from stt_offboard.sim.runner import simulate  # noqa: E402
from stt_offboard.sim.scenarios import ARENA_HI_M, ARENA_LO_M  # noqa: E402
from tools.benchmark import (  # noqa: E402
    Job,
    config_for,
    env_obstacle_count,
    failure_cause,
    make_method,
    scenario_for,
)

OUT_M = 0.1


def _run(job: Job) -> tuple[str, int, str, float]:
    sc = scenario_for(job)
    res = simulate(sc, make_method(job.method, sc), config_for(sc, job.disturbed))
    x = res.position_m
    out = float(max(0.0, (ARENA_LO_M - x).max(), (x - ARENA_HI_M).max()))
    return f"{job.method} {job.table}", job.n_obstacles, failure_cause(res, sc, None), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", nargs="+", default=["stt"])
    ap.add_argument("--no-table3", action="store_true")
    args = ap.parse_args()
    jobs = [Job("table2", m, s, 2, env_obstacle_count(s), d, "second_order")
            for m in args.methods for s in range(100) for d in (False, True)]
    if not args.no_table3:
        jobs += [Job("table3", "stt", 100_000 + 1_000 * n + k, 2, n, True, "first_order")
                 for n in (10, 50, 100, 500) for k in range(50)]
    with ProcessPoolExecutor(2) as ex:
        rows = list(ex.map(_run, jobs))
    agg: dict[str, list[float]] = defaultdict(lambda: [0, 0, 0, 0.0])
    for table, n_o, failure, out in rows:
        a = agg[f"{table} n_o={n_o}" if table.endswith("table3") else f"{table} (all)"]
        a[0] += 1
        a[1] += out > OUT_M
        a[2] += out > OUT_M and failure == ""
        a[3] = max(a[3], out)
    for key, (runs, left, ok, worst) in agg.items():
        print(f"{key:24s} runs {runs:3.0f}  left arena > {OUT_M} m: {left:3.0f}  "
              f"of them successes: {ok:3.0f}  max excursion {worst:.2f} m")


if __name__ == "__main__":
    main()
