#!/usr/bin/env python3
"""How often a method leaves the arena [0, 9]ⁿ in the benchmark scenes (a check, not a test).

    python3 tools/_arena_check.py [--methods stt apf dwa cbf] [--no-table3]

Found 2026-12-15 while inspecting the n_o = 500 cell (docs/benchmark.md): nothing kept a
method inside the arena and nothing counted leaving it. Since then the baselines get the arena
as a constraint (``make_baseline(..., arena=...)``) and ``tools/benchmark.py`` reports it
itself (per run ``max_outside_m`` / ``left_arena``, failure cause ``left_arena``); this check
uses the same measure (``benchmark.max_outside_m``: vehicle radius included) and the same
methods as the benchmark (``make_method``). It flies the Table-2 scenes (2D quad, seeds 0-99,
nominal + disturbed) and the 2D Table-3 cells (first-order robot, n_o 10/50/100/500, 50
trials, STT), and prints per batch how many runs left the arena at all (> ARENA_TOLERANCE_M),
how many by more than 0.1 m (the threshold of the first count), how many counted as successes
(0 since leaving is a failure) and the largest excursion.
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
from tools.benchmark import (  # noqa: E402
    ARENA_TOLERANCE_M,
    Job,
    config_for,
    env_obstacle_count,
    failure_cause,
    make_method,
    max_outside_m,
    scenario_for,
)

OUT_M = 0.1


def _run(job: Job) -> tuple[str, int, str, float]:
    sc = scenario_for(job)
    method = make_method(job.method, sc)
    res = simulate(sc, method, config_for(sc, job.disturbed))
    cause = failure_cause(res, sc, getattr(method, "stats", None))
    return f"{job.method} {job.table}", job.n_obstacles, cause, max_outside_m(res, sc)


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
    agg: dict[str, list[float]] = defaultdict(lambda: [0, 0, 0, 0, 0.0])
    for table, n_o, failure, out in rows:
        a = agg[f"{table} n_o={n_o}" if table.endswith("table3") else f"{table} (all)"]
        a[0] += 1
        a[1] += out > ARENA_TOLERANCE_M
        a[2] += out > OUT_M
        a[3] += out > ARENA_TOLERANCE_M and failure == ""
        a[4] = max(a[4], out)
    for key, (runs, left, far, ok, worst) in agg.items():
        print(f"{key:24s} runs {runs:3.0f}  left arena: {left:3.0f}  by > {OUT_M} m: {far:3.0f}  "
              f"of them successes: {ok:3.0f}  max excursion {worst:.2f} m")


if __name__ == "__main__":
    main()
