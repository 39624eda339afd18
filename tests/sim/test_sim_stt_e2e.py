"""End-to-end: the real-time STT (tube + funnel) through the shared runner.

The case studies run under the project's flight conditions: 50 ms actuator lag, a constant
0.3 m/s² vertical bias (PX4's open-loop hover-thrust estimate), a bounded 0.5 m/s²
disturbance and measurement noise. Numbers behind the assertions: docs/funnel.md.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from stt_offboard.sim.obstacles import ConstantVelocity, ObstacleField, ObstacleSpec
from stt_offboard.sim.runner import simulate
from stt_offboard.sim.scenarios import paper_case_2d, paper_case_3d, random_scenario
from stt_offboard.sim.stt_method import SttMethod, stt_for
from stt_offboard.sim.types import SimResult


def _assert_mission_met(result: SimResult, limits_xy: float) -> None:
    tr = result.traces
    assert result.failure == "", result.failure
    assert result.reached_on_time and result.reached and not result.collided
    assert result.min_clearance_m > 0.0
    assert tr["e1"].shape == result.t_s.shape
    assert np.all(tr["e1"] < 1.0), f"funnel violated: max e1 {tr['e1'].max():.3f}"
    assert np.all(tr["certificate_ok"] == 1.0)
    assert np.all(np.linalg.norm(result.command[:, :2], axis=1) <= limits_xy + 1e-9)


def test_paper_case_2d_mobile_robot() -> None:
    sc = paper_case_2d("first_order")
    assert sc.sim_config.disturbed and sc.funnel_params.order == 1
    r = simulate(sc, stt_for(sc))
    _assert_mission_met(r, sc.limits.speed_max_xy_mps)


def test_paper_case_2d_with_the_quad() -> None:
    sc = paper_case_2d("second_order")
    r = simulate(sc, stt_for(sc))
    _assert_mission_met(r, sc.limits.accel_max_xy_mps2)


def test_paper_case_3d_quad_under_bias_lag_disturbance_and_noise() -> None:
    sc = paper_case_3d()
    cfg = sc.sim_config
    assert cfg.actuator_lag_s == 0.05 and cfg.accel_bias_mps2 == (0.0, 0.0, 0.3)
    assert cfg.disturbed and cfg.disturbance_max_mps2 == 0.5 and cfg.position_noise_std_m > 0
    r = simulate(sc, stt_for(sc))
    _assert_mission_met(r, sc.limits.accel_max_xy_mps2)
    z = r.command[:, 2]
    assert z.min() >= -sc.limits.accel_max_up_mps2 and z.max() <= sc.limits.accel_max_down_mps2
    # the tube did have to avoid: obstacles were active and the centre left the diagonal
    c = r.traces["centre_m"]
    s, eta = np.asarray(sc.task.start_m), np.asarray(sc.task.target_m)
    axis = (eta - s) / np.linalg.norm(eta - s)
    off = np.linalg.norm((c - s) - np.outer((c - s) @ axis, axis), axis=1)
    assert r.traces["active_obstacles"].max() >= 1 and off.max() > 0.5
    # the funnel absorbs the unknown bias: late in the hold the mean z command cancels it
    late = r.t_s > sc.task.t_c_s
    assert z[late].mean() == pytest.approx(-0.3, abs=0.15)


@pytest.mark.parametrize("seed", [1, 2])
def test_case_studies_hold_for_other_noise_seeds(seed: int) -> None:
    for sc in (paper_case_2d("first_order"), paper_case_3d()):
        r = simulate(sc, stt_for(sc), replace(sc.sim_config, seed=seed))
        assert r.failure == "" and np.all(r.traces["e1"] < 1.0)


def test_traces_are_consistent_with_the_run() -> None:
    sc = paper_case_3d()
    cfg = replace(sc.sim_config, position_noise_std_m=0.0, velocity_noise_std_mps=0.0)
    r = simulate(sc, stt_for(sc), cfg)
    tr = r.traces
    e1 = np.linalg.norm(r.position_m - tr["tracked_centre_m"], axis=1) / tr["tracked_radius_m"]
    np.testing.assert_allclose(tr["e1"], e1, rtol=1e-9)
    # the funnel tracks Γ itself, or near t_c (target approach, C8) a ball inside it
    shift = np.linalg.norm(tr["tracked_centre_m"] - tr["centre_m"], axis=1)
    np.testing.assert_allclose(shift, tr["target_shift_m"], atol=1e-12)
    assert np.all(shift + tr["tracked_radius_m"] <= tr["radius_m"] + 1e-12)
    assert np.any(shift > 0.0)
    before = tr["t_s"] < sc.task.t_c_s - 2.0
    assert np.all(shift[before] == 0.0)
    np.testing.assert_array_equal(tr["t_s"], r.t_s)
    assert tr["centre_m"][0] == pytest.approx(sc.task.start_m)
    assert np.linalg.norm(tr["centre_m"][-1] - sc.task.target_m) < 0.05


def test_blocked_start_is_infeasible_not_flown() -> None:
    sc = paper_case_3d()
    blocked = replace(sc, obstacles=ObstacleField(
        [ObstacleSpec(ConstantVelocity((1.0, 1.0, 1.55), (0.0, 0.0, 0.0)), radius_m=0.5)], 3))
    r = simulate(blocked, stt_for(blocked))
    assert r.failure == "infeasible" and not r.reached_on_time
    assert "t=0.00 s" in r.detail and r.t_s.shape == (1,)
    r = simulate(blocked, SttMethod(sc.tube_params, sc.funnel_params, sc.limits,
                                    check_assumptions=False))
    assert r.failure != "infeasible"


@pytest.mark.slow
def test_random_batch_3d_quad_never_collides() -> None:
    """20 seeded scenes, 5-50 obstacles at up to 1 m/s, disturbed quad: zero collisions, and
    the funnel (e1 < 1) kept in all but one run, which leaves it by at most a few percent."""
    failures: dict[str, int] = {}
    violations: dict[int, float] = {}  # seed → max e1 of runs that left the funnel
    for seed in range(20):
        n = 5 + (seed * 45) // 19
        sc = random_scenario(seed, 3, n, max_speed_mps=1.0)
        r = simulate(sc, stt_for(sc))
        assert not r.collided, f"seed {seed} (n={n}) collided: {r.min_clearance_m:.3f} m"
        failures[r.failure] = failures.get(r.failure, 0) + 1
        e1_max = float(r.traces["e1"].max())
        if e1_max >= 1.0:
            violations[seed] = e1_max
    assert failures.get("", 0) >= 19, failures  # measured 20/20 here, 60/60 on seeds 0-59
    # measured: one run (seed 15, 40 obstacles) with e1 ≥ 1 on 2 ticks, max e1 = 1.024
    assert len(violations) <= 1, violations
    assert all(e1 < 1.05 for e1 in violations.values()), violations


@pytest.mark.parametrize("case", ["2d", "3d"])
def test_paper_mode_with_table_1_gains_outruns_the_vehicle(case: str) -> None:
    """Documented behaviour (docs/funnel.md): eq. (6) integrated literally with the paper's
    gains moves σ into T within the first tick; no real vehicle can stay in that tube."""
    from stt_offboard.core.tube import PAPER_PARAMS_2D, PAPER_PARAMS_3D

    sc = paper_case_2d("second_order") if case == "2d" else paper_case_3d()
    tube = PAPER_PARAMS_2D if case == "2d" else PAPER_PARAMS_3D
    r = simulate(sc, SttMethod(tube, sc.funnel_params, sc.limits))
    tr = r.traces
    speed = np.linalg.norm(tr["centre_velocity_mps"], axis=1)
    assert speed[1] > 100.0  # hundreds of m/s on the first tick
    assert np.linalg.norm(tr["centre_m"][1] - sc.task.target_m) < sc.task.target_radius_m
    assert tr["e1"].max() > 1.0 and tr["outside_tube"].sum() > 50
    # The tube itself stays certified: it is the vehicle that cannot follow it. The same scenes
    # in vehicle mode keep e1 < 1 (the case-study tests above).
    assert np.all(tr["certificate_ok"] == 1.0)


@pytest.mark.slow
def test_random_batch_2d_mobile_robot_never_collides() -> None:
    """The paper's 2D setting: first-order robot, 20 seeded scenes with 5-50 obstacles: no
    collision and the funnel (e1 < 1) kept in every run."""
    outcomes: dict[str, int] = {}
    for seed in range(20):
        n = 5 + (seed * 45) // 19
        sc = random_scenario(seed, 2, n, max_speed_mps=1.0, vehicle="first_order")
        r = simulate(sc, stt_for(sc))
        assert not r.collided, f"seed {seed} (n={n}) collided: {r.min_clearance_m:.3f} m"
        outcomes[r.failure] = outcomes.get(r.failure, 0) + 1
        # measured: max e1 = 0.78 over the 20 runs (seed 18)
        assert float(r.traces["e1"].max()) < 1.0, f"seed {seed} (n={n}) left the funnel"
    assert outcomes.get("", 0) >= 18, outcomes  # measured 20/20 here, 56/60 on seeds 0-59


def test_guard_stays_out_of_tracked_tubes_and_catches_a_lost_one() -> None:
    """The collision guard (C7) never acts in the case studies (the vehicle stays inside its
    tube); in a dense Table-2 tuning scene where the quad leaves a certified tube that turns
    faster than it can follow (seed 1040, 50 obstacles, disturbed: docs/funnel.md, C7) the
    funnel alone collides and the guarded STT does not (the look-ahead without wall twins,
    T17, as when the guard was chosen: with them this quad keeps its tube here)."""
    for sc in (paper_case_2d(), paper_case_3d()):
        tr = simulate(sc, stt_for(sc)).traces
        assert sc.guard is not None
        assert not np.any(tr["guard_active"]) and np.nanmin(tr["guard_min_gap_m"]) > 0.2
    sc = random_scenario(seed=1040, dim=2, n_obstacles=50, max_speed_mps=1.0,
                         vehicle="second_order")
    assert sc.lookahead is not None
    sc = replace(sc, lookahead=replace(sc.lookahead, wall_images=False))
    cfg = replace(sc.sim_config, disturbed=True)
    unguarded = SttMethod(sc.tube_params, sc.funnel_params, sc.limits,
                          lookahead=sc.lookahead, guard=None)
    r = simulate(sc, unguarded, cfg)
    assert r.collided
    assert np.all(unguarded.traces()["guard_active"] == 0.0)
    assert np.all(np.isnan(unguarded.traces()["guard_min_gap_m"]))
    r = simulate(sc, stt_for(sc), cfg)
    assert not r.collided and r.failure == "" and r.reached_on_time
    assert np.any(r.traces["guard_active"] > 0)


def test_detours_get_the_robot_out_of_a_crowd_that_crushes_its_sides() -> None:
    """Look-ahead detours (T16, the 2D preset LOOKAHEAD_DEFAULTS): in a Table-3 tuning
    scene (seed 300008, 100 obstacles, disturbed) every side of the way to η is predicted to
    crush the tube near the target; with the side labels alone it is crushed (ρ < 0) and the
    robot collides, with detours the mission is met on time."""
    sc = random_scenario(seed=300008, dim=2, n_obstacles=100, max_speed_mps=1.0,
                         vehicle="first_order")
    assert sc.lookahead is not None and sc.lookahead.detour_distance_m > 0.0
    cfg = replace(sc.sim_config, disturbed=True)
    sides_only = SttMethod(sc.tube_params, sc.funnel_params, sc.limits,
                           lookahead=replace(sc.lookahead, detour_distance_m=0.0), guard=sc.guard)
    r = simulate(sc, sides_only, cfg)
    assert r.collided
    assert not np.any(r.traces["detour_active"])
    r = simulate(sc, stt_for(sc), cfg)
    assert not r.collided and r.failure == "" and r.reached_on_time
    assert np.any(r.traces["detour_active"])
    after_t_c = r.traces["t_s"] >= sc.task.t_c_s
    assert after_t_c.any() and not np.any(r.traces["detour_active"][after_t_c])


def test_wall_twins_get_the_quad_to_the_target_in_time() -> None:
    """Look-ahead wall twins (T17, the 2D quad's preset LOOKAHEAD_QUAD_2D): Table-2 tuning
    scene 1574 (48 obstacles bouncing in the arena, nominal) is a late success with the
    constant-velocity predictions alone and on time when the look-ahead also predicts the
    obstacles heading for a wall as bouncing off it. The tube's own step is not given the
    twins: both runs start identical and part only after the first decision that saw one."""
    sc = random_scenario(seed=1574, dim=2, n_obstacles=48, max_speed_mps=1.0)
    assert sc.lookahead is not None and sc.lookahead.wall_images
    cfg = replace(sc.sim_config, disturbed=False, accel_bias_mps2=None,
                  position_noise_std_m=0.0, velocity_noise_std_mps=0.0)
    straight = SttMethod(sc.tube_params, sc.funnel_params, sc.limits,
                         lookahead=replace(sc.lookahead, wall_images=False), guard=sc.guard,
                         target_approach=sc.target_approach)
    r0 = simulate(sc, straight, cfg)
    r1 = simulate(sc, stt_for(sc), cfg)
    assert not r0.collided and not r1.collided and r1.failure == ""
    assert not r0.reached_on_time and r1.reached_on_time
    assert not np.array_equal(r0.traces["centre_m"], r1.traces["centre_m"])
    np.testing.assert_array_equal(r0.traces["centre_m"][:5], r1.traces["centre_m"][:5])


def test_robot_tube_without_the_stiffness_cap_stays_what_its_look_ahead_predicted() -> None:
    """The robot's preset flies its tube without the stiffness cap (T15; TUBE_ROBOT), as the
    look-ahead's predictions do. Table-3 tuning scene 300066 (100 obstacles, disturbed): with
    the cap the tube drifts from its predictions where it is squeezed — at t = 3.98 s every
    side is predicted to keep ρ above 0.17 m, 0.6 s later the tube itself is crushed (ρ < 0)
    and the robot collides; without it the mission is met on time, the tube never crushed."""
    sc = random_scenario(seed=300066, dim=2, n_obstacles=100, max_speed_mps=1.0,
                         vehicle="first_order")
    assert sc.tube_params.stiffness_step_factor == 0.0
    cfg = replace(sc.sim_config, disturbed=True)
    capped = SttMethod(replace(sc.tube_params, stiffness_step_factor=1.0), sc.funnel_params,
                       sc.limits, lookahead=sc.lookahead, guard=sc.guard,
                       target_approach=sc.target_approach)
    r0 = simulate(sc, capped, cfg)
    assert r0.collided and np.min(r0.traces["radius_m"]) < 0.0
    r1 = simulate(sc, stt_for(sc), cfg)
    assert not r1.collided and r1.failure == "" and r1.reached_on_time
    assert np.min(r1.traces["radius_m"]) > 0.0
