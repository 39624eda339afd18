"""Look-ahead detours (deviation T16; core/lookahead.py, SpatiotemporalTube.set_goal /
detour_points / rollouts(goals=...)).

A detour pulls the centre toward a point a few metres away instead of η while every side of
the way to η is predicted to crush the tube. Tested: the goal really moves the centre and
η comes back with None; predictions toward a detour are scored against η; the candidate
points are where the docstring says; the selector takes a detour only when the sides are
tight, drops it at t_c, never takes one when off. (The plain-Python kernels fly this with
detours as the compiled ones do, bit for bit: test_tube_python.py.)
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from stt_offboard.core.lookahead import LookaheadParams, SideSelector, validate_lookahead
from stt_offboard.core.profiles import VEHICLE_TUBE
from stt_offboard.core.tube import (
    SpatiotemporalTube,
    detour_directions,
    side_direction,
)
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask
from stt_offboard.sim.scenarios import LOOKAHEAD_DEFAULTS, Scenario, random_scenario

DT = 0.02
TASK = ReachAvoidTask(start_m=(1.0, 1.0), start_radius_m=1.0, target_m=(8.0, 1.0),
                      target_radius_m=1.0, t_c_s=12.0)
PARAMS = replace(VEHICLE_TUBE, centre_accel_max_mps2=None)
NO_OBSTACLES = ObstacleSet(t_s=0.0, ids=np.zeros(0, dtype=np.int64),
                           centres_m=np.zeros((0, 2)), velocities_mps=np.zeros((0, 2)),
                           radii_m=np.zeros(0), radius_rates_mps=np.zeros(0))


def _dense_scene() -> tuple[Scenario, list[ObstacleSet]]:
    """A Table-3 tuning scene (seed 300008: 2D, 100 obstacles ≤ 1 m/s) and its reports, 50 Hz."""
    sc = random_scenario(300008, 2, 100, vehicle="first_order")
    return sc, [sc.obstacles.at(k * DT) for k in range(int(20.0 / DT) + 1)]


@pytest.mark.parametrize("dim", [2, 3])
def test_detour_directions_turn_the_goal_direction_by_45_90_135_and_180_degrees(
        dim: int) -> None:
    rng = np.random.default_rng(7)
    for _ in range(10):
        g = rng.normal(size=dim)
        g /= np.linalg.norm(g)
        dirs = detour_directions(g)
        assert dirs.shape == ((7, 2) if dim == 2 else (13, 3))
        assert np.allclose(np.linalg.norm(dirs, axis=1), 1.0)
        angles = np.degrees(np.arccos(np.clip(dirs @ g, -1.0, 1.0)))
        expected = [45.0, 90.0, 135.0] * (2 if dim == 2 else 4) + [180.0]
        np.testing.assert_allclose(angles, expected, atol=1e-9)
        # each group of three turns toward its own side direction
        for i, label in enumerate(range(1, 3 if dim == 2 else 5)):
            e = side_direction(g, label)
            assert np.all(dirs[3 * i:3 * i + 3] @ e > 0.7)


def test_set_goal_pulls_the_centre_and_none_restores_eta() -> None:
    tube = SpatiotemporalTube(TASK, PARAMS)
    np.testing.assert_array_equal(tube.goal_m, TASK.target_m)
    tube.set_goal(np.array([1.0, 6.0]))
    np.testing.assert_array_equal(tube.goal_m, [1.0, 6.0])
    t = 0.0
    for _ in range(50):
        t += DT
        tube.step(t, replace(NO_OBSTACLES, t_s=t))
    c = tube.centre_m
    assert c[1] > 1.5 and abs(c[0] - 1.0) < 1e-9  # straight up toward (1, 6), not to η
    tube.set_goal(None)
    np.testing.assert_array_equal(tube.goal_m, TASK.target_m)
    for _ in range(50):
        t += DT
        tube.step(t, replace(NO_OBSTACLES, t_s=t))
    heading = tube.centre_m - c
    to_eta = np.asarray(TASK.target_m) - c
    assert float(heading @ to_eta) / (np.linalg.norm(heading) * np.linalg.norm(to_eta)) > 0.999


@pytest.mark.parametrize("bad", [(1.0,), (1.0, 2.0, 3.0), (math.nan, 1.0), (1.0, math.inf)])
def test_a_bad_goal_is_refused(bad: tuple[float, ...]) -> None:
    tube = SpatiotemporalTube(TASK, PARAMS)
    with pytest.raises(ValueError, match="goal point"):
        tube.set_goal(np.array(bad))
    np.testing.assert_array_equal(tube.goal_m, TASK.target_m)


def test_rollouts_toward_a_goal_are_scored_against_eta() -> None:
    tube = SpatiotemporalTube(TASK, PARAMS)
    tube.step(DT, replace(NO_OBSTACLES, t_s=DT))
    ob = replace(NO_OBSTACLES, t_s=DT)
    eta = np.asarray(TASK.target_m)
    away = np.array([1.0, 8.0])
    (r_eta, d_eta), (r_away, d_away) = tube.rollouts(
        ob, (0, 0), 1.0, 10, 0.2, goals=np.vstack([eta, away]))
    assert r_eta == pytest.approx(r_away)  # nothing near: ρ = ρ_max either way
    # 2 s at ≤ v_max toward η leaves ≥ 7 − 2 v_max; toward (1, 8) the distance to η grows
    assert d_eta < 7.0 and d_away > 7.0
    # goals=None is the goal in force
    assert tube.rollouts(ob, (0,), 1.0, 10, 0.2) == [(r_eta, d_eta)]
    tube.set_goal(away)
    assert tube.rollouts(ob, (0,), 1.0, 10, 0.2) == [(r_away, d_away)]
    np.testing.assert_array_equal(tube.goal_m, away)  # a prediction changes nothing
    with pytest.raises(ValueError, match="goals"):
        tube.rollouts(ob, (0, 1), 1.0, 10, 0.2, goals=np.vstack([eta]))
    with pytest.raises(ValueError, match="goals"):
        tube.rollouts(ob, (0,), 1.0, 10, 0.2, goals=np.array([[math.nan, 1.0]]))


def test_detour_points_lie_on_the_circle_inside_the_shrunk_workspace() -> None:
    sc, reports = _dense_scene()
    tube = SpatiotemporalTube(sc.task, sc.tube_params)
    pts = tube.detour_points(3.0)  # σ = s = (1, 1): most candidates hit the arena's corner
    assert pts.shape == (7, 2)
    assert np.all(pts >= 0.3 - 1e-12) and np.all(pts <= 9.0 - 0.3 + 1e-12)
    for k in range(1, 300):
        tube.step(k * DT, reports[k])
    c = tube.centre_m
    pts = tube.detour_points(1.0)
    inside = np.all((pts > 0.3) & (pts < 8.7), axis=1)
    assert inside.sum() >= 3
    np.testing.assert_allclose(np.linalg.norm(pts[inside] - c, axis=1), 1.0, atol=1e-12)
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="detour distance"):
            tube.detour_points(bad)


def _fly(params: LookaheadParams) -> tuple[SpatiotemporalTube, SideSelector, list[bool]]:
    sc, reports = _dense_scene()
    tube = SpatiotemporalTube(sc.task, sc.tube_params)
    sel = SideSelector(params)
    detoured = []
    for k in range(1, len(reports)):
        sel.before_step(tube, reports[k])
        tube.step(k * DT, reports[k])
        on = sel.detour_m is not None
        assert on == bool(np.any(tube.goal_m != np.asarray(sc.task.target_m)))
        detoured.append(on)
    return tube, sel, detoured


def test_the_selector_takes_detours_when_the_sides_are_tight_and_drops_them_at_t_c() -> None:
    """The 2D preset (LOOKAHEAD_DEFAULTS) in a crowd of 100: detours are taken (this scene's
    tube is crushed without them: test_sim_stt_e2e), none is in force at or after t_c."""
    assert LOOKAHEAD_DEFAULTS.detour_distance_m > 0.0
    tube, sel, detoured = _fly(LOOKAHEAD_DEFAULTS)
    assert sel.detours > 0 and any(detoured)
    k_c = round(18.0 / DT)
    assert not any(detoured[k_c - 1:])
    np.testing.assert_array_equal(tube.goal_m, (8.0, 8.0))


def test_no_detour_when_off() -> None:
    _, sel, detoured = _fly(replace(LOOKAHEAD_DEFAULTS, detour_distance_m=0.0))
    assert sel.detours == 0 and not any(detoured) and sel.decisions > 20


@pytest.mark.parametrize(("change", "match"), [
    ({"detour_distance_m": -1.0}, "detour_distance_m"),
    ({"detour_trigger_m": math.nan}, "detour_trigger_m"),
])
def test_bad_detour_parameters_name_the_field(change: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        validate_lookahead(replace(LookaheadParams(), **change))
