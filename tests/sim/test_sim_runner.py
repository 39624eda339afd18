"""Runner and scenarios with a trivial goal-seeking method (test only)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from stt_offboard.core.types import FloatArray, ObstacleSet, ReachAvoidTask
from stt_offboard.sim.obstacles import ConstantVelocity, ObstacleField, ObstacleSpec
from stt_offboard.sim.runner import InfeasibleMission, simulate
from stt_offboard.sim.scenarios import paper_case_2d, paper_case_3d, random_scenario
from stt_offboard.sim.types import SimConfig


class GoalSeeker:
    """Straight P-D to the target, blind to obstacles."""

    name = "goal_seeker"

    def __init__(self, order: int) -> None:
        self.order = order
        self.goal = np.zeros(0)
        self.calls = 0

    def reset(self, task: ReachAvoidTask, position_m: FloatArray, velocity_mps: FloatArray) -> None:
        self.goal = np.asarray(task.target_m, float)
        self.calls = 0

    def step(self, t_s: float, position_m: FloatArray, velocity_mps: FloatArray,
             obstacles: ObstacleSet) -> FloatArray:
        self.calls += 1
        if self.order == 1:
            return np.clip(0.8 * (self.goal - position_m), -1.0, 1.0)
        return 1.0 * (self.goal - position_m) - 2.0 * velocity_mps


def _empty(sc):  # same task, no obstacles
    return replace(sc, obstacles=ObstacleField([], sc.task.dim))


def test_goal_seeker_reaches_target_in_free_space_and_arrays_line_up() -> None:
    sc = _empty(paper_case_3d())
    m = GoalSeeker(2)
    r = simulate(sc, m, replace(sc.sim_config, disturbed=False, accel_bias_mps2=None,
                                position_noise_std_m=0.0, velocity_noise_std_mps=0.0))
    k = round((sc.task.t_c_s + 2.0) / 0.02) + 1
    assert r.t_s.shape == (k,) and r.position_m.shape == (k, 3) and r.command.shape == (k, 3)
    assert m.calls == k
    assert r.failure == "" and r.reached and r.reached_on_time and not r.collided
    assert r.min_clearance_m == np.inf
    assert r.position_m[0] == pytest.approx(sc.task.start_m)
    assert np.all(r.step_compute_s >= 0.0)


def test_blind_goal_seeker_collides_in_both_paper_cases() -> None:
    """The case studies' obstacles really cross the straight path."""
    for sc, order in ((paper_case_2d(), 1), (paper_case_3d(), 2)):
        r = simulate(sc, GoalSeeker(order))
        assert r.collided and r.failure == "collision" and r.min_clearance_m < 0.0


def test_runs_are_deterministic_and_the_seed_matters() -> None:
    sc = _empty(paper_case_3d())
    a = simulate(sc, GoalSeeker(2), replace(sc.sim_config, seed=1))
    b = simulate(sc, GoalSeeker(2), replace(sc.sim_config, seed=1))
    c = simulate(sc, GoalSeeker(2), replace(sc.sim_config, seed=2))
    np.testing.assert_array_equal(a.position_m, b.position_m)
    assert not np.array_equal(a.position_m, c.position_m)


def test_timeout_when_too_slow() -> None:
    sc = _empty(paper_case_2d())

    class Slow(GoalSeeker):
        def step(self, t_s, position_m, velocity_mps, obstacles):  # type: ignore[override]
            return 0.05 * (self.goal - position_m)

    r = simulate(sc, Slow(1))
    assert r.failure == "timeout" and not r.reached_on_time and not r.collided


def test_method_exception_nan_and_infeasible_are_failures_not_crashes() -> None:
    sc = _empty(paper_case_2d())

    class Boom(GoalSeeker):
        def step(self, t_s, position_m, velocity_mps, obstacles):  # type: ignore[override]
            if t_s > 1.0:
                raise ZeroDivisionError("bug")
            return super().step(t_s, position_m, velocity_mps, obstacles)

    class Nan(GoalSeeker):
        def step(self, t_s, position_m, velocity_mps, obstacles):  # type: ignore[override]
            return np.full(2, np.nan)

    class Refuse(GoalSeeker):
        def reset(self, task, position_m, velocity_mps):  # type: ignore[override]
            raise InfeasibleMission("no")

    r = simulate(sc, Boom(1))
    assert r.failure == "error" and r.t_s[-1] == pytest.approx(1.02)
    assert "ZeroDivisionError: bug" in r.detail and "t=1.02" in r.detail
    r = simulate(sc, Nan(1))
    assert r.failure == "error" and "bad command" in r.detail
    r = simulate(sc, Refuse(1))
    assert r.failure == "infeasible" and r.t_s.shape == (1,) and not r.reached_on_time
    assert r.detail == "reset: no"
    assert simulate(sc, GoalSeeker(1)).detail == ""


