#!/usr/bin/env python3
"""Benchmark of the real-time STT against APF, DWA, CBF and NMPC (paper Tables 2 and 3).

    python3 tools/benchmark.py [--envs N] [--workers K] [--json] [--out DIR]
                               [--methods stt apf dwa cbf nmpc] [--scalability/--no-scalability]
                               [--trials T] [--counts 1 10 50 100 500] [--seed S]

Table 2: N environments from the shared generator (``stt_offboard.sim.scenarios.
random_scenario``), second-order quad (``PointMassQuad``, the scenario's limits) in 2D by
default (horizontal flight at fixed altitude; ``--dim 3`` for 3D), n_o drawn per environment
uniformly in [5, 50] (``env_obstacle_count``), obstacle speeds up to 1 m/s. Why 2D: the
paper's Table-2 path lengths (10.4-11.5 m) fit the 2D task (1,1) → (8,8) (9.9 m straight), not
the 3D one (12.1 m), and 5-50 obstacles of radius 0.1-0.4 m leave the 9 m 3D cube so empty
that every baseline succeeds (docs/benchmark.md has both).
Every method flies every environment twice: *nominal* (no disturbance, no bias, no sensor
noise) and *disturbed* (the scenario's case-study conditions: bounded OU disturbance 0.5 m/s²,
a 0.3 m/s² vertical bias in 3D, position/velocity noise). Actuator lag (50 ms) is part of the
vehicle and present in both.
Table 3: STT only, n_o ∈ counts in 2D (first-order robot) and 3D (second-order quad), T
trials each, disturbed conditions.
Every run goes through ``stt_offboard.sim.runner.simulate``: same vehicle, 50 Hz hold,
disturbance and obstacle information for every method, and the same workspace: every method
gets the scenario's arena [lo, hi]ⁿ, and a run whose vehicle leaves it fails (``left_arena``).
Definitions of every metric: docs/benchmark.md. ``--json``: the last stdout line is one JSON object
{"table2": {method: {...}}, "table3": [...], "meta": {...}}.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from stt_offboard.sim.runner import simulate  # noqa: E402
from stt_offboard.sim.scenarios import Scenario, random_scenario  # noqa: E402
from stt_offboard.sim.types import Method, SimConfig, SimResult, VehicleKind  # noqa: E402

METHODS = ("stt", "apf", "dwa", "cbf", "nmpc")
N_OBSTACLES_RANGE = (5, 50)  # Table 2: n_o ~ U{5..50} per environment (paper §6)
SCALABILITY_COUNTS = (1, 10, 50, 100, 500)
TABLE2_DIM = 2  # see the module docstring
FIGURE_SEED = 4242  # the static scene of the trajectory figure (like the paper's Fig. 5)
FIGURE_OBSTACLES = 15
CURVATURE_MIN_SPEED_MPS = 0.25  # κ is not evaluated below this speed (heading undefined)
INFEASIBLE_BLAME_WINDOW_S = 1.0  # a collision this soon after an infeasible tick is blamed on it
# A run fails with ``left_arena`` if the vehicle's body got further than this outside the arena.
ARENA_TOLERANCE_M = 0.0
# Failure causes in the order they are checked (the first that applies is reported).
FAILURE_CAUSES = ("error", "infeasible", "collision", "left_arena", "timeout")
# Expected relative cost, to start the slow jobs first (better load balance).
_COST = {"nmpc": 50.0, "dwa": 8.0, "cbf": 3.0, "stt": 2.0, "apf": 1.0}


def env_obstacle_count(seed: int) -> int:
    """n_o of Table-2 environment ``seed``: uniform on [5, 50], deterministic per seed.

    The shared generator takes a fixed count; the range of the paper is drawn here (a wrapper,
    not a change to the generator) from a stream independent of the generator's own.
    """
    lo, hi = N_OBSTACLES_RANGE
    return int(np.random.default_rng([seed, 0x5EED]).integers(lo, hi + 1))


@dataclass(frozen=True, slots=True)
class Job:
    """One closed-loop run."""

    table: str  # "table2", "table3" or "figure"
    method: str
    seed: int
    dim: int
    n_obstacles: int
    disturbed: bool
    vehicle: VehicleKind
    max_speed_mps: float = 1.0
    keep_trajectory: bool = False


def make_method(name: str, scenario: Scenario) -> Method:
    """A fresh method for ``scenario`` (its vehicle kind, limits, body radius and arena)."""
    vehicle = scenario.sim_config.vehicle
    radius = scenario.sim_config.vehicle_radius_m
    if name == "stt":
        from stt_offboard.sim.stt_method import stt_for

        return stt_for(scenario)
    from tools.baselines import make_baseline

    return make_baseline(
        name,
        vehicle,
        scenario.limits,
        vehicle_radius_m=radius,
        arena=(scenario.arena_lo_m, scenario.arena_hi_m),
    )


def scenario_for(job: Job) -> Scenario:
    return random_scenario(
        seed=job.seed,
        dim=job.dim,
        n_obstacles=job.n_obstacles,
        max_speed_mps=job.max_speed_mps,
        vehicle=job.vehicle,
    )


def config_for(scenario: Scenario, disturbed: bool) -> SimConfig:
    """Nominal: the scenario's conditions without disturbance, bias and noise; else as is."""
    cfg = scenario.sim_config
    if disturbed:
        return replace(cfg, disturbed=True)
    return replace(
        cfg,
        disturbed=False,
        accel_bias_mps2=None,
        position_noise_std_m=0.0,
        velocity_noise_std_mps=0.0,
    )


