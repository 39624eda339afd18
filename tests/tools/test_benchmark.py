"""tools/benchmark.py: metric definitions and a tiny end-to-end run with well-formed JSON."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stt_offboard.sim.types import SimResult
from tools.benchmark import (
    METHODS,
    Job,
    env_obstacle_count,
    mean_curvature_per_m,
    path_length_m,
    run_job,
)

ROOT = Path(__file__).resolve().parents[2]


def _result(pos: np.ndarray, vel: np.ndarray, dt: float) -> SimResult:
    k = pos.shape[0]
    return SimResult(
        method="x",
        t_s=np.arange(k) * dt,
        position_m=pos,
        velocity_mps=vel,
        command=np.zeros_like(pos),
        step_compute_s=np.zeros(k),
        min_clearance_m=math.inf,
        collided=False,
        reached_on_time=True,
        reached=True,
        failure="",
    )


def test_circle_has_curvature_one_over_radius_and_its_length() -> None:
    dt, r, w = 0.02, 2.0, 0.5
    t = np.arange(0, 4.0, dt)
    pos = np.stack([r * np.cos(w * t), r * np.sin(w * t), 0.3 * t], axis=1)
    vel = np.stack([-r * w * np.sin(w * t), r * w * np.cos(w * t), 0.3 + 0 * t], axis=1)
    res = _result(pos, vel, dt)
    # helix: κ = r w² / (r² w² + c²)^{1}; with c = 0.3: 0.5 / (1 + 0.09)
    assert mean_curvature_per_m(res, len(t) - 1, dt) == pytest.approx(0.5 / 1.09, rel=1e-3)
    assert path_length_m(res, len(t) - 1) == pytest.approx(np.hypot(r * w, 0.3) * t[-1], rel=1e-3)


def test_curvature_ignores_hovering_samples() -> None:
    dt = 0.02
    vel = np.zeros((50, 2))
    vel[:, 0] = 1e-3 * np.sin(np.arange(50))  # jitter at hover: κ would explode
    res = _result(np.cumsum(vel * dt, axis=0), vel, dt)
    assert math.isnan(mean_curvature_per_m(res, 49, dt))


def test_env_counts_deterministic() -> None:
    assert [env_obstacle_count(s) for s in range(10)] == [env_obstacle_count(s) for s in range(10)]


# Methods without the optional ``bench`` extra (CBF/NMPC need osqp/casadi), so CI runs it.
TABLE2_METHODS = ("stt", "apf", "dwa")
TABLE3_METHOD = "stt"


@pytest.mark.slow
def test_tiny_benchmark_json(tmp_path: Path) -> None:
    script = str(ROOT / "tools" / "benchmark.py")
    cmd = [sys.executable, script, "--envs", "2", "--methods", *TABLE2_METHODS]
    cmd += ["--scalability-methods", TABLE3_METHOD, "--trials", "1", "--counts", "1", "10"]
    cmd += ["--workers", "2", "--json", "--out", str(tmp_path)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-2000:]
    doc = json.loads(proc.stdout.strip().splitlines()[-1])
    assert set(doc) >= {"table2", "table3"}
    assert set(doc["table2"]) == set(TABLE2_METHODS)
    assert set(doc["table2"]) <= set(METHODS)
    keys = {
        "success_nominal",
        "success_disturbed",
        "step_ms_mean",
        "step_ms_sd",
        "path_m_mean",
        "curvature_mean",
        "min_clearance_m",
        "on_time",
        "failures",
        "left_arena",
        "max_outside_m",
    }
    causes = {"collision", "left_arena", "timeout", "infeasible", "error"}
    for row in doc["table2"].values():
        assert keys <= set(row)
        assert row["runs"] == 4  # 2 environments x (nominal, disturbed)
        assert 0.0 <= row["success_nominal"] <= 1.0
        assert set(row["failures"]) == causes
        assert 0 <= row["failures"]["left_arena"] <= row["left_arena"] <= row["runs"]
        assert row["max_outside_m"] >= 0.0
        assert row["step_ms_mean"] > 0.0
        # the failing and the late runs by name, consistent with the counts
        assert len(row["failed_runs"]) == sum(row["failures"].values())
        assert all(f["cause"] in causes and f["seed"] in (0, 1) for f in row["failed_runs"])
        successes = row["runs"] - len(row["failed_runs"])
        assert 0 <= len(row["late_runs"]) <= successes
    t3 = doc["table3"]
    assert {(r["dim"], r["n_obstacles"]) for r in t3} == {(2, 1), (2, 10), (3, 1), (3, 10)}
    assert all(r["method"] == TABLE3_METHOD and r["trials"] == 1 for r in t3)
    assert all(set(r["failures"]) == causes and 0 <= r["left_arena"] <= 1 for r in t3)
    assert all(len(r["failed_runs"]) == sum(r["failures"].values()) for r in t3)
    md = (tmp_path / "results.md").read_text()
    assert "runs left arena" in md and "max outside m" in md
    for name in ("results.md", "results.json", "trajectories.png", "scaling.png"):
        assert (tmp_path / name).stat().st_size > 0


def test_a_failing_run_becomes_an_error_row_with_its_identity() -> None:
    """One broken run must not take the pool down, and its row must group like a result row."""
    job = Job("table2", "no-such-method", 7, 2, 5, True, "second_order")
    row = run_job(job)
    assert row["failure"] == "error" and "no-such-method" in row["error"]
    assert {k: row[k] for k in ("table", "method", "seed", "dim", "n_obstacles", "disturbed")} == {
        "table": "table2", "method": "no-such-method", "seed": 7, "dim": 2, "n_obstacles": 5,
        "disturbed": True,
    }


def test_success_needs_entering_target_not_being_in_it_at_the_end() -> None:
    """A run that reached T and left it (an obstacle passing through T after t_c) succeeds;
    one that never entered T is a timeout, whatever the runner's end-of-run flag says."""
    from dataclasses import replace

    from stt_offboard.sim.scenarios import random_scenario
    from tools.benchmark import entered_target, failure_cause

    sc = random_scenario(0, 2, 5)
    eta = np.asarray(sc.task.target_m)
    approach = np.linspace([1.0, 1.0], eta, 50)
    leave = np.linspace(eta, eta - np.array([1.5, 0.0]), 20)  # back out of T, in the arena
    went_and_left = np.vstack([approach, leave])
    res = replace(_result(went_and_left, np.zeros_like(went_and_left), 0.02), reached=False)
    assert entered_target(res, sc) and failure_cause(res, sc, None) == ""
    short = np.linspace([1.0, 1.0], eta - np.array([1.5, 1.5]), 60)
    res = replace(_result(short, np.zeros_like(short), 0.02), reached=True)
    assert not entered_target(res, sc) and failure_cause(res, sc, None) == "timeout"


