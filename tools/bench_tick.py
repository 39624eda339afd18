#!/usr/bin/env python3
"""Per-tick cost of the STT (look-ahead + tube.step + funnel.update) against a simple APF step.

    python3 tools/bench_tick.py [--json] [--ticks N] [--counts 1 10 50 100 1000] [--dims 2 3]
                                [--profile DIM:N_O]

Scenes: the case-study mission (2D: first-order robot, (1,1) → (8,8), t_c = 18 s; 3D:
second-order quad, (1,1,1) → (8,8,8), t_c = 16 s) with n_o random moving obstacles from the
shared generator (``random_scenario``, speeds up to 1 m/s). The STT flies the vehicle in
closed loop (``PointMassQuad`` / ``FirstOrderRobot``, nominal conditions), so ticks with and
without active obstacles are both sampled; missions with consecutive seeds are flown until
``--ticks`` ticks are timed, after one untimed warm-up mission (~900 ticks).
Only the look-ahead side selection (``SideSelector.before_step``, T14, counted in the tube's
share and reported alone as ``lookahead_mean_us``), ``tube.step(t, obstacles)``,
``funnel.update(t, x, v, Γ)`` (with the target approach's ``apply`` before it, C8) and the
collision guard on its command (C7,
``CollisionGuard.filter``, reported alone as ``guard_mean_us``) are timed, with
``time.perf_counter_ns`` around each tick; the obstacle sets are computed before timing.
The APF step (``tools.baselines.apf.apf_step``) is timed on exactly the same recorded
inputs (state and obstacle set of each tick). Both know the scenario's arena [0, 9]^n: the
tube as its workspace X (T13, the faces as virtual obstacles), the APF as wall repulsion.

Every row carries how the tube's kernels ran, "kernel" (numba, or python with
STT_OFFBOARD_NO_NUMBA=1). The untimed warm-up mission also compiles (or loads) the numba
kernels, outside the timed region.
``--json``: one line, a JSON list of {"method", "dim", "n_obstacles", "kernel", "mean_us",
"p99_us", ...}.
``--profile 3:50``: cProfile of the STT tick for that case (top functions by own time).
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import io
import json
import pstats
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from stt_offboard.core.funnel import FunnelController  # noqa: E402
from stt_offboard.core.guard import CollisionGuard  # noqa: E402
from stt_offboard.core.lookahead import SideSelector  # noqa: E402
from stt_offboard.core.target_approach import TargetApproach  # noqa: E402
from stt_offboard.core.tube import SpatiotemporalTube  # noqa: E402
from stt_offboard.core.types import FloatArray, ObstacleSet  # noqa: E402
from stt_offboard.sim.runner import build_vehicle  # noqa: E402
from stt_offboard.sim.scenarios import Scenario, random_scenario  # noqa: E402
from stt_offboard.sim.types import VehicleKind  # noqa: E402
from tools.baselines.apf import ApfParams, apf_step  # noqa: E402
from tools.baselines.common import cruise_speed_mps  # noqa: E402

COUNTS = (1, 10, 50, 100, 1000)
SEED0 = 7000


def _scene(dim: int, n_obstacles: int, seed: int) -> Scenario:
    vehicle: VehicleKind = "first_order" if dim == 2 else "second_order"
    return random_scenario(seed=seed, dim=dim, n_obstacles=n_obstacles, vehicle=vehicle)


Inputs = list[tuple[float, FloatArray, FloatArray, ObstacleSet]]


def _fly(
    sc: Scenario, timed: bool, profiler: cProfile.Profile | None = None,
) -> tuple[list[tuple[int, int, int, int]], Inputs, list[bool]]:
    """One closed-loop STT mission.

    Returns per-tick (tube ns incl. the look-ahead, funnel ns, thread CPU ns of both,
    look-ahead ns), the recorded inputs and
    "obstacle active" flags.
    With ``profiler``, only the timed region (tube + funnel) is profiled.
    """
    cfg = replace(
        sc.sim_config,
        disturbed=False,
        accel_bias_mps2=None,
        position_noise_std_m=0.0,
        velocity_noise_std_mps=0.0,
    )
    dt = cfg.control_dt_s
    n = round((sc.task.t_c_s + 2.0) / dt)
    obs_sets = [sc.obstacles.at(k * dt) for k in range(n)]
    vehicle = build_vehicle(sc, cfg)
    vehicle.reset(np.asarray(sc.task.start_m, float), np.zeros(sc.task.dim))
    tube = SpatiotemporalTube(sc.task, sc.tube_params)
    funnel = FunnelController(sc.funnel_params, sc.limits, sc.task.dim)
    # the collision guard (C7) on the funnel's command, as in every scenario's SttMethod
    guard = None if sc.guard is None else CollisionGuard(
        sc.guard, sc.limits, sc.task.dim, sc.funnel_params.order,
        vehicle_radius_m=sc.tube_params.vehicle_radius_m, workspace=sc.task.workspace)
    # the target approach (C8) hands the funnel a sub-ball near t_c (timed with the funnel)
    approach = None if sc.target_approach is None else TargetApproach(sc.target_approach,
                                                                       sc.task)
    # the look-ahead side selection (T14) is part of the STT tick in every scenario
    selector = None if sc.lookahead is None else SideSelector(sc.lookahead)
    clock = time.perf_counter_ns
    cpu = time.thread_time_ns
    ns: list[tuple[int, int, int, int, int]] = []
    inputs: Inputs = []
    active: list[bool] = []
    for k in range(n):
        t = k * dt
        x, v, obs = vehicle.position_m, vehicle.velocity_mps, obs_sets[k]
        if profiler is not None:
            profiler.enable()
        c0 = cpu()
        t0 = clock()
        if selector is not None:
            selector.before_step(tube, obs)
        ta = clock()
        sample = tube.step(t, obs)
        t1 = clock()
        tracked = sample if approach is None else approach.apply(t, x, sample)
        out = funnel.update(t, x, v, tracked)
        t2 = clock()
        command = out.command if guard is None else guard.filter(out.command, x, v, obs).command
        t3 = clock()
        c1 = cpu()
        if profiler is not None:
            profiler.disable()
        if timed:
            ns.append((t1 - t0, t2 - t1, c1 - c0, ta - t0, t3 - t2))
            inputs.append((t, x, v, obs))
            active.append(sample.active_obstacles > 0)
        vehicle.step(command, dt)
    return ns, inputs, active


def _apf_ns(sc: Scenario, inputs: Inputs) -> list[tuple[int, int]]:
    """Per-tick (wall ns, thread CPU ns) of ``apf_step`` on the recorded inputs."""
    params = ApfParams()
    cap = cruise_speed_mps(sc.task, sc.limits)
    target = np.asarray(sc.task.target_m, float)
    second = sc.sim_config.vehicle == "second_order"
    # the same workspace as the STT's tube (the scenario's arena; body radius 0 here)
    r_v = sc.sim_config.vehicle_radius_m
    arena = (sc.arena_lo_m + r_v, sc.arena_hi_m - r_v)
    clock = time.perf_counter_ns
    cpu = time.thread_time_ns
    out: list[tuple[int, int]] = []
    for _t, x, v, obs in inputs:
        c0 = cpu()
        t0 = clock()
        apf_step(x, v, target, obs.centres_m, obs.radii_m, params, cap, second_order=second,
                 arena=arena)
        t1 = clock()
        out.append((t1 - t0, cpu() - c0))
    return out


def _row(
    method: str,
    dim: int,
    n_o: int,
    ns: Sequence[int],
    cpu_ns: Sequence[int],
    extra: dict[str, Any],
) -> dict[str, Any]:
    us = np.asarray(ns, dtype=np.float64) / 1e3
    cpu_us = np.asarray(cpu_ns, dtype=np.float64) / 1e3
    return {
        "method": method,
        "dim": dim,
        "n_obstacles": n_o,
        "ticks": int(us.size),
        "mean_us": float(us.mean()),
        "p99_us": float(np.percentile(us, 99)),
        "median_us": float(np.median(us)),
        "max_us": float(us.max()),
        # thread CPU time: insensitive to preemption on a loaded machine (coarser clock)
        "cpu_mean_us": float(cpu_us.mean()),
        "cpu_median_us": float(np.median(cpu_us)),
        **extra,
    }


def bench_case(dim: int, n_o: int, ticks: int) -> list[dict[str, Any]]:
    """STT and APF rows for one (dim, n_o)."""
    sc0 = _scene(dim, n_o, SEED0 - 1)
    # warm-up mission (caches, branch paths, numba compile/load)
    _fly(sc0, timed=False)
    used = SpatiotemporalTube(sc0.task, sc0.tube_params).kernel
    gc.collect()
    stt_ns: list[tuple[int, int, int, int, int]] = []
    apf_ns: list[tuple[int, int]] = []
    active: list[bool] = []
    seed = SEED0
    while len(stt_ns) < ticks:
        sc = _scene(dim, n_o, seed)
        ns, inputs, act = _fly(sc, timed=True)
        keep = min(len(ns), ticks - len(stt_ns))
        stt_ns += ns[:keep]
        active += act[:keep]
        apf_ns += _apf_ns(sc, inputs[:keep])
        seed += 1
    parts = np.asarray(stt_ns, dtype=np.float64) / 1e3
    extra = {"kernel": used, "missions": seed - SEED0,
             "active_tick_fraction": float(np.mean(active))}
    stt_extra = {
        **extra,
        "tube_mean_us": float(parts[:, 0].mean()),
        "funnel_mean_us": float(parts[:, 1].mean()),
        "tube_median_us": float(np.median(parts[:, 0])),
        "funnel_median_us": float(np.median(parts[:, 1])),
        "lookahead_mean_us": float(parts[:, 3].mean()),
        "guard_mean_us": float(parts[:, 4].mean()),
    }
    total = [a + b + g for a, b, _, _, g in stt_ns]
    return [
        _row("stt", dim, n_o, total, [c for _, _, c, _, _ in stt_ns], stt_extra),
        _row("apf", dim, n_o, [w for w, _ in apf_ns], [c for _, c in apf_ns], extra),
    ]


def profile_case(dim: int, n_o: int, ticks: int) -> str:
    """cProfile of the timed region only (tube.step + funnel.update), top 30 by own time."""
    _fly(_scene(dim, n_o, SEED0 - 1), timed=False)
    prof = cProfile.Profile()
    done = 0
    seed = SEED0
    while done < ticks:
        ns, _, _ = _fly(_scene(dim, n_o, seed), timed=True, profiler=prof)
        done += len(ns)
        seed += 1
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(30)
    return buf.getvalue()


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="per-tick cost of tube.step + funnel.update vs APF")
    p.add_argument("--json", action="store_true")
    p.add_argument("--ticks", type=int, default=2000, help="timed ticks per case")
    p.add_argument("--counts", type=int, nargs="+", default=list(COUNTS))
    p.add_argument("--dims", type=int, nargs="+", default=[2, 3], choices=[2, 3])
    p.add_argument("--profile", metavar="DIM:N_O", help="cProfile one case instead")
    args = p.parse_args(argv)
    if args.ticks < 1:
        p.error(f"--ticks must be ≥ 1, got {args.ticks}")
    if args.profile:
        dim_s, n_s = args.profile.split(":")
        print(profile_case(int(dim_s), int(n_s), args.ticks))
        return 0
    rows: list[dict[str, Any]] = []
    for dim in args.dims:
        for n_o in args.counts:
            rows += bench_case(dim, n_o, args.ticks)
    if args.json:
        print(json.dumps(rows))
        return 0
    print(
        f"{'method':6} {'dim':>3} {'n_o':>5} {'ticks':>6} {'mean µs':>9} {'p99 µs':>9} "
        f"{'median µs':>10} {'max µs':>9} {'tube µs':>8} {'(look µs)':>9} {'funnel µs':>9} "
        f"{'guard µs':>8} {'cpu µs':>7} "
        f"{'active':>6} {'kernel':>6}"
    )
    for r in rows:
        print(
            f"{r['method']:6} {r['dim']:>3} {r['n_obstacles']:>5} {r['ticks']:>6} "
            f"{r['mean_us']:>9.1f} {r['p99_us']:>9.1f} {r['median_us']:>10.1f} {r['max_us']:>9.1f}"
            f" {r.get('tube_mean_us', float('nan')):>8.1f}"
            f" {r.get('lookahead_mean_us', float('nan')):>9.1f}"
            f" {r.get('funnel_mean_us', float('nan')):>9.1f}"
            f" {r.get('guard_mean_us', float('nan')):>8.1f} {r['cpu_mean_us']:>7.1f}"
            f" {r['active_tick_fraction']:>6.2f} {r['kernel']:>6}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
