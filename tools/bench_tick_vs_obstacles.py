#!/usr/bin/env python3
"""Worst-case cost of one control tick vs the number of obstacles NEAR the vehicle.

    python3 tools/bench_tick_vs_obstacles.py [--counts 10 100 500 1000] [--profile quad_3d]
                                             [--seeds 3] [--no-cap] [--json]

Why: Table 3 samples random arenas where most obstacles are far from the vehicle; the
control tick's budget (20 ms at 50 Hz) must hold in the worst scene, where every obstacle is
close. Scene: a 3D leg (0,0,0) → (10,0,0), t_c = 14 s, N static or slow (≤ 0.3 m/s) balls of
radius 0.1-0.25 m placed uniformly in a cylinder of radius 4 m round the path (inside the
T9 drop distance ρ_max + 3.5 m of the centre for most of the flight, so nothing is pruned for
being far), outside the start and target balls. The vehicle is an ideal double integrator
(exact at 50 Hz) flown in closed loop by ``FlightStack.step`` of the profile; every tick's
``step`` is timed with ``perf_counter_ns`` (a tool: wall clock is fine here) and the largest
number of obstacles any kernel was handed is read from the stack's counters
(``FlightStack.work``). ``--no-cap`` flies the profile with ``max_obstacles = 0`` (T18 off).
"""

from __future__ import annotations

import argparse
import gc
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from stt_offboard.core.flight_stack import FlightStack, FlightStackParams, warm_up  # noqa: E402
from stt_offboard.core.profiles import get_profile  # noqa: E402
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask  # noqa: E402

DT_S = 0.02
T_C_S = 14.0
PATH_LEN_M = 10.0
CYLINDER_R_M = 4.0


def scene(n: int, seed: int, dim: int = 3) -> tuple[ReachAvoidTask, ObstacleSet]:
    """The task and its N obstacles at t = 0 (see the module docstring; ``dim`` 2: the
    cylinder's cut by the plane z = 0, a band |y| ≤ 4 m)."""
    rng = np.random.default_rng(seed)
    task = ReachAvoidTask(start_m=(0.0,) * dim, start_radius_m=1.0,
                          target_m=(PATH_LEN_M,) + (0.0,) * (dim - 1), target_radius_m=1.0,
                          t_c_s=T_C_S)
    s = np.asarray(task.start_m)
    eta = np.asarray(task.target_m)
    out: list[np.ndarray] = []
    while len(out) < n:
        x = rng.uniform(-1.0, PATH_LEN_M + 1.0)
        r = CYLINDER_R_M * np.sqrt(rng.uniform(0.0, 1.0))
        phi = rng.uniform(0.0, 2.0 * np.pi)
        p = np.array([x, r * np.cos(phi), r * np.sin(phi)])[:dim]
        if dim == 2:
            p[1] = rng.uniform(-CYLINDER_R_M, CYLINDER_R_M)
        if np.linalg.norm(p - s) < 1.6 or np.linalg.norm(p - eta) < 1.6:
            continue
        out.append(p)
    centres = np.asarray(out)
    v = rng.normal(size=(n, dim))
    v *= (rng.uniform(0.0, 0.3, size=n) / np.maximum(np.linalg.norm(v, axis=1), 1e-9))[:, None]
    return task, ObstacleSet(t_s=0.0, ids=np.arange(n, dtype=np.int64), centres_m=centres,
                             velocities_mps=v, radii_m=rng.uniform(0.1, 0.25, size=n),
                             radius_rates_mps=np.zeros(n))


