"""The workspace X as a tube constraint (T13, stt_offboard/core/workspace.py)."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from _plain_kernel import uncompiled
from _workspace_reference import augment_reference

from stt_offboard.core import tube_obstacles
from stt_offboard.core.assumptions import check_mission_assumptions
from stt_offboard.core.tube import PAPER_PARAMS_2D, SpatiotemporalTube
from stt_offboard.core.tube_layout import ERR_IDS, ERR_SHAPE, OK, state_vector
from stt_offboard.core.tube_obstacles import _augment, _faces_inputs_ok
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask, TubeParams, Workspace
from stt_offboard.core.workspace import Walls, workspace_clearance_m
from stt_offboard.sim.scenarios import TUBE_DEFAULTS

X = Workspace((0.0, 0.0), (9.0, 4.0))
TASK = ReachAvoidTask((1.0, 1.0), 1.0, (8.0, 1.0), 1.0, 10.0, workspace=X)
DT = 0.02


def _wall_obstacle(t_s: float) -> ObstacleSet:
    """A static ball just above the straight path: the tube passes it on the wall's side."""
    return ObstacleSet(t_s, np.array([0]), np.array([[4.5, 1.45]]), np.zeros((1, 2)),
                       np.array([0.5]), np.zeros(1))


def _fly(task: ReachAvoidTask, params: TubeParams, ticks: int) -> list:
    tube = SpatiotemporalTube(task, params)
    return [tube.step(DT * k, _wall_obstacle(DT * k)) for k in range(1, ticks + 1)]


def _kst(workspace: Workspace, params: TubeParams, centre_m: np.ndarray) -> np.ndarray:
    """The kernel's state vector with σ = ``centre_m``, built as core/tube.py builds it
    (tube_layout.state_vector with the tube's Walls; t_c, η, σ̇ do not enter _augment)."""
    n = centre_m.shape[0]
    return state_vector(params, 10.0, np.zeros(n), np.asarray(centre_m, dtype=np.float64),
                        np.zeros(n), np.zeros(n), Walls(workspace, params))


def _kernel_augment(workspace: Workspace, params: TubeParams, obstacles: ObstacleSet,
                    centre_m: np.ndarray, dt_s: float, fn: Any = _augment) -> ObstacleSet:
    """The kernel's tube_obstacles._augment (the one the tube runs) as an ObstacleSet."""
    n = centre_m.shape[0]
    c, v, r, rr, ids = fn(obstacles.centres_m, obstacles.velocities_mps, obstacles.radii_m,
                          obstacles.radius_rates_mps, obstacles.ids,
                          _kst(workspace, params, centre_m), n, dt_s)
    return ObstacleSet(obstacles.t_s, ids, c, v, r, rr)


def test_the_tube_stays_inside_x_where_it_would_leave_without_it() -> None:
    free = _fly(replace(TASK, workspace=None), TUBE_DEFAULTS, 700)
    assert min(s.centre_m[1] - s.radius_m for s in free) < -0.5  # leaves X by > 0.5 m
    assert all(s.certificate.workspace_clearance_m == math.inf for s in free)
    # 18 s: the gap between the ball and the wall (0.95 m) holds the centre back for ~6 s
    # (wall and obstacle repulsion against the goal term), so it arrives after t_c = 10 s
    fenced = _fly(TASK, TUBE_DEFAULTS, 900)
    for s in fenced:
        exact = workspace_clearance_m(X, s.centre_m, s.radius_m)
        assert exact >= 0.0 and s.certificate.in_workspace and s.certificate.ok
        assert s.certificate.workspace_clearance_m == pytest.approx(exact, abs=1e-12)
    assert min(s.centre_m[1] - s.radius_m for s in fenced) < 0.1  # it did press on the wall
    assert np.linalg.norm(fenced[-1].centre_m - np.asarray(TASK.target_m)) < 0.01


def test_paper_mode_ignores_the_workspace() -> None:
    params = replace(PAPER_PARAMS_2D, k1=0.25, k2=1.0, k3=1.5)
    a = _fly(TASK, params, 100)
    b = _fly(replace(TASK, workspace=None), params, 100)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.centre_m, y.centre_m) and x.radius_m == y.radius_m