# --- metrics ----------------------------------------------------------------------------
def _inside_target(res: SimResult, target: np.ndarray, radius_m: float) -> np.ndarray:
    """Per sample: the true position is inside T = B(η, d_T)."""
    inside: np.ndarray = np.linalg.norm(res.position_m - target, axis=1) <= radius_m
    return inside


def _arrival_index(res: SimResult, target: np.ndarray, radius_m: float) -> int:
    """Index of the first sample inside T, or the last sample if T was never entered."""
    hits = np.flatnonzero(_inside_target(res, target, radius_m))
    return int(hits[0]) if hits.size else res.position_m.shape[0] - 1


def path_length_m(res: SimResult, end: int) -> float:
    """Σ‖x_{k+1} − x_k‖ from t = 0 to sample ``end`` (first entry into T)."""
    if end < 1:
        return 0.0
    return float(np.linalg.norm(np.diff(res.position_m[: end + 1], axis=0), axis=1).sum())


def mean_curvature_per_m(res: SimResult, end: int, dt_s: float) -> float:
    """Mean of κ = ‖v × a‖/‖v‖³ over samples 0..end with ‖v‖ ≥ CURVATURE_MIN_SPEED_MPS.

    v is the true velocity, a its central difference; ‖v × a‖² = ‖v‖²‖a‖² − (v·a)² in any
    dimension. NaN if the vehicle never moved fast enough.
    """
    v = res.velocity_mps[: end + 1]
    if v.shape[0] < 3:
        return math.nan
    a = np.gradient(v, dt_s, axis=0)
    speed = np.linalg.norm(v, axis=1)
    ok = speed >= CURVATURE_MIN_SPEED_MPS
    if not np.any(ok):
        return math.nan
    vv = speed[ok] ** 2
    cross_sq = np.maximum(
        vv * np.einsum("ij,ij->i", a[ok], a[ok]) - np.einsum("ij,ij->i", v[ok], a[ok]) ** 2, 0.0
    )
    return float(np.mean(np.sqrt(cross_sq) / speed[ok] ** 3))


def max_outside_m(res: SimResult, scenario: Scenario) -> float:
    """How far the vehicle's body got outside the arena: max over samples and axes, 0 if never.

    The body is the ball of the vehicle radius r_v around the true position; it is inside the
    arena [lo, hi]ⁿ when lo ≤ x_i − r_v and x_i + r_v ≤ hi on every axis i.
    """
    x = res.position_m
    if x.size == 0:
        return 0.0
    r_v = scenario.sim_config.vehicle_radius_m
    below = float((scenario.arena_lo_m - (x - r_v)).max())
    above = float(((x + r_v) - scenario.arena_hi_m).max())
    return max(0.0, below, above)


def left_arena(res: SimResult, scenario: Scenario) -> bool:
    """The vehicle's body went more than ARENA_TOLERANCE_M outside the arena at some sample."""
    return max_outside_m(res, scenario) > ARENA_TOLERANCE_M


