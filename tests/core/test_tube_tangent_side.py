"""The relative-velocity side choice of v_j (TubeParams.tangent_relative_weight, docs/tube.md T12).

The paper steers v_j toward the goal. With a moving obstacle crossing the centre's path, that
can send the tube across the obstacle's path or into a reversal the vehicle cannot follow; the
vehicle-mode option blends in the centre's velocity relative to the obstacle, so the tube passes
behind it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from stt_offboard.core.profiles import VEHICLE_TUBE
from stt_offboard.core.tube import PAPER_PARAMS_2D, SpatiotemporalTube
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask, TubeParams

DT = 0.02
TASK = ReachAvoidTask(start_m=(1.0, 1.0), start_radius_m=1.0, target_m=(8.0, 0.8),
                      target_radius_m=1.0, t_c_s=10.0)


def _none(t_s: float) -> ObstacleSet:
    z = np.zeros((0, 2))
    return ObstacleSet(t_s=t_s, ids=np.zeros(0, dtype=np.int64), centres_m=z,
                       velocities_mps=z.copy(), radii_m=np.zeros(0),
                       radius_rates_mps=np.zeros(0))


def _one(t_s: float, centre: tuple[float, float], velocity: tuple[float, float]) -> ObstacleSet:
    return ObstacleSet(t_s=t_s, ids=np.array([7], dtype=np.int64),
                       centres_m=np.array([centre], dtype=np.float64),
                       velocities_mps=np.array([velocity], dtype=np.float64),
                       radii_m=np.array([0.2]), radius_rates_mps=np.zeros(1))


def _crossing_lateral_velocity(params: TubeParams) -> tuple[float, bool]:
    """Cruise 1 s in free space, then an obstacle 1.2 m ahead (slightly left of the path)
    falls across it at 1 m/s; return σ̇_y on the first tick it is seen and the certificate.
    No centre acceleration limit, so that one tick shows the side chosen."""
    tube = SpatiotemporalTube(TASK, replace(params, centre_accel_max_mps2=None))
    t = 0.0
    for _ in range(50):
        t += DT
        s = tube.step(t, _none(t))
    assert s.centre_velocity_mps[0] > 0.5  # cruising toward +x
    t += DT
    c = tube.centre_m
    s = tube.step(t, _one(t, (c[0] + 1.2, c[1] + 0.25), (0.0, -1.0)))
    return float(s.centre_velocity_mps[1]), s.certificate.ok


def test_goal_side_goes_across_the_falling_obstacles_path() -> None:
    vy, ok = _crossing_lateral_velocity(replace(VEHICLE_TUBE, tangent_relative_weight=0.0))
    assert ok
    assert vy < -0.1  # below: the goal side, where the obstacle is heading


def test_relative_side_passes_behind_the_falling_obstacle() -> None:
    vy, ok = _crossing_lateral_velocity(replace(VEHICLE_TUBE, tangent_relative_weight=1.0))
    assert ok
    assert vy > 0.1  # above: behind the obstacle


def test_from_rest_next_to_a_static_obstacle_it_is_the_goal_projection() -> None:
    """r_j = 0 (centre at rest, obstacle static): pref_j = ĝ, the paper's v_j."""
    obs = _one(0.0, (1.9, 1.5), (0.0, 0.0))
    out = []
    for w in (0.0, 1.0):
        tube = SpatiotemporalTube(TASK, replace(VEHICLE_TUBE, tangent_relative_weight=w,
                                                centre_accel_max_mps2=None))
        out.append(tube.step(DT, replace(obs, t_s=DT)).centre_m)
    np.testing.assert_allclose(out[0], out[1], rtol=0.0, atol=1e-12)


def test_paper_mode_ignores_the_weight() -> None:
    params = replace(PAPER_PARAMS_2D, k1=0.25, k2=1.0, k3=1.0)
    runs = []
    for w in (0.0, 1.0):
        tube = SpatiotemporalTube(TASK, replace(params, tangent_relative_weight=w))
        t = 0.0
        for _ in range(60):
            t += DT
            c = tube.centre_m
            tube.step(t, _one(t, (c[0] + 0.8, c[1] + 0.2), (0.0, -0.5)))
        runs.append(tube.centre_m)
    np.testing.assert_array_equal(runs[0], runs[1])


@pytest.mark.parametrize("bad", [-0.5, float("nan"), float("inf")])
def test_bad_weight_is_refused_by_name(bad: float) -> None:
    with pytest.raises(ValueError, match="tangent_relative_weight"):
        SpatiotemporalTube(TASK, replace(VEHICLE_TUBE, tangent_relative_weight=bad))
