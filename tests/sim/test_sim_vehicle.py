"""Vehicle models: exact responses where a closed form exists, limits, bias, ground, seeds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stt_offboard.sim.vehicle import (
    DisturbanceParams,
    FirstOrderRobot,
    PointMassQuad,
    QuadModelParams,
    RobotModelParams,
    saturate_accel_ned,
)


def test_quad_without_lag_integrates_a_constant_acceleration_exactly_enough() -> None:
    q = PointMassQuad(QuadModelParams(dim=3, lag_s=0.0))
    q.reset((0.0, 0.0, 0.0))
    q.step(np.array([1.0, -0.5, 0.0]), 1.0)
    # semi-implicit Euler at h = 2 ms: x = a·h²·n(n+1)/2 → 0.501 for a = 1
    assert q.velocity_mps == pytest.approx([1.0, -0.5, 0.0])
    assert q.position_m == pytest.approx([0.501, -0.2505, 0.0], abs=1e-9)


def test_quad_lag_is_first_order_with_time_constant_tau() -> None:
    q = PointMassQuad(QuadModelParams(dim=3, lag_s=0.05))
    q.reset((0.0, 0.0, 0.0))
    q.step(np.array([2.0, 0.0, 0.0]), 0.05)
    # after one τ the achieved acceleration is (1 − e^{−1}) of the command
    assert q.acceleration_mps2[0] == pytest.approx(2.0 * (1.0 - math.exp(-1.0)), rel=1e-6)


def test_quad_saturates_xy_norm_and_up_down_separately_in_ned() -> None:
    assert saturate_accel_ned(np.array([6.0, 8.0, -10.0]), 5.0, 4.0, 3.0) == pytest.approx(
        [3.0, 4.0, -4.0])
    assert saturate_accel_ned(np.array([0.0, 0.0, 10.0]), 5.0, 4.0, 3.0)[2] == 3.0
    q = PointMassQuad(QuadModelParams(dim=3, lag_s=0.0))
    q.reset((0.0, 0.0, 0.0))
    q.step(np.array([0.0, 0.0, -20.0]), 0.5)  # up is −z
    assert q.velocity_mps[2] == pytest.approx(-4.0 * 0.5)


def test_quad_bias_adds_to_a_zero_command() -> None:
    q = PointMassQuad(QuadModelParams(dim=3, lag_s=0.05, bias_mps2=(0.0, 0.0, 0.3)))
    q.reset((0.0, 0.0, 0.0))
    q.step(np.zeros(3), 2.0)
    assert q.velocity_mps == pytest.approx([0.0, 0.0, 0.6])


def test_quad_drag_gives_terminal_velocity() -> None:
    q = PointMassQuad(QuadModelParams(dim=2, lag_s=0.0, drag_per_s=0.5))
    q.reset((0.0, 0.0))
    q.step(np.array([1.0, 0.0]), 30.0)
    assert q.velocity_mps[0] == pytest.approx(2.0, rel=1e-3)


def test_quad_ground_plane_holds_the_vehicle_and_lets_it_take_off() -> None:
    q = PointMassQuad(QuadModelParams(dim=3, lag_s=0.0, ground_z_m=0.0,
                                      bias_mps2=(0.0, 0.0, 0.5)))
    q.reset((0.0, 0.0, 0.0))
    q.step(np.array([1.0, 0.0, 0.0]), 1.0)  # pushing sideways while landed: friction holds
    assert q.position_m == pytest.approx([0.0, 0.0, 0.0])
    assert q.on_ground
    q.step(np.array([0.0, 0.0, -1.5]), 1.0)  # net −1 m/s² up
    assert q.position_m[2] < -0.4 and not q.on_ground
    q.step(np.array([0.0, 0.0, 3.0]), 3.0)  # descend hard: stops at the ground
    assert q.position_m[2] == 0.0 and q.velocity_mps[2] == 0.0
    with pytest.raises(ValueError, match="below the ground"):
        q.reset((0.0, 0.0, 0.1))


def test_disturbance_is_bounded_smooth_and_seeded() -> None:
    def run(seed: int) -> np.ndarray:
        q = PointMassQuad(QuadModelParams(dim=3, lag_s=0.0, disturbance=DisturbanceParams(
            max_norm=0.5, tau_s=0.3, seed=seed)))
        q.reset((0.0, 0.0, 0.0))
        acc = []
        for _ in range(500):
            q.step(np.zeros(3), 0.02)
            acc.append(q.acceleration_mps2)
        return np.array(acc)

    a = run(3)
    assert np.all(np.linalg.norm(a, axis=1) <= 0.5 + 1e-12)
    assert np.max(np.linalg.norm(a, axis=1)) > 0.2  # it does something
    assert np.max(np.abs(np.diff(a, axis=0))) < 0.2  # smooth at 50 Hz
    np.testing.assert_array_equal(a, run(3))
    assert not np.array_equal(a, run(4))


def test_first_order_robot_follows_velocity_with_lag_and_saturation() -> None:
    r = FirstOrderRobot(RobotModelParams(dim=2, speed_max_xy_mps=2.0, lag_s=0.05))
    r.reset((0.0, 0.0))
    r.step(np.array([0.6, 0.8]), 1.0)
    assert r.velocity_mps == pytest.approx([0.6, 0.8], abs=1e-6)
    r.step(np.array([30.0, 40.0]), 1.0)
    assert r.velocity_mps == pytest.approx([1.2, 1.6], abs=1e-6)
    r.reset((1.0, 1.0), np.array([0.5, 0.0]))
    r.step(np.array([0.5, 0.0]), 2.0)
    assert r.position_m == pytest.approx([2.0, 1.0])


def test_bad_input_is_named() -> None:
    q = PointMassQuad(QuadModelParams(dim=3))
    q.reset((0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="acceleration command"):
        q.step(np.array([np.nan, 0.0, 0.0]), 0.02)
    with pytest.raises(ValueError, match="3 components"):
        q.step(np.zeros(2), 0.02)
    with pytest.raises(ValueError, match="duration"):
        q.step(np.zeros(3), -1.0)
    with pytest.raises(ValueError, match="lag_s"):
        QuadModelParams(lag_s=-0.1)