def failure_cause(res: SimResult, scenario: Scenario, stats: Any) -> str:
    """'' for success, else error / infeasible / collision / left_arena / timeout.

    Checked in that order (FAILURE_CAUSES; the first that applies is the cause; definitions in
    docs/benchmark.md). Success: no error, no collision, the vehicle's body never outside the
    arena (``left_arena``: more than ARENA_TOLERANCE_M = 0 m outside it at any sample, vehicle
    radius included, see ``max_outside_m``), and the vehicle entered T by the end of the run
    (t_c + 2 s). Leaving the arena is a failure since 2026-12-15 (issue #4); before, nothing
    kept a method inside it. (Until 2026-12-15 success also required being inside T at the
    very end; that counted a vehicle that reached T and then left it to let an obstacle pass
    as failed, although the generator keeps T clear only at t_c. ``in_target_at_end`` still
    reports the old rule.) A collision within INFEASIBLE_BLAME_WINDOW_S after the method
    reported an infeasible tick (no QP/NLP solution, no admissible DWA sample) is blamed on
    the infeasibility; a run that collided and also left the arena counts as a collision.
    """
    if res.failure in ("error", "infeasible"):
        return res.failure
    if res.collided:
        times = getattr(stats, "infeasible_times_s", None) or []
        if times:
            t_hit = first_collision_t_s(res, scenario)
            if any(t_hit - INFEASIBLE_BLAME_WINDOW_S <= t <= t_hit for t in times):
                return "infeasible"
        return "collision"
    if left_arena(res, scenario):
        return "left_arena"
    if not entered_target(res, scenario):
        return "timeout"
    return ""


def entered_target(res: SimResult, scenario: Scenario) -> bool:
    """The true position was inside T = B(η, d_T) at some sample of the run."""
    task = scenario.task
    return bool(_inside_target(res, np.asarray(task.target_m, float), task.target_radius_m).any())


def first_collision_t_s(res: SimResult, scenario: Scenario) -> float:
    """Time of the first sample with clearance ≤ 0 (the runner's own criterion)."""
    r_v = scenario.sim_config.vehicle_radius_m
    for k, t in enumerate(res.t_s):
        obs = scenario.obstacles.at(float(t))
        if obs.count:
            gap = np.linalg.norm(obs.centres_m - res.position_m[k], axis=1) - obs.radii_m - r_v
            if float(gap.min()) <= 0.0:
                return float(t)
    return math.inf


def _job_identity(job: Job) -> dict[str, Any]:
    """The keys that say which run a row is; error rows and result rows share them, so the
    aggregation groups both the same way."""
    return {
        "table": job.table,
        "method": job.method,
        "seed": job.seed,
        "dim": job.dim,
        "n_obstacles": job.n_obstacles,
        "disturbed": job.disturbed,
    }


def run_job(job: Job) -> dict[str, Any]:
    """Fly one job and reduce it to metrics (picklable; runs in a worker process).

    Any exception outside the runner (scenario, method construction, metrics) becomes an
    ``error`` row with its message: one broken run must not take the benchmark down.
    """
    try:
        return _run_job(job)
    except Exception as exc:  # reported per run, see docstring
        return {
            **_job_identity(job),
            "failure": "error",
            "runner_failure": "error",
            "error": f"{type(exc).__name__}: {exc}",
            "reached": False,
            "entered": False,
            "on_time": False,
            "collided": False,
            "min_clearance_m": math.inf,
            "max_outside_m": math.nan,
            "left_arena": False,
            "path_m": math.nan,
            "curvature_per_m": math.nan,
            "ticks": 0,
            "step_s_sum": 0.0,
            "step_s_sumsq": 0.0,
            "step_s_max": 0.0,
            "step_s_p99": math.nan,
            "infeasible_ticks": 0,
            "wall_s": 0.0,
            "step_s": np.zeros(0, dtype=np.float32),
        }