def test_leaving_the_arena_is_a_failure_and_the_body_counts() -> None:
    """left_arena: the vehicle's body (radius included) outside [lo, hi]^n at any sample;
    after a collision in precedence, before a timeout; max_outside_m measures how far."""
    from dataclasses import replace

    from stt_offboard.sim.scenarios import random_scenario
    from tools.benchmark import failure_cause, max_outside_m

    sc = random_scenario(0, 2, 5)
    lo, hi = sc.arena_lo_m, sc.arena_hi_m
    eta = np.asarray(sc.task.target_m)
    # to T via the point (hi - 0.2, 1): inside the box for a point, 0.1 m out for a 0.3 m body
    path = np.vstack(
        [np.linspace([1.0, 1.0], [hi - 0.2, 1.0], 40), np.linspace([hi - 0.2, 1.0], eta, 40)]
    )
    res = _result(path, np.zeros_like(path), 0.02)
    assert max_outside_m(res, sc) == 0.0 and failure_cause(res, sc, None) == ""
    fat = replace(sc, sim_config=replace(sc.sim_config, vehicle_radius_m=0.3))
    assert max_outside_m(res, fat) == pytest.approx(0.1)
    assert failure_cause(res, fat, None) == "left_arena"
    # one sample below the lower wall on the second axis, then on to T: left_arena
    out = path.copy()
    out[10, 1] = lo - 0.05
    res_out = _result(out, np.zeros_like(out), 0.02)
    assert max_outside_m(res_out, sc) == pytest.approx(0.05)
    assert failure_cause(res_out, sc, None) == "left_arena"
    # a collision outranks it; leaving outranks never arriving
    assert failure_cause(replace(res_out, collided=True), sc, None) == "collision"
    short = out[:20]
    assert failure_cause(_result(short, np.zeros_like(short), 0.02), sc, None) == "left_arena"