def test_walls_are_balls_tangent_to_the_inward_shifted_faces_near_the_centre() -> None:
    params = replace(TUBE_DEFAULTS, wall_virtual_radius_m=1.0, centre_speed_max_mps=1.5)
    none = ObstacleSet.empty(2, 0.5)
    centre = np.array([1.0, 3.5])
    aug = _kernel_augment(X, params, none, centre, DT)
    eps = (1.5 * DT) ** 2 / 2.0
    # reach = max(0.9, ρ_max + cutoff = 4.4) + travel: every face but x = 9 (8 m away)
    assert aug.ids.tolist() == [-1, -3, -4]  # axis by axis, lo face before hi face
    rows = {int(i): c for i, c in zip(aug.ids, aug.centres_m, strict=True)}
    np.testing.assert_allclose(rows[-1], [0.0 + eps - 1.0, 3.5])  # lo face of x
    np.testing.assert_allclose(rows[-3], [1.0, 0.0 + eps - 1.0])  # lo face of y
    np.testing.assert_allclose(rows[-4], [1.0, 4.0 - eps + 1.0])  # hi face of y
    assert np.all(aug.radii_m == 1.0) and not aug.velocities_mps.any()
    assert not aug.radius_rates_mps.any()
    # far from every face (a large box): nothing is added
    big = _kernel_augment(Workspace((-50.0, -50.0), (50.0, 50.0)), params, none, np.zeros(2), DT)
    assert big.count == 0


def test_the_tubes_state_vector_is_the_one_the_augment_tests_build() -> None:
    """_kst above builds what SpatiotemporalTube hands the kernel (so the kernel tests below
    read X, R and the reach where the tube puts them)."""
    params = replace(TUBE_DEFAULTS, wall_virtual_radius_m=0.7, vehicle_radius_m=0.2)
    tube = SpatiotemporalTube(TASK, params)
    mine = state_vector(params, TASK.t_c_s, np.asarray(TASK.target_m, dtype=np.float64),
                        np.asarray(TASK.start_m, dtype=np.float64), np.zeros(2), np.zeros(2),
                        Walls(X, params))
    assert np.array_equal(tube._kst, mine, equal_nan=True)  # P_AMAX: NaN = no limit


def test_the_kernels_faces_equal_the_numpy_oracle_bit_for_bit() -> None:
    """Randomized (seeded) kernel vs tests/core/_workspace_reference.py: boxes, radii R, speed
    bounds, vehicle radii, reaches, tick lengths (0, negative, NaN, inf, long enough to hit
    the ε cap), centres inside and outside X, 0-4 reported obstacles, 2D and 3D. Bitwise: both
    evaluate the same IEEE expressions in the same order, so any difference is a real one.
    Compiled and uncompiled (what runs without numba)."""
    rng = np.random.default_rng(20)
    plain = uncompiled(tube_obstacles)._augment
    seen = {"none": 0, "some": 0, "all": 0, "capped": 0, "outside": 0}
    for case in range(400):
        n = 2 + case % 2
        lo = rng.uniform(-5.0, 0.0, n)
        ws = Workspace(tuple(lo.tolist()), tuple((lo + rng.uniform(0.5, 12.0, n)).tolist()))
        params = replace(
            TUBE_DEFAULTS, wall_virtual_radius_m=float(rng.uniform(0.05, 3.0)),
            centre_speed_max_mps=float(rng.uniform(0.1, 5.0)),
            vehicle_radius_m=float(rng.choice([0.0, rng.uniform(0.0, 0.5)])),
            wall_activation_distance_m=float(rng.uniform(0.0, 2.0)),
            radius_cutoff_extra_m=float(rng.uniform(0.0, 4.0)))
        dt = float(rng.choice([0.0, -DT, math.nan, math.inf, DT, rng.uniform(0.0, 0.5)]))
        centre = rng.uniform(np.asarray(ws.lo_m) - 0.5, np.asarray(ws.hi_m) + 0.5)
        m = int(rng.integers(0, 5))
        obs = ObstacleSet(1.0, rng.integers(0, 100, m), rng.normal(size=(m, n)) * 3.0,
                          rng.normal(size=(m, n)), rng.uniform(0.1, 1.0, m),
                          rng.normal(size=m) * 0.1)
        want = augment_reference(ws, params, obs, centre, dt)
        for fn in (_augment, plain):
            got = _kernel_augment(ws, params, obs, centre, dt, fn)
            for field in ("ids", "centres_m", "velocities_mps", "radii_m", "radius_rates_mps"):
                a, b = getattr(got, field), getattr(want, field)
                assert a.dtype == b.dtype and np.array_equal(a, b), (case, field, a, b)
        k = want.count - m
        seen["none" if k == 0 else "all" if k == 2 * n else "some"] += 1
        travel = params.centre_speed_max_mps * dt if dt > 0.0 and math.isfinite(dt) else 0.0
        seen["capped"] += k > 0 and travel * travel / (2.0 * params.wall_virtual_radius_m) > 0.05
        seen["outside"] += k > 0 and not workspace_clearance_m(ws, centre, 0.0) >= 0.0
    assert min(seen.values()) >= 10, seen  # every branch was exercised