def _run_job(job: Job) -> dict[str, Any]:
    wall0 = time.perf_counter()
    scenario = scenario_for(job)
    cfg = config_for(scenario, job.disturbed)
    method = make_method(job.method, scenario)
    res = simulate(scenario, method, cfg)
    stats = getattr(method, "stats", None)
    task = scenario.task
    target = np.asarray(task.target_m, float)
    end = _arrival_index(res, target, task.target_radius_m)
    comp = res.step_compute_s
    out: dict[str, Any] = {
        **_job_identity(job),
        "failure": failure_cause(res, scenario, stats),
        "runner_failure": res.failure,
        "reached": bool(res.reached),
        "entered": entered_target(res, scenario),
        "on_time": bool(res.reached_on_time),
        "collided": bool(res.collided),
        "min_clearance_m": float(res.min_clearance_m),
        "max_outside_m": max_outside_m(res, scenario),
        "left_arena": left_arena(res, scenario),
        "path_m": path_length_m(res, end),
        "curvature_per_m": mean_curvature_per_m(res, end, cfg.control_dt_s),
        "ticks": int(comp.shape[0]),
        "step_s_sum": float(comp.sum()),
        "step_s_sumsq": float(np.square(comp).sum()),
        "step_s_max": float(comp.max(initial=0.0)),
        "step_s_p99": float(np.percentile(comp, 99)) if comp.size else math.nan,
        "infeasible_ticks": int(getattr(stats, "infeasible_ticks", 0)) if stats else 0,
        "step_s": comp.astype(np.float32),  # dropped before output (medians only)
        "wall_s": 0.0,
    }
    if job.keep_trajectory:
        out["trajectory"] = res.position_m.tolist()
        obs0 = scenario.obstacles.at(0.0)
        out["obstacles"] = {"centres_m": obs0.centres_m.tolist(), "radii_m": obs0.radii_m.tolist()}
        out["start_m"], out["target_m"] = list(task.start_m), list(task.target_m)
        out["target_radius_m"] = task.target_radius_m
    out["wall_s"] = time.perf_counter() - wall0
    return out


# --- aggregation --------------------------------------------------------------------------
def _finite(x: float) -> float | None:
    return float(x) if isinstance(x, float | int) and math.isfinite(x) else None


def _step_stats_ms(rows: Sequence[dict[str, Any]]) -> tuple[float, float]:
    n = sum(r["ticks"] for r in rows)
    if n == 0:
        return math.nan, math.nan
    s = sum(r["step_s_sum"] for r in rows)
    sq = sum(r["step_s_sumsq"] for r in rows)
    mean = s / n
    var = max(sq / n - mean * mean, 0.0)
    return 1e3 * mean, 1e3 * math.sqrt(var)


def _step_quantile_ms(rows: Sequence[dict[str, Any]], q: float) -> float:
    """Quantile of the per-tick compute time over all ticks of ``rows`` (robust to load)."""
    arrays = [r["step_s"] for r in rows if "step_s" in r and len(r["step_s"])]
    if not arrays:
        return math.nan
    return 1e3 * float(np.percentile(np.concatenate(arrays), q))


def _max_finite(values: Sequence[float]) -> float:
    """Max of the finite values (error rows carry NaN), NaN if none."""
    v = [x for x in values if math.isfinite(x)]
    return max(v) if v else math.nan


def _cause_counts(rows: Sequence[dict[str, Any]]) -> dict[str, int]:
    """Runs per failure cause (every cause present, 0 if none)."""
    return {c: sum(r["failure"] == c for r in rows) for c in FAILURE_CAUSES}


