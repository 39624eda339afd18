"""Centre acceleration limit (vehicle mode, TubeParams.centre_accel_max_mps2) and its override.

σ̈ is measured as the tube's own tick-to-tick ‖Δσ̇‖/dt (what the controller's feedforward
sees). Bounds: a_c when both ticks took one sub-step; 2·a_c otherwise (the tick-average of a
piecewise-constant σ̇ whose jumps are ≤ a_c·h; docs/tube.md). Ticks with the override flag (this
or the previous one) are exempt: there safety went first and the certificate says so.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from stt_offboard.core.assumptions import check_accel_envelope, stopping_distance_m
from stt_offboard.core.profiles import VEHICLE_TUBE
from stt_offboard.core.tube import PAPER_PARAMS_2D, SpatiotemporalTube
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask, TubeParams, TubeSample

DT = 0.02
TASK_2D = ReachAvoidTask((1.0, 1.0), 1.0, (8.0, 8.0), 1.0, 18.0)
TASK_3D = ReachAvoidTask((1.0, 1.0, 1.0), 1.0, (8.0, 8.0, 8.0), 1.0, 16.0)
A_C = VEHICLE_TUBE.centre_accel_max_mps2
assert A_C is not None


def _obs(centres: list[list[float]], radii: list[float], vel: list[list[float]]) -> ObstacleSet:
    c = np.array(centres, dtype=np.float64)
    m = c.shape[0]
    return ObstacleSet(0.0, np.arange(m, dtype=np.int64), c, np.array(vel, dtype=np.float64),
                       np.array(radii, dtype=np.float64), np.zeros(m))


def _run(task: ReachAvoidTask, params: TubeParams, field: ObstacleSet, duration_s: float,
         dt: float = DT) -> list[TubeSample]:
    tube = SpatiotemporalTube(task, params)
    return [tube.step(k * dt, field.extrapolated(k * dt))
            for k in range(1, round(duration_s / dt) + 1)]


def assert_accel_bounded(samples: list[TubeSample], a_c: float, dt: float = DT) -> int:
    """Assert the bound on every non-override tick; return the number of exempt ticks."""
    prev_v = np.zeros_like(samples[0].centre_velocity_mps)  # σ̇(0) = 0
    prev_subs, prev_over = 1, False
    exempt = 0
    for s in samples:
        c = s.certificate
        acc = float(np.linalg.norm(s.centre_velocity_mps - prev_v)) / dt
        if c.accel_limit_overridden or prev_over:
            exempt += 1
        else:
            single = c.substeps == 1 and prev_subs == 1
            bound = a_c if single else 2.0 * a_c
            assert acc <= bound * (1 + 1e-9) + 1e-9, (s.t_s, acc, c)
        prev_v, prev_subs, prev_over = s.centre_velocity_mps, c.substeps, c.accel_limit_overridden
    return exempt


def test_preset_value_is_about_half_the_vehicle_acceleration() -> None:
    assert A_C is not None and 1.5 <= A_C <= 2.5


@pytest.mark.parametrize("task", [TASK_2D, TASK_3D], ids=["2d", "3d"])
def test_clear_scene_accel_bounded_and_target_reached_at_t_c(task: ReachAvoidTask) -> None:
    # The simulator's tube (1.5 m/s) and the preset (2 m/s) speed limits.
    for vmax in (1.5, VEHICLE_TUBE.centre_speed_max_mps):
        params = dataclasses.replace(VEHICLE_TUBE, centre_speed_max_mps=vmax)
        samples = _run(task, params, ObstacleSet.empty(task.dim), task.t_c_s + 1.0)
        assert assert_accel_bounded(samples, A_C) == 0
        first = samples[0]
        # σ̇(0) = 0: the first tick may only reach a_c·dt, and the limit did bind there.
        assert float(np.linalg.norm(first.centre_velocity_mps)) <= A_C * DT * (1 + 1e-12)
        assert first.certificate.accel_limited
        assert not any(s.certificate.accel_limit_overridden for s in samples)
        at_tc = next(s for s in samples if s.t_s >= task.t_c_s - 1e-9)
        assert float(np.linalg.norm(at_tc.centre_m - np.array(task.target_m))) < 0.05
        assert all(s.certificate.ok for s in samples)


def test_no_limit_where_it_does_not_bind_is_bit_exact() -> None:
    """A limit that never binds changes nothing (the exact goal solution is kept bit for bit);
    paper mode ignores the limit."""
    obs = _obs([[4.5, 4.5]], [0.5], [[0.05, 0.0]])
    base = dataclasses.replace(VEHICLE_TUBE, centre_accel_max_mps2=None)
    huge = dataclasses.replace(VEHICLE_TUBE, centre_accel_max_mps2=1e9)
    for a, b in zip(_run(TASK_2D, base, obs, 19.0), _run(TASK_2D, huge, obs, 19.0), strict=True):
        np.testing.assert_array_equal(a.centre_m, b.centre_m)
        assert a.radius_m == b.radius_m
        assert not b.certificate.accel_limited and not b.certificate.accel_limit_overridden
    paper = dataclasses.replace(PAPER_PARAMS_2D, centre_accel_max_mps2=0.5)
    for a, b in zip(_run(TASK_2D, PAPER_PARAMS_2D, obs, 2.0), _run(TASK_2D, paper, obs, 2.0),
                    strict=True):
        np.testing.assert_array_equal(a.centre_m, b.centre_m)


def test_busy_scene_accel_bounded_and_safe() -> None:
    """The centre weaves between crossing obstacles: the limit binds, σ̈ stays bounded, the
    certificate stays ok."""
    rng = np.random.default_rng(3)
    m = 12
    centres = rng.uniform(2.5, 7.0, (m, 2))
    vel = rng.normal(size=(m, 2))
    vel *= rng.uniform(0.2, 0.6, (m, 1)) / np.linalg.norm(vel, axis=1)[:, None]
    field = _obs(centres.tolist(), [0.3] * m, vel.tolist())
    samples = _run(TASK_2D, VEHICLE_TUBE, field, 19.0)
    assert all(s.certificate.ok for s in samples)
    assert max(s.active_obstacles for s in samples) >= 2
    exempt = assert_accel_bounded(samples, A_C)
    assert exempt <= 4
    assert sum(s.certificate.accel_limited for s in samples) > 50
    # Without the limit the same scene turns much harder (what the limit is for).
    free = dataclasses.replace(VEHICLE_TUBE, centre_accel_max_mps2=None)
    raw = _run(TASK_2D, free, field, 19.0)
    acc = np.linalg.norm(np.diff([s.centre_velocity_mps for s in raw], axis=0), axis=1) / DT
    assert float(acc.max()) > 4.0 * A_C


def test_override_fires_head_on_and_the_tube_stays_safe() -> None:
    """Centre cruising at full speed, an obstacle head-on at 1 m/s: with a_c = 0.5 m/s² the
    relative stopping distance (2 + 1)²/(2·0.5) = 9 m is far beyond the 1.5 m activation
    distance, so the braking envelope must lift the limit; the certificate stays ok."""
    task = ReachAvoidTask((0.0, 0.0), 1.0, (30.0, 0.0), 1.0, 16.0)
    params = dataclasses.replace(VEHICLE_TUBE, centre_accel_max_mps2=0.5)
    field = _obs([[14.0, 0.05]], [0.5], [[-1.0, 0.0]])
    samples = _run(task, params, field, 10.0)
    assert all(s.certificate.ok for s in samples)
    over = [s for s in samples if s.certificate.accel_limit_overridden]
    assert over, "the override never fired"
    assert all(s.active_obstacles >= 1 for s in over)  # only where an obstacle acts
    assert_accel_bounded(samples, 0.5)
    # Honest flag: every tick that changed σ̇ faster than 2·a_c says so.
    prev = np.zeros(2)
    for s in samples:
        if float(np.linalg.norm(s.centre_velocity_mps - prev)) / DT > 2 * 0.5 * (1 + 1e-6):
            assert s.certificate.accel_limit_overridden or s.certificate.substeps > 1
        prev = s.centre_velocity_mps
    # The envelope brakes early: the centre keeps its distance instead of grazing the ρ_min
    # margin on sub-steps and halvings (without the envelope check: margin ~0, 64 sub-steps).
    assert min(s.certificate.centre_margin_m for s in samples) > 0.3
    assert max(s.certificate.substeps for s in samples) <= 2


def test_stopping_distance_check() -> None:
    p = dataclasses.replace(VEHICLE_TUBE, centre_speed_max_mps=1.5, activation_distance_m=2.0,
                            centre_accel_max_mps2=2.0)
    assert stopping_distance_m(p, 1.0) == pytest.approx(2.5**2 / 4.0)
    assert check_accel_envelope(p, 1.0) is None  # 1.5625 m < 2.0 m
    msg = check_accel_envelope(dataclasses.replace(p, centre_accel_max_mps2=1.0), 1.0)
    assert msg is not None and "activation_distance_m" in msg and "3.125" in msg
    assert check_accel_envelope(dataclasses.replace(p, centre_accel_max_mps2=None), 5.0) is None
    assert check_accel_envelope(dataclasses.replace(p, mode="paper"), 5.0) is None
    with pytest.raises(ValueError, match="obstacle_speed_max_mps"):
        check_accel_envelope(p, math.nan)


@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_rejects_bad_accel_limit(value: float) -> None:
    params = dataclasses.replace(VEHICLE_TUBE, centre_accel_max_mps2=value)
    with pytest.raises(ValueError, match="centre_accel_max_mps2"):
        SpatiotemporalTube(TASK_2D, params)