def test_the_kernel_refuses_bad_shapes_and_negative_ids_before_adding_faces() -> None:
    """What _augment relies on (it does not bounds-check: numba): tube.py raises on these."""
    obs = _wall_obstacle(0.02)
    args = (obs.centres_m, obs.velocities_mps, obs.radii_m, obs.radius_rates_mps)
    assert _faces_inputs_ok(2, *args, obs.ids) == OK
    assert _faces_inputs_ok(3, *args, obs.ids) == ERR_SHAPE
    assert _faces_inputs_ok(2, np.zeros((2, 2)), *args[1:], obs.ids) == ERR_SHAPE
    assert _faces_inputs_ok(2, *args, np.array([-1])) == ERR_IDS


def test_the_virtual_ball_never_overstates_the_plane_distance_within_a_tick() -> None:
    """The discrete-time argument: over one tick the centre moves ≤ v_max·dt, and the ball
    of the face moved inward by ε is never farther than the true face (the kernel's balls)."""
    rng = np.random.default_rng(3)
    params = replace(TUBE_DEFAULTS, centre_speed_max_mps=1.5)
    none = ObstacleSet.empty(2, 0.0)
    checked = 0
    for r_w in (0.2, 1.0, 3.0):
        p_w = replace(params, wall_virtual_radius_m=r_w)
        for _ in range(2000):
            c0 = rng.uniform([0.05, 0.05], [8.95, 3.95])
            aug = _kernel_augment(X, p_w, none, c0, DT)
            step = rng.normal(size=2)
            c1 = c0 + step / np.linalg.norm(step) * rng.uniform(0, 1.5 * DT)
            ball = np.linalg.norm(aug.centres_m - c1, axis=1) - aug.radii_m
            plane = []
            for i in aug.ids.tolist():
                axis, hi = divmod(-i - 1, 2)
                plane.append(X.hi_m[axis] - c1[axis] if hi else c1[axis] - X.lo_m[axis])
            assert np.all(ball <= np.asarray(plane) + 1e-12)
            checked += aug.count
    assert checked > 6000  # faces were there to check (near every face of this 9 × 4 box)


def test_negative_obstacle_ids_are_refused_with_a_workspace() -> None:
    tube = SpatiotemporalTube(TASK, TUBE_DEFAULTS)
    bad = replace(_wall_obstacle(0.02), ids=np.array([-1]))
    with pytest.raises(ValueError, match="ids must be >= 0"):
        tube.step(0.02, bad)


def test_bad_obstacle_shapes_get_the_tubes_error_with_a_workspace() -> None:
    tube = SpatiotemporalTube(TASK, TUBE_DEFAULTS)
    bad = replace(_wall_obstacle(0.02), centres_m=np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"obstacles.centres_m must have shape \(1, 2\)"):
        tube.step(0.02, bad)


@pytest.mark.parametrize(
    ("workspace", "match"),
    [
        (Workspace((0.0,), (9.0,)), r"workspace.lo_m has 1 coordinates"),
        (Workspace((0.0, 5.0), (9.0, 4.0)), r"lo_m\[1\] \(5.0\) must be < .*hi_m\[1\] \(4.0\)"),
        (Workspace((0.0, -math.inf), (9.0, 4.0)), r"workspace.lo_m\[1\] must be finite"),
    ],
)
def test_rejects_a_bad_workspace(workspace: Workspace, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        SpatiotemporalTube(replace(TASK, workspace=workspace), TUBE_DEFAULTS)


def test_rejects_a_bad_wall_parameter() -> None:
    with pytest.raises(ValueError, match="wall_virtual_radius_m"):
        SpatiotemporalTube(TASK, replace(TUBE_DEFAULTS, wall_virtual_radius_m=0.0))
    with pytest.raises(ValueError, match="wall_activation_distance_m"):
        SpatiotemporalTube(TASK, replace(TUBE_DEFAULTS, wall_activation_distance_m=-1.0))


def test_assumptions_need_s_and_eta_clear_of_the_faces() -> None:
    ok = check_mission_assumptions(TASK, TUBE_DEFAULTS, _wall_obstacle(0.0))
    assert ok.workspace_fits and ok.ok
    near = replace(TASK, start_m=(1.0, 0.8))  # 0.8 m from y = 0 < max(ρ_max, d_act,w) = 0.9
    verdict = check_mission_assumptions(near, TUBE_DEFAULTS, ObstacleSet.empty(2))
    assert not verdict.workspace_fits and not verdict.ok
    assert any("start s = (1.0, 0.8) is 0.8 m from the nearest face" in m
               for m in verdict.messages)
    outside = replace(TASK, target_m=(9.5, 1.0))
    verdict = check_mission_assumptions(outside, TUBE_DEFAULTS, ObstacleSet.empty(2))
    assert not verdict.workspace_fits
    # paper mode ignores X
    paper = replace(PAPER_PARAMS_2D, k1=0.25)
    assert check_mission_assumptions(near, paper, ObstacleSet.empty(2)).workspace_fits