def _run_lists(rows: Sequence[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Which runs failed (seed, condition, cause) and which succeeded late (seed, condition):
    the next reader can re-fly exactly those instead of re-running the table to find them."""
    ordered = sorted(rows, key=lambda r: (r["seed"], r["disturbed"]))
    return {
        "failed_runs": [{"seed": r["seed"], "disturbed": r["disturbed"], "cause": r["failure"]}
                        for r in ordered if r["failure"]],
        "late_runs": [{"seed": r["seed"], "disturbed": r["disturbed"]}
                      for r in ordered if not r["failure"] and not r["on_time"]],
    }


def _mean_sd(values: Sequence[float]) -> tuple[float, float]:
    v = np.asarray([x for x in values if math.isfinite(x)], float)
    if v.size == 0:
        return math.nan, math.nan
    return float(v.mean()), float(v.std())


def aggregate_table2(rows: Sequence[dict[str, Any]], methods: Sequence[str]) -> dict[str, Any]:
    table: dict[str, Any] = {}
    for m in methods:
        mine = [r for r in rows if r["method"] == m and r["table"] == "table2"]
        if not mine:
            continue
        nom = [r for r in mine if not r["disturbed"]]
        dis = [r for r in mine if r["disturbed"]]
        step_mean, step_sd = _step_stats_ms(mine)
        path_mean, path_sd = _mean_sd([r["path_m"] for r in mine])
        curv_mean, curv_sd = _mean_sd([r["curvature_per_m"] for r in mine])
        causes = _cause_counts(mine)
        table[m] = {
            "runs": len(mine),
            "success_nominal": sum(r["failure"] == "" for r in nom) / max(len(nom), 1),
            "success_disturbed": sum(r["failure"] == "" for r in dis) / max(len(dis), 1),
            "on_time": sum(r["on_time"] for r in mine) / len(mine),
            "in_target_at_end": sum(r["reached"] for r in mine) / len(mine),
            "on_time_nominal": sum(r["on_time"] for r in nom) / max(len(nom), 1),
            "on_time_disturbed": sum(r["on_time"] for r in dis) / max(len(dis), 1),
            "step_ms_mean": step_mean,
            "step_ms_sd": step_sd,
            "step_ms_median": _step_quantile_ms(mine, 50.0),
            "step_ms_p99": _step_quantile_ms(mine, 99.0),
            "step_ms_max": 1e3 * max(r["step_s_max"] for r in mine),
            "path_m_mean": path_mean,
            "path_m_sd": path_sd,
            "curvature_mean": curv_mean,
            "curvature_sd": curv_sd,
            "min_clearance_m": min(r["min_clearance_m"] for r in mine),
            "min_clearance_m_mean": float(np.mean([r["min_clearance_m"] for r in mine])),
            "left_arena": sum(r["left_arena"] for r in mine),
            "max_outside_m": _max_finite([r["max_outside_m"] for r in mine]),
            "failures": causes,
            "infeasible_ticks": sum(r["infeasible_ticks"] for r in mine),
            **_run_lists(mine),
        }
    return table


def aggregate_table3(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    keys = sorted(
        {(r["method"], r["dim"], r["n_obstacles"]) for r in rows if r["table"] == "table3"}
    )
    for method, dim, n_o in keys:
        mine = [
            r
            for r in rows
            if r["table"] == "table3"
            and r["method"] == method
            and r["dim"] == dim
            and r["n_obstacles"] == n_o
        ]
        step_mean, step_sd = _step_stats_ms(mine)
        clear = [r["min_clearance_m"] for r in mine]
        out.append(
            {
                "method": method,
                "dim": dim,
                "n_obstacles": n_o,
                "trials": len(mine),
                "success": sum(r["failure"] == "" for r in mine) / len(mine),
                "on_time": sum(r["on_time"] for r in mine) / len(mine),
                "in_target_at_end": sum(r["reached"] for r in mine) / len(mine),
                "collisions": sum(r["collided"] for r in mine),
                "min_clearance_m": min(clear),
                "min_clearance_m_mean": float(np.mean(clear)),
                "step_ms_mean": step_mean,
                "step_ms_sd": step_sd,
                "step_ms_median": _step_quantile_ms(mine, 50.0),
                "step_ms_p99_max": 1e3 * float(np.nanmax([r["step_s_p99"] for r in mine] + [0.0])),
                "run_compute_s_mean": float(np.mean([r["step_s_sum"] for r in mine])),
                "left_arena": sum(r["left_arena"] for r in mine),
                "max_outside_m": _max_finite([r["max_outside_m"] for r in mine]),
                "failures": _cause_counts(mine),
                **_run_lists(mine),
            }
        )
    return out


def first_below_full_success(table3: Sequence[dict[str, Any]]) -> dict[str, int | None]:
    """Per (method, dim): the smallest n_o whose success is below 100 % (None: never)."""
    res: dict[str, int | None] = {}
    for row in table3:
        key = f"{row['method']}_{row['dim']}d"
        res.setdefault(key, None)
        if row["success"] < 1.0 and res[key] is None:
            res[key] = row["n_obstacles"]
    return res


def _json_clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _json_clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_clean(v) for v in obj]
    if isinstance(obj, float):
        return _finite(obj)
    return obj


# --- output ----------------------------------------------------------------------------
def _pct(x: float) -> str:
    return f"{100.0 * x:.1f}" if math.isfinite(x) else "-"


def _num(x: float, fmt: str = ".3f") -> str:
    return format(x, fmt) if isinstance(x, float | int) and math.isfinite(x) else "-"


def markdown_table2(table2: dict[str, Any]) -> str:
    lines = [
        "| Method | step ms mean | step ms SD | step ms median | path m mean | path m SD "
        "| curvature mean (1/m) | curvature SD | success nominal % | success disturbed % "
        "| on time % | in T at end % "
        "| min clearance m | runs left arena | max outside m "
        "| collision | left_arena | timeout | infeasible | error |",
        "|---|" + "---|" * 19,
    ]
    for m, r in table2.items():
        f = r["failures"]
        lines.append(
            f"| {m} | {_num(r['step_ms_mean'])} | {_num(r['step_ms_sd'])} "
            f"| {_num(r['step_ms_median'])} "
            f"| {_num(r['path_m_mean'], '.2f')} | {_num(r['path_m_sd'], '.2f')} "
            f"| {_num(r['curvature_mean'])} | {_num(r['curvature_sd'])} "
            f"| {_pct(r['success_nominal'])} | {_pct(r['success_disturbed'])} "
            f"| {_pct(r['on_time'])} | {_pct(r['in_target_at_end'])} "
            f"| {_num(r['min_clearance_m'])} | {r['left_arena']} "
            f"| {_num(r['max_outside_m'])} | {f['collision']} | {f['left_arena']} "
            f"| {f['timeout']} | {f['infeasible']} | {f['error']} |"
        )
    return "\n".join(lines)


def _markdown_run_lists(table2: dict[str, Any]) -> list[str]:
    """One line per method with its failing runs (seed:n|d cause) and its late successes."""
    lines = []
    for method, row in table2.items():
        failed = ", ".join(f"{f['seed']}:{'d' if f['disturbed'] else 'n'} {f['cause']}"
                           for f in row["failed_runs"]) or "none"
        late = ", ".join(f"{f['seed']}:{'d' if f['disturbed'] else 'n'}"
                         for f in row["late_runs"]) or "none"
        lines.append(f"- {method}: failed {failed}; late {late}")
    return [*lines, ""] if lines else []


def markdown_table3(table3: Sequence[dict[str, Any]]) -> str:
    lines = [
        "| method | dim | n_o | trials | success % | on time % | in T at end % "
        "| collisions | runs left arena | min clearance m "
        "| mean min clearance m | step ms mean | step ms SD | step ms median "
        "| step p99 ms (worst run) "
        "| compute per run s |",
        "|---|" + "---|" * 15,
    ]
    for r in table3:
        lines.append(
            f"| {r['method']} | {r['dim']} | {r['n_obstacles']} | {r['trials']} "
            f"| {_pct(r['success'])} | {_pct(r['on_time'])} | {_pct(r['in_target_at_end'])} "
            f"| {r['collisions']} | {r['left_arena']} | {_num(r['min_clearance_m'])} "
            f"| {_num(r['min_clearance_m_mean'])} | {_num(r['step_ms_mean'])} "
            f"| {_num(r['step_ms_sd'])} | {_num(r['step_ms_median'])} "
            f"| {_num(r['step_ms_p99_max'])} "
            f"| {_num(r['run_compute_s_mean'])} |"
        )
    return "\n".join(lines)


def write_figures(
    out: Path,
    fig_rows: Sequence[dict[str, Any]],
    table3: Sequence[dict[str, Any]],
    table2_rows: Sequence[dict[str, Any]],
) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    written: list[str] = []
    if fig_rows:
        ref = fig_rows[0]
        planes = [(0, 1, "x-y")] if len(ref["start_m"]) == 2 else [(0, 1, "x-y"), (0, 2, "x-z")]
        fig, axes_arr = plt.subplots(1, len(planes), figsize=(6.5 * len(planes), 6), squeeze=False)
        axes = list(axes_arr[0])
        for ax, (i, j, lab) in zip(axes, planes, strict=True):
            for c, r in zip(
                ref["obstacles"]["centres_m"], ref["obstacles"]["radii_m"], strict=True
            ):
                ax.add_patch(Circle((c[i], c[j]), r, color="0.6", alpha=0.5))
            ax.add_patch(
                Circle(
                    (ref["target_m"][i], ref["target_m"][j]),
                    ref["target_radius_m"],
                    fill=False,
                    ls="--",
                    color="g",
                )
            )
            for row in fig_rows:
                traj = np.asarray(row["trajectory"])
                tag = "" if row["failure"] == "" else f" ({row['failure']})"
                ax.plot(
                    traj[:, i],
                    traj[:, j],
                    lw=1.8 if row["method"] == "stt" else 1.2,
                    label=f"{row['method']}{tag}",
                )
            ax.set_aspect("equal")
            ax.set_title(f"static scene, {len(ref['obstacles']['radii_m'])} obstacles ({lab})")
            ax.set_xlabel(f"axis {i} [m]")
            ax.set_ylabel(f"axis {j} [m]")
        axes[0].legend(loc="upper left", fontsize=8)
        fig.tight_layout()
        p = out / "trajectories.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p.name)
    if table3 or table2_rows:
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
        for method, dim in sorted({(r["method"], r["dim"]) for r in table3}):
            rows = [r for r in table3 if r["method"] == method and r["dim"] == dim]
            n = [r["n_obstacles"] for r in rows]
            ax1.plot(n, [100 * r["success"] for r in rows], "o-", label=f"{method} {dim}D (T3)")
            ax2.plot(n, [r["step_ms_mean"] for r in rows], "o-", label=f"{method} {dim}D (T3)")
        bins = [(5, 20), (21, 35), (36, 50)]
        for method in sorted({r["method"] for r in table2_rows}):
            xs, succ, step = [], [], []
            for lo, hi in bins:
                sel = [
                    r for r in table2_rows if r["method"] == method and lo <= r["n_obstacles"] <= hi
                ]
                if sel:
                    xs.append(0.5 * (lo + hi))
                    succ.append(100 * sum(r["failure"] == "" for r in sel) / len(sel))
                    step.append(_step_stats_ms(sel)[0])
            ax1.plot(xs, succ, "s--", alpha=0.7, label=f"{method} 3D (T2, binned)")
            ax2.plot(xs, step, "s--", alpha=0.7, label=f"{method} 3D (T2, binned)")
        ax1.set_xscale("log")
        ax2.set_xscale("log")
        ax2.set_yscale("log")
        ax1.set_xlabel("n_o")
        ax2.set_xlabel("n_o")
        ax1.set_ylabel("success %")
        ax2.set_ylabel("mean step time [ms]")
        ax1.legend(fontsize=7)
        ax2.legend(fontsize=7)
        fig.tight_layout()
        p = out / "scaling.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p.name)
    return written


# --- main -----------------------------------------------------------------------------
def build_jobs(args: argparse.Namespace) -> list[Job]:
    jobs: list[Job] = []
    for i in range(args.envs):
        seed = args.seed + i
        n_o = env_obstacle_count(seed)
        for m in args.methods:
            for dist in (False, True):
                jobs.append(Job("table2", m, seed, args.dim, n_o, dist, "second_order"))
    if args.figure:
        for m in args.methods:
            jobs.append(
                Job(
                    "figure",
                    m,
                    FIGURE_SEED,
                    args.dim,
                    FIGURE_OBSTACLES,
                    False,
                    "second_order",
                    max_speed_mps=0.0,
                    keep_trajectory=True,
                )
            )
    if args.scalability:
        for dim in (2, 3):
            vehicle: VehicleKind = "first_order" if dim == 2 else "second_order"
            for n_o in args.counts:
                for k in range(args.trials):
                    for m in args.scalability_methods:
                        jobs.append(
                            Job("table3", m, 100_000 + 1_000 * n_o + k, dim, n_o, True, vehicle)
                        )
    # slow first: NMPC, then many-obstacle runs
    jobs.sort(key=lambda j: -_COST.get(j.method, 1.0) * (1 + j.n_obstacles / 50))
    return jobs


def _git_describe() -> str:
    """Commit and dirty flag of the tree the numbers came from."""
    import subprocess

    try:
        head = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(ROOT), "status", "--porcelain"],
            capture_output=True,
            text=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return f"{head}{'-dirty' if dirty else ''}"


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--envs", type=int, default=10, help="Table-2 environments (paper: 100)")
    p.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--json", action="store_true", help="last stdout line: one JSON object")
    p.add_argument("--out", type=Path, default=Path("out/benchmark"))
    p.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    p.add_argument(
        "--scalability",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="run Table 3 (STT vs n_o)",
    )
    p.add_argument("--scalability-methods", nargs="+", default=["stt"], choices=METHODS)
    p.add_argument("--trials", type=int, default=50, help="Table-3 trials per (dim, n_o)")
    p.add_argument("--counts", type=int, nargs="+", default=list(SCALABILITY_COUNTS))
    p.add_argument("--seed", type=int, default=0, help="first Table-2 environment seed")
    p.add_argument(
        "--dim",
        type=int,
        default=TABLE2_DIM,
        choices=[2, 3],
        help="Table-2 dimension (second-order quad in both; 2D = fixed altitude)",
    )
    p.add_argument(
        "--figure",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="fly the static figure scene and write PNGs",
    )
    args = p.parse_args(argv)
    if args.envs < 0 or args.trials < 1 or args.workers < 1:
        p.error(
            f"need --envs ≥ 0, --trials ≥ 1, --workers ≥ 1 (got {args.envs}, "
            f"{args.trials}, {args.workers})"
        )
    if any(c < 0 for c in args.counts):
        p.error(f"--counts must be ≥ 0, got {args.counts}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    jobs = build_jobs(args)
    # Import every method before forking workers: they all fly one snapshot of the code, and
    # the commit is read at the same moment (a tree edited during a long run must not relabel it).
    for name in {j.method for j in jobs}:
        make_method(name, scenario_for(Job("probe", name, 0, 2, 1, False, "second_order")))
    git_at_start = _git_describe()
    wall0 = time.perf_counter()
    log = sys.stderr if args.json else sys.stdout
    print(f"benchmark: {len(jobs)} runs on {args.workers} worker(s)", file=log, flush=True)
    rows: list[dict[str, Any]] = []
    if args.workers == 1:
        rows = [run_job(j) for j in jobs]
    else:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            for k, row in enumerate(pool.map(run_job, jobs, chunksize=1), 1):
                rows.append(row)
                if k % max(1, len(jobs) // 10) == 0:
                    print(
                        f"  {k}/{len(jobs)} runs done ({time.perf_counter() - wall0:.0f} s)",
                        file=log,
                        flush=True,
                    )
    wall = time.perf_counter() - wall0
    table2 = aggregate_table2(rows, args.methods)
    table3 = aggregate_table3(rows)
    fig_rows = sorted(
        [r for r in rows if r["table"] == "figure"], key=lambda r: METHODS.index(r["method"])
    )
    meta = {
        "git": git_at_start,
        "envs": args.envs,
        "workers": args.workers,
        "methods": list(args.methods),
        "table2_dim": args.dim,
        "table2_vehicle": "second_order",
        "n_obstacles_range": list(N_OBSTACLES_RANGE),
        "trials": args.trials if args.scalability else 0,
        "counts": list(args.counts),
        "wall_s": wall,
        "runs": len(rows),
        "first_n_o_below_100pct": first_below_full_success(table3),
        "figure": [
            {"method": r["method"], "failure": r["failure"], "path_m": r["path_m"]}
            for r in fig_rows
        ],
        "worker_wall_s": sum(r["wall_s"] for r in rows),
        "errors": [f"{r['method']} seed {r['seed']}: {r['error']}" for r in rows if "error" in r][
            :20
        ],
    }
    args.out.mkdir(parents=True, exist_ok=True)
    md = [
        "# Benchmark results",
        "",
        f"`python3 tools/benchmark.py --envs {args.envs} --workers {args.workers}"
        f"{'' if args.scalability else ' --no-scalability'} --trials {args.trials}`"
        f" — {len(rows)} runs, wall {wall:.0f} s",
        "",
        f"## Table 2 ({args.dim}D second-order quad, n_o ∈ [5, 50], {args.envs} environments,"
        " nominal + disturbed)",
        "",
        markdown_table2(table2),
        "",
        *_markdown_run_lists(table2),
    ]
    if table3:
        md += [
            "## Table 3 (scalability, disturbed; 2D first-order robot, 3D second-order quad)",
            "",
            markdown_table3(table3),
            "",
            f"First n_o below 100 % success: {meta['first_n_o_below_100pct']}",
            "",
        ]
    (args.out / "results.md").write_text("\n".join(md))
    meta["figures"] = write_figures(
        args.out, fig_rows, table3, [r for r in rows if r["table"] == "table2"]
    )
    for r in rows:
        r.pop("step_s", None)
    result = _json_clean({"table2": table2, "table3": table3, "meta": meta})
    (args.out / "results.json").write_text(json.dumps(result, indent=1))
    if args.json:
        print(json.dumps(result))
    else:
        print("\n".join(md))
        print(f"wrote {args.out}/results.md, results.json, {', '.join(meta['figures'])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