def fly(params: FlightStackParams, n: int, seed: int, dim: int = 3) -> dict[str, Any]:
    """One closed-loop leg; per-tick wall time of ``FlightStack.step`` and its work counters."""
    task, obs0 = scene(n, seed, dim)
    stack = FlightStack(params)
    stack.reset(task)
    x = np.asarray(task.start_m, dtype=np.float64)
    v = np.zeros(dim)
    ticks = round((T_C_S + 2.0) / DT_S)
    ns = np.empty(ticks)
    cpu_ns = np.empty(ticks)
    clock, cpu = time.perf_counter_ns, time.thread_time_ns
    max_kernel = 0
    gc.collect()
    gc.disable()
    try:
        for k in range(ticks):
            t = k * DT_S
            obs = obs0.extrapolated(t)
            c0, t0 = cpu(), clock()
            tick = stack.step(t, x, v, obs)
            ns[k] = clock() - t0
            cpu_ns[k] = cpu() - c0
            max_kernel = max(max_kernel, stack.work.max_obstacles_to_kernels)
            a = np.asarray(tick.command, dtype=np.float64)
            x = x + v * DT_S + 0.5 * a * DT_S * DT_S
            v = v + a * DT_S
    finally:
        gc.enable()
    gaps = np.linalg.norm(obs0.extrapolated(ticks * DT_S).centres_m - x, axis=1)
    us = ns / 1e3
    return {"n_obstacles": n, "seed": seed, "ticks": ticks,
            "mean_us": float(us.mean()), "p99_us": float(np.percentile(us, 99)),
            "max_us": float(us.max()),
            # thread CPU time: insensitive to preemption by other processes (coarser clock)
            "cpu_p99_us": float(np.percentile(cpu_ns / 1e3, 99)),
            "cpu_max_us": float(cpu_ns.max() / 1e3), "max_obstacles_to_kernels": int(max_kernel),
            "decisions": stack.selector.decisions if stack.selector is not None else 0,
            "reached": bool(np.linalg.norm(x - np.asarray(task.target_m)) <= 1.0),
            "within_4m_at_end": int(np.sum(gaps < 4.0))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--counts", type=int, nargs="+", default=[10, 100, 500, 1000])
    ap.add_argument("--profile", default="quad_3d")
    ap.add_argument("--dim", type=int, choices=(2, 3), default=None,
                    help="scene dimension (default: 2 for quad_2d, else 3)")
    ap.add_argument("--seeds", type=int, default=3, help="scenes per count (seeds 0..N-1)")
    ap.add_argument("--no-cap", action="store_true", help="max_obstacles = 0 (T18 off)")
    ap.add_argument("--cap", type=int, default=None, metavar="K",
                    help="max_obstacles = K instead of the profile's")
    ap.add_argument("--json", action="store_true", help="last line: one JSON object")
    args = ap.parse_args(argv)
    params = get_profile(args.profile)
    if args.no_cap:
        params = replace(params, max_obstacles=0)
    elif args.cap is not None:
        params = replace(params, max_obstacles=args.cap)
    dim = args.dim or (2 if args.profile == "quad_2d" else 3)
    warm_up(params)
    fly(params, 10, 999, dim)  # untimed: first-call paths, caches
    rows: list[dict[str, Any]] = []
    print(f"profile {args.profile}, {dim}D scene, max_obstacles = {params.max_obstacles} "
          f"({'off' if not params.max_obstacles else 'T18 on'})")
    print(f"{'N':>6} {'mean us':>9} {'p99 us':>9} {'max us':>9} {'cpu p99':>9} "
          f"{'cpu max':>9} {'kernel N':>9} {'decisions':>9} reached")
    for n in args.counts:
        runs = [fly(params, n, seed, dim) for seed in range(args.seeds)]
        row = {"n_obstacles": n, "runs": len(runs),
               "mean_us": float(np.mean([r["mean_us"] for r in runs])),
               "p99_us_worst_run": max(r["p99_us"] for r in runs),
               "max_us": max(r["max_us"] for r in runs),
               "cpu_p99_us_worst_run": max(r["cpu_p99_us"] for r in runs),
               "cpu_max_us": max(r["cpu_max_us"] for r in runs),
               "max_obstacles_to_kernels": max(r["max_obstacles_to_kernels"] for r in runs),
               "decisions": sum(r["decisions"] for r in runs),
               "reached": sum(r["reached"] for r in runs)}
        rows.append(row)
        print(f"{n:>6} {row['mean_us']:>9.0f} {row['p99_us_worst_run']:>9.0f} "
              f"{row['max_us']:>9.0f} {row['cpu_p99_us_worst_run']:>9.0f} "
              f"{row['cpu_max_us']:>9.0f} {row['max_obstacles_to_kernels']:>9} "
              f"{row['decisions']:>9} {row['reached']}/{len(runs)}", flush=True)
    if args.json:
        print(json.dumps({"profile": args.profile, "dim": dim,
                          "max_obstacles": params.max_obstacles, "rows": rows}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
