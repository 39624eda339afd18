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
    # reaches T by t_c (no "timeout": every baseline and scene here measured on time) and is
    # still in it at the end
    assert res.failure == "", (res.failure, res.detail)
    assert not res.collided
    assert res.reached_on_time and res.reached, (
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


# --- the arena (issue #4) ----------------------------------------------------------------
ARENA = (0.0, 9.0)


def _wall_scene(dim: int, vehicle: str):
    """A mission along the wall y = 0 with an obstacle that bulges from inside nearly to it.

    Start (1, 0.6), target (8, 0.6); the obstacle (centre (4.5, 0.75), radius 0.75) sits on
    the straight line but slightly on the arena's side of it, so every method's avoidance
    pushes the vehicle toward y < 0: the short way round is outside the arena. The gap between
    the obstacle and the wall (0 m) admits no vehicle: inside the arena the only way is round
    the top (or to stop). Nominal conditions (no disturbance, no noise).
    """
    sc = _scene(dim, vehicle, obstacle=False)
    rest = (4.5,) * (dim - 2)
    task = ReachAvoidTask(
        start_m=(1.0, 0.6, *rest),
        start_radius_m=0.5,
        target_m=(8.0, 0.6, *rest),
        target_radius_m=0.5,
        t_c_s=7.0,
    )
    spec = ObstacleSpec(ConstantVelocity((4.5, 0.75, *rest), (0.0,) * dim), radius_m=0.75)
    return replace(sc, task=task, obstacles=ObstacleField([spec], dim))


def _outside_m(position_m: np.ndarray, lo: float, hi: float) -> float:
    return float(max(0.0, (lo - position_m).max(), (position_m - hi).max()))


@pytest.mark.parametrize(("name", "dim", "vehicle"), CASES)
def test_arena_keeps_the_vehicle_in_where_the_unbounded_method_leaves(
    name: str, dim: int, vehicle: str
) -> None:
    """The scene pulls every baseline out (asserted with arena=None, so the test cannot pass
    trivially); with the arena the whole trajectory stays inside [0, 9]^n, collision-free."""
    _needs(name)
    sc = _wall_scene(dim, vehicle)
    free = simulate(sc, make_baseline(name, vehicle, sc.limits))
    assert _outside_m(free.position_m, *ARENA) > 0.05, "the scene no longer pulls it out"
    assert not free.collided
    boxed = simulate(sc, make_baseline(name, vehicle, sc.limits, arena=ARENA))
    assert boxed.failure in ("", "timeout"), boxed.failure
    assert not boxed.collided
    assert _outside_m(boxed.position_m, *ARENA) == 0.0
    assert np.all(np.isfinite(boxed.command))


@pytest.mark.parametrize("name", ["apf", "dwa", "cbf"])
def test_arena_counts_the_vehicle_radius(name: str) -> None:
    """With a 0.3 m body the *body* stays inside: the centre keeps ≥ 0.3 m from the wall."""
    _needs(name)
    r_v = 0.3
    sc = _wall_scene(2, "second_order")
    sc = replace(sc, sim_config=replace(sc.sim_config, vehicle_radius_m=r_v))
    res = simulate(sc, make_baseline(name, "second_order", sc.limits, r_v, arena=ARENA))
    assert not res.collided
    assert _outside_m(res.position_m, ARENA[0] + r_v, ARENA[1] - r_v) == 0.0


def test_apf_walls_repel_like_obstacles() -> None:
    """A wall face at gap g repels with the obstacle formula at the same gap (same direction
    convention: away from the source), and not at all beyond the influence distance."""
    p = ApfParams(k_att_per_s=0.0)
    none = np.zeros((0, 2)), np.zeros(0)
    goal = np.array([4.5, 4.5])
    x = np.array([4.5, 0.3])  # 0.3 m above the wall y = 0
    wall = apf_step(x, np.zeros(2), goal, *none, p, 10.0, second_order=False, arena=ARENA)
    # the same gap (0.3 m) to a ball of radius 0.1 centred 0.4 m below x: the same push, +y
    ball_c, ball_r = np.array([[4.5, -0.1]]), np.array([0.1])
    ball = apf_step(x, np.zeros(2), goal, ball_c, ball_r, p, 10.0, second_order=False)
    np.testing.assert_allclose(wall, ball, atol=1e-12)
    assert wall[1] > 0.1 and wall[0] == 0.0
    far = apf_step(goal, np.zeros(2), goal, *none, p, 10.0, second_order=False, arena=ARENA)
    np.testing.assert_allclose(far, 0.0)


def test_dwa_inside_the_wall_band_steers_back_instead_of_braking() -> None:
    """Resting 0.05 m from the wall (inside the 0.15 m inflation band, where every rollout
    stays in the band for its first samples): samples that go no deeper stay admissible, so
    the tick is feasible and the command points away from the wall."""
    sc = _scene(2, "second_order", obstacle=False)
    m = make_baseline("dwa", "second_order", sc.limits, arena=ARENA)
    x, v = np.array([3.0, 0.05]), np.zeros(2)
    m.reset(sc.task, x, v)
    u = m.step(0.0, x, v, ObstacleSet.empty(2))
    assert m.stats.infeasible_ticks == 0
    assert u[1] > 0.0


def test_bad_arena_is_named() -> None:
    with pytest.raises(ValueError, match="arena"):
        make_baseline("apf", "second_order", None, arena=(9.0, 0.0))
    with pytest.raises(ValueError, match="arena"):
        make_baseline("apf", "second_order", None, arena=(0.0,))


@pytest.mark.parametrize("name", ["dwa", "nmpc"])
@pytest.mark.parametrize("wall_images", [False, True])
def test_predictive_baselines_use_wall_twins_only_when_asked(
        monkeypatch: pytest.MonkeyPatch, name: str, wall_images: bool) -> None:
    """DWA and NMPC (the baselines that predict obstacles) can predict with the wall twins of
    STT's look-ahead (T17): over their own horizon, against the arena; only when asked."""
    _needs(name)
    module = importlib.import_module(f"tools.baselines.{name}")
    from tools.baselines import common

    calls: list[tuple[int, int, float]] = []

    def spy(obstacles, arena, horizon_s):  # type: ignore[no-untyped-def]
        out = common.with_arena_images(obstacles, arena, horizon_s)
        calls.append((obstacles.count, out.count, horizon_s))
        return out

    monkeypatch.setattr(module, "with_arena_images", spy)
    sc = _scene(2, "second_order", obstacle=False)
    m = make_baseline(name, "second_order", sc.limits, arena=(0.0, 9.0))
    # the tuned defaults: NMPC predicts with them, DWA without (docs/benchmark.md)
    assert m.params.wall_images is (name == "nmpc")  # type: ignore[attr-defined]
    m.params = replace(m.params, wall_images=wall_images)  # type: ignore[attr-defined]
    m.reset(sc.task, np.array([1.0, 1.0]), np.zeros(2))
    # heading for the x = 9 face, 0.5 s away
    obs = ObstacleSet(0.0, np.array([0]), np.array([[8.5, 1.5]]), np.array([[1.0, 0.0]]),
                      np.array([0.3]), np.zeros(1))
    m.step(0.0, np.array([1.0, 1.0]), np.zeros(2), obs)
    if not wall_images:
        assert calls == []
        return
    horizon = m.params.horizon_s if name == "dwa" else m.params.horizon * m.params.dt_s  # type: ignore[attr-defined]
    assert calls == [(1, 2, pytest.approx(horizon))]


def test_arena_images_need_an_arena() -> None:
    from tools.baselines.common import with_arena_images

    obs = ObstacleSet(0.0, np.array([0]), np.array([[8.5, 1.5]]), np.array([[1.0, 0.0]]),
                      np.array([0.3]), np.zeros(1))
    assert with_arena_images(obs, None, 2.0) is obs
    twin = with_arena_images(obs, (0.0, 9.0), 2.0)
    np.testing.assert_allclose(twin.centres_m[1], [9.5, 1.5])
    np.testing.assert_allclose(twin.velocities_mps[1], [-1.0, 0.0])