def test_collision_uses_vehicle_radius() -> None:
    task = ReachAvoidTask((0.0, 0.0), 1.0, (5.0, 0.0), 1.0, 10.0)
    sc = replace(paper_case_2d(), task=task, obstacles=ObstacleField(
        [ObstacleSpec(ConstantVelocity((2.5, 0.7), (0.0, 0.0)), radius_m=0.5)], 2))
    cfg = SimConfig(vehicle="first_order", duration_s=12.0)
    r = simulate(sc, GoalSeeker(1), cfg)
    assert r.min_clearance_m == pytest.approx(0.2, abs=1e-3) and not r.collided
    r = simulate(sc, GoalSeeker(1), replace(cfg, vehicle_radius_m=0.25))
    assert r.collided and r.failure == "collision"


@pytest.mark.parametrize("dim", [2, 3])
def test_random_scenario_is_seeded_and_respects_assumption_3_1(dim: int) -> None:
    a = random_scenario(3, dim, 40)
    b = random_scenario(3, dim, 40)
    c = random_scenario(4, dim, 40)
    assert a.obstacles.specs == b.obstacles.specs and a.obstacles.specs != c.obstacles.specs
    assert a.obstacles.count == 40
    rho_max = a.tube_params.rho_max_m
    o0, oc = a.obstacles.at(0.0), a.obstacles.at(a.task.t_c_s)
    s, eta = np.asarray(a.task.start_m), np.asarray(a.task.target_m)
    assert np.all(np.linalg.norm(o0.centres_m - s, axis=1) - o0.radii_m > rho_max)
    assert np.all(np.linalg.norm(oc.centres_m - eta, axis=1) - oc.radii_m > rho_max)
    speeds = np.linalg.norm(o0.velocities_mps, axis=1)
    assert speeds.max() <= 1.0 and o0.radii_m.min() >= 0.1 and o0.radii_m.max() <= 0.4
    with pytest.raises(ValueError, match="dim"):
        random_scenario(0, 4, 3)


def test_each_vehicle_kind_gets_its_tube_preset() -> None:
    """The first-order robot flies its preset (TUBE_ROBOT: weaker repulsion k2 = 0.1, no
    stiffness cap T15), the quad the default one, switching both ways; a scene's own tube
    parameters are kept."""
    from stt_offboard.sim.scenarios import TUBE_DEFAULTS, TUBE_ROBOT

    assert TUBE_ROBOT.k2 == 0.1 and TUBE_DEFAULTS.k2 == 1.0
    assert TUBE_ROBOT.stiffness_step_factor == 0.0 and TUBE_DEFAULTS.stiffness_step_factor == 1.0
    # only these two differ
    assert replace(TUBE_ROBOT, k2=TUBE_DEFAULTS.k2, stiffness_step_factor=1.0) == TUBE_DEFAULTS
    robot = random_scenario(seed=3, dim=2, n_obstacles=10, vehicle="first_order")
    quad = random_scenario(seed=3, dim=2, n_obstacles=10, vehicle="second_order")
    assert robot.tube_params == TUBE_ROBOT and quad.tube_params == TUBE_DEFAULTS
    assert robot.with_vehicle("second_order").tube_params == TUBE_DEFAULTS
    assert quad.with_vehicle("first_order").tube_params == TUBE_ROBOT
    assert paper_case_2d("first_order").tube_params == TUBE_ROBOT
    custom = quad.with_tube(k2=0.7)
    assert custom.with_vehicle("first_order").tube_params.k2 == 0.7


def test_each_2d_vehicle_kind_gets_its_lookahead_preset() -> None:
    """The 2D quad's look-ahead predicts wall twins (T17, LOOKAHEAD_QUAD_2D), the robot's not
    (LOOKAHEAD_DEFAULTS), switching both ways; 3D and a scene's own look-ahead are kept."""
    from stt_offboard.sim.scenarios import LOOKAHEAD_3D, LOOKAHEAD_DEFAULTS, LOOKAHEAD_QUAD_2D

    assert LOOKAHEAD_QUAD_2D.wall_images and not LOOKAHEAD_DEFAULTS.wall_images
    assert replace(LOOKAHEAD_QUAD_2D, wall_images=False) == LOOKAHEAD_DEFAULTS
    robot = random_scenario(seed=3, dim=2, n_obstacles=10, vehicle="first_order")
    quad = random_scenario(seed=3, dim=2, n_obstacles=10, vehicle="second_order")
    assert robot.lookahead == LOOKAHEAD_DEFAULTS and quad.lookahead == LOOKAHEAD_QUAD_2D
    assert robot.with_vehicle("second_order").lookahead == LOOKAHEAD_QUAD_2D
    assert quad.with_vehicle("first_order").lookahead == LOOKAHEAD_DEFAULTS
    quad3 = random_scenario(seed=3, dim=3, n_obstacles=10, vehicle="second_order")
    assert quad3.lookahead == LOOKAHEAD_3D and not LOOKAHEAD_3D.wall_images
    custom = replace(quad, lookahead=replace(LOOKAHEAD_DEFAULTS, bias=1.0))
    assert custom.with_vehicle("first_order").lookahead == custom.lookahead
    assert replace(quad, lookahead=None).with_vehicle("first_order").lookahead is None
