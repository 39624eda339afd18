"""Each baseline reaches the goal in free space and avoids a single static obstacle.

Runs on the shared lock-step runner (stt_offboard.sim.runner.simulate) with hand-built
scenes: a short straight mission so the slow NMPC stays cheap.
"""

from __future__ import annotations

import importlib
from dataclasses import replace

import numpy as np
import pytest

from stt_offboard.core.types import ObstacleSet, ReachAvoidTask
from stt_offboard.sim.obstacles import ConstantVelocity, ObstacleField, ObstacleSpec
from stt_offboard.sim.runner import simulate
from stt_offboard.sim.scenarios import paper_case_2d, paper_case_3d
from tools.baselines import BASELINES, make_baseline
from tools.baselines.apf import ApfParams, apf_step
from tools.baselines.common import brake_command, cruise_speed_mps


def _scene(dim: int, vehicle: str, obstacle: bool):
    """Start 1 m from the origin corner, target 5 m away along x, t_c = 7 s (mission 9 s)."""
    base = paper_case_3d() if dim == 3 else paper_case_2d()
    base = base.with_vehicle(vehicle)  # type: ignore[arg-type]
    start = (1.0,) * dim
    target = (6.0,) + (1.0,) * (dim - 1)
    task = ReachAvoidTask(
        start_m=start, start_radius_m=1.0, target_m=target, target_radius_m=1.0, t_c_s=7.0
    )
    specs = []
    if obstacle:
        # Off the straight line (which still cuts it) so no method sits in a symmetric saddle.
        centre = (3.5, 1.3) + (1.0,) * (dim - 2)
        specs.append(ObstacleSpec(ConstantVelocity(centre, (0.0,) * dim), radius_m=0.6))
    cfg = replace(
        base.sim_config,
        disturbed=False,
        accel_bias_mps2=None,
        position_noise_std_m=0.0,
        velocity_noise_std_mps=0.0,
    )
    return replace(
        base, name="unit", task=task, obstacles=ObstacleField(specs, dim), sim_config=cfg
    )


def _needs(name: str) -> None:
    """CBF needs osqp + scipy, NMPC casadi. The ``test`` extra installs them, so a missing
    solver fails the test (a skip would hide an untested baseline in CI)."""
    for module in {"cbf": ("osqp", "scipy"), "nmpc": ("casadi",)}.get(name, ()):
        importlib.import_module(module)


CASES = [
    pytest.param(name, dim, vehicle, marks=[pytest.mark.slow] if name == "nmpc" else [])
    for name in BASELINES
    for dim in (2, 3)
    for vehicle in ("second_order", "first_order")
    if not (name == "nmpc" and (dim, vehicle) == (3, "first_order"))
]


@pytest.mark.parametrize(("name", "dim", "vehicle"), CASES)
@pytest.mark.parametrize("obstacle", [False, True])
def test_reaches_goal_and_avoids(name: str, dim: int, vehicle: str, obstacle: bool) -> None:
    _needs(name)
    sc = _scene(dim, vehicle, obstacle)
    method = make_baseline(name, vehicle, sc.limits)
    res = simulate(sc, method)
    assert res.failure in ("", "timeout"), res.failure
    assert not res.collided
    assert res.reached, (
        f"{name} ended {np.linalg.norm(res.position_m[-1] - sc.task.target_m):.2f} m away"
    )
    if obstacle:
        assert 0.0 < res.min_clearance_m < 1.0  # it passed close to, not through, the obstacle
    assert np.all(np.isfinite(res.command))


def test_apf_step_pushes_away_from_obstacle() -> None:
    p = ApfParams()
    x = np.array([0.0, 0.0])
    goal = np.array([10.0, 0.0])
    free = apf_step(x, np.zeros(2), goal, np.zeros((0, 2)), np.zeros(0), p, 1.0, second_order=False)
    near = apf_step(
        x, np.zeros(2), goal, np.array([[0.0, 0.5]]), np.array([0.2]), p, 1.0, second_order=False
    )
    assert free[0] == pytest.approx(1.0)
    assert near[1] < -0.1  # repelled away from the obstacle at +y


def test_cbf_infeasible_brakes_and_is_counted() -> None:
    _needs("cbf")
    sc = _scene(2, "second_order", obstacle=False)
    m = make_baseline("cbf", "second_order", sc.limits)
    m.reset(sc.task, np.array([1.0, 1.0]), np.zeros(2))
    v = np.array([3.0, 0.0])  # 3 m/s toward an obstacle 0.2 m ahead: cannot stop in time
    obs = ObstacleSet(
        0.0, np.array([0]), np.array([[1.8, 1.0]]), np.zeros((1, 2)), np.array([0.5]), np.zeros(1)
    )
    u = m.step(0.0, np.array([1.0, 1.0]), v, obs)
    assert m.stats.infeasible_ticks == 1
    np.testing.assert_allclose(u, brake_command(v, "second_order", sc.limits))


def test_cruise_speed_is_bounded_by_limits() -> None:
    sc = _scene(3, "second_order", obstacle=False)
    assert 0.5 <= cruise_speed_mps(sc.task, sc.limits) <= sc.limits.speed_max_xy_mps


def test_bad_vehicle_kind_is_named() -> None:
    with pytest.raises(ValueError, match="third_order"):
        make_baseline("apf", "third_order", None)


def test_dwa_with_no_admissible_sample_brakes_and_is_counted() -> None:
    sc = _scene(2, "second_order", obstacle=False)
    m = make_baseline("dwa", "second_order", sc.limits)
    m.reset(sc.task, np.array([1.0, 1.0]), np.zeros(2))
    v = np.array([1.0, 0.5])
    # the vehicle is inside an obstacle: every rollout starts in collision
    obs = ObstacleSet(
        0.0, np.array([0]), np.array([[1.1, 1.0]]), np.zeros((1, 2)), np.array([0.5]), np.zeros(1)
    )
    u = m.step(0.0, np.array([1.0, 1.0]), v, obs)
    assert m.stats.infeasible_ticks == 1
    np.testing.assert_allclose(u, brake_command(v, "second_order", sc.limits))


def test_nmpc_keeps_clear_of_a_head_on_mover() -> None:
    """One NMPC tick: an obstacle coming head-on makes the plan swerve (non-zero lateral u)."""
    _needs("nmpc")
    sc = _scene(2, "second_order", obstacle=False)
    m = make_baseline("nmpc", "second_order", sc.limits)
    x, v = np.array([1.0, 1.0]), np.array([0.8, 0.0])
    m.reset(sc.task, x, v)
    obs = ObstacleSet(
        0.0,
        np.array([0]),
        np.array([[2.6, 1.02]]),
        np.array([[-0.8, 0.0]]),
        np.array([0.4]),
        np.zeros(1),
    )
    u = m.step(0.0, x, v, obs)
    assert np.all(np.isfinite(u))
    assert m.stats.infeasible_ticks == 0
    assert u[1] < -0.5  # swerves to the side away from the obstacle's offset
