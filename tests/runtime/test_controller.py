"""The pure mission controller: tasks per stream kind, obstacle sets, 2D plane, leg start rule."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from stt_offboard.core.types import ObstacleSet
from stt_offboard.mission.loader import load_mission
from stt_offboard.runtime.controller import (
    START_TOLERANCE_FRACTION,
    VIRTUAL_ID_OFFSET,
    MissionController,
    _project_to_plane,
)

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def _ball(centre: list[float], radius: float, vel: list[float] | None = None,
          t_s: float = 0.0, rate: float = 0.0) -> ObstacleSet:
    v = np.zeros(3) if vel is None else np.asarray(vel, float)
    return ObstacleSet(t_s=t_s, ids=np.array([7]), centres_m=np.asarray([centre], float),
                       velocities_mps=v[None, :], radii_m=np.array([radius]),
                       radius_rates_mps=np.array([rate]))


def test_obstacles_are_stamped_on_the_task_clock() -> None:
    """The tube extrapolates obstacles from ObstacleSet.t_s to its own t: a set stamped with
    the loop's clock (1000 s) while the task's clock reads 0 put moving obstacles 100s of m
    away and crushed the tube (seen on the first sim runs)."""
    m = load_mission(MISSIONS / "paper_2d.yaml")
    c = MissionController(m)
    c.begin("hold_here", 1000.0, np.array([0.0, 0.0, -2.5]))
    obs = c.obstacles(1000.5, ObstacleSet.empty(3, 1000.5))
    assert obs.t_s == pytest.approx(0.5)
    tick = c.step(1000.5, np.array([0.0, 0.0, -2.5]), np.zeros(3), ObstacleSet.empty(3, 1000.5))
    assert tick.stack.sample.radius_m > 0.8 and tick.stack.sample.certificate.ok
    assert tick.tube_exit_m == 0.0 and tick.kind == "hold_here"


def test_virtual_obstacles_run_on_the_first_legs_clock_and_get_their_own_ids() -> None:
    m = load_mission(MISSIONS / "paper_3d.yaml")
    c = MissionController(m)
    frozen = c.obstacles(50.0, ObstacleSet.empty(3, 50.0))  # before any leg: t = 0 state
    np.testing.assert_allclose(frozen.centres_m, m.virtual_obstacles.at(0.0).centres_m)
    assert np.all(frozen.ids >= VIRTUAL_ID_OFFSET)
    s = np.asarray(m.legs_ned[0].task.start_m)
    c.begin("leg", 100.0, s, leg_index=0, leg_t0_s=100.0)
    later = c.obstacles(104.0, ObstacleSet.empty(3, 104.0))
    np.testing.assert_allclose(later.centres_m, m.virtual_obstacles.at(4.0).centres_m)
    assert later.t_s == pytest.approx(4.0)


def test_mavlink_and_virtual_obstacles_are_merged() -> None:
    m = load_mission(MISSIONS / "paper_3d.yaml")
    c = MissionController(m)
    c.begin("hold_here", 10.0, np.array([0.0, 0.0, -1.5]))
    obs = c.obstacles(10.0, _ball([3.0, 3.0, -3.0], 0.4, t_s=10.0))
    assert obs.count == m.virtual_obstacles.count + 1 and 7 in obs.ids.tolist()


def test_balls_are_cut_by_the_plane_of_a_2d_mission() -> None:
    cut = _project_to_plane(_ball([1.0, 2.0, -2.0], 0.5, vel=[0.1, 0.2, 0.3]), -2.3)
    assert cut.count == 1
    assert cut.radii_m[0] == pytest.approx(math.sqrt(0.5**2 - 0.3**2))
    np.testing.assert_allclose(cut.centres_m[0], [1.0, 2.0])
    np.testing.assert_allclose(cut.velocities_mps[0], [0.1, 0.2])
    # r' ṙ' = r ṙ − Δz v_z with Δz = o_z − plane = 0.3, v_z = 0.3, ṙ = 0
    assert cut.radius_rates_mps[0] == pytest.approx(-0.3 * 0.3 / math.sqrt(0.16))
    assert _project_to_plane(_ball([0.0, 0.0, -2.0], 0.5), -3.0).count == 0  # misses the plane


def test_2d_mission_holds_its_altitude_axis() -> None:
    m = load_mission(MISSIONS / "paper_2d.yaml")
    assert m.dim == 2 and m.altitude_ned_m is not None
    c = MissionController(m)
    s = np.asarray(m.legs_ned[0].task.start_m)
    pos = np.array([s[0], s[1], m.altitude_ned_m + 1.0])  # 1 m too low
    c.begin("leg", 0.0, pos, leg_index=0, leg_t0_s=0.0)
    tick = c.step(0.0, pos, np.zeros(3), ObstacleSet.empty(3, 0.0))
    assert tick.accel_ned_mps2[2] < 0.0  # NED: climb


def test_leg_starts_only_deep_inside_the_initial_tube() -> None:
    """x(0) ∈ Γ(0) (Theorem 4.1): "inside S" is not enough, the vehicle must be within
    START_TOLERANCE_FRACTION·min(ρ_max, d_S) of s."""
    m = load_mission(MISSIONS / "paper_3d.yaml")
    c = MissionController(m)
    task = m.legs_ned[0].task
    s = np.asarray(task.start_m)
    r = START_TOLERANCE_FRACTION * min(m.profile.tube.rho_max_m, task.start_radius_m)
    assert c.inside_ball(s + np.array([r - 1e-6, 0, 0]), "start", 0)
    assert not c.inside_ball(s + np.array([r + 1e-6, 0, 0]), "start", 0)
    assert not c.inside_ball(s + np.array([0.95 * task.start_radius_m, 0, 0]), "start", 0)
    eta = np.asarray(task.target_m)
    assert c.inside_ball(eta + np.array([0, 0, 0.99 * task.target_radius_m]), "target", 0)


def test_transit_flies_from_the_vehicle_to_s_and_drops_a_fence_it_starts_outside() -> None:
    m = load_mission(MISSIONS / "multi_leg.yaml")  # fence lo 0.5 m past home: start ball outside
    c = MissionController(m)
    c.begin("transit", 0.0, np.array([0.0, 0.0, -2.0]), leg_index=0)
    assert c.task is not None
    assert c.task.target_m == m.legs_ned[0].task.start_m
    assert c.task.workspace is None
    assert m.profile.tube.k1 * c.task.t_c_s > 1.0  # the paper's k1·t_c > 1 holds for it too
    c.begin("hold_here", 0.0, np.asarray(m.legs_ned[0].task.start_m))
    assert c.task.workspace == m.geofence_ned


def test_step_without_a_task_is_an_error() -> None:
    c = MissionController(load_mission(MISSIONS / "first_flight.yaml"))
    with pytest.raises(RuntimeError, match="no task"):
        c.step(0.0, np.zeros(3), np.zeros(3), ObstacleSet.empty(3, 0.0))
