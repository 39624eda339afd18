"""The along-sub-step (swept) gap check of the tube's sub-step acceptance
(tube_certificate._acceptable): an obstacle that is outside the ρ_min
margin at both ends of a sub-step but crosses the centre in between must not give a clean tick.

Independent oracle: the centre is held still (start = target, so the exact goal term is 0,
and an activation distance far below ρ_min, so no avoidance term moves it), which makes the
centre's path over the tick known exactly whatever sub-steps the tube took: σ(t) = σ(t0),
unless a last-resort step moved it (then ``fallback_step`` says so). The obstacles move
linearly, so the true minimum gap over the tick is a clamped quadratic minimum; it is also
re-sampled densely (50 points per max_substeps sub-step). The property:

    a tick whose certificate is ok and that took no last-resort step never had a gap ≤ 0
    along the way (for every obstacle that started outside the margin).

The hypothesis scenes aim fast obstacles at the centre so that most ticks cross a margin
and the "reports failure honestly" half is exercised; minimum counts of both kinds of tick
are asserted so the property cannot pass vacuously.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stt_offboard.core.profiles import VEHICLE_TUBE
from stt_offboard.core.tube import SpatiotemporalTube
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask, TubeParams, TubeSample

STILL = dataclasses.replace(VEHICLE_TUBE, activation_distance_m=1e-3,
                            wall_activation_distance_m=1e-3)
SAMPLES_PER_SUBSTEP = 50


def _task(dim: int) -> ReachAvoidTask:
    start = (1.0, -2.0, 3.0)[:dim]
    return ReachAvoidTask(start, 1.0, start, 1.0, 8.0)  # start = target: σ stays put


def _inflate(params: TubeParams) -> float:
    return params.vehicle_radius_m if params.mode == "vehicle" else 0.0


def exact_min_gap_m(centre_m: np.ndarray, obs: ObstacleSet, t0_s: float, t1_s: float,
                    params: TubeParams) -> np.ndarray:
    """Per obstacle, min over t ∈ [t0, t1] of ‖σ − o_j(t)‖ − ρ_o,j − inflation − ρ_min for a
    still centre and constant obstacle velocity (radius rates are 0 in these scenes)."""
    assert not obs.radius_rates_mps.any()
    w0 = centre_m - (obs.centres_m + (t0_s - obs.t_s) * obs.velocities_mps)  # σ − o_j(t0)
    rel = -obs.velocities_mps  # d(σ − o_j)/dt
    vv = np.einsum("ij,ij->i", rel, rel)
    s = np.clip(-np.einsum("ij,ij->i", w0, rel) / np.maximum(vv, 1e-300), 0.0, t1_s - t0_s)
    closest = np.linalg.norm(w0 + s[:, None] * rel, axis=1)
    return closest - obs.radii_m - _inflate(params) - params.rho_min_m  # type: ignore[no-any-return]


def dense_min_gap_m(centre_m: np.ndarray, obs: ObstacleSet, t0_s: float, t1_s: float,
                    params: TubeParams) -> np.ndarray:
    """The same minimum from a dense re-sampling of the tick (no closed form)."""
    n = SAMPLES_PER_SUBSTEP * params.max_substeps + 1
    ts = np.linspace(t0_s, t1_s, n)
    o = obs.centres_m[None, :, :] + (ts - obs.t_s)[:, None, None] * obs.velocities_mps[None]
    d = np.linalg.norm(centre_m[None, None, :] - o, axis=2)
    return (d - obs.radii_m - _inflate(params) - params.rho_min_m).min(axis=0)  # type: ignore[no-any-return]


def _clean(s: TubeSample) -> bool:
    return s.certificate.ok and not s.certificate.fallback_step


def _ball(t_s: float, centre: list[float], velocity: list[float], radius_m: float
          ) -> ObstacleSet:
    return ObstacleSet(t_s, np.array([3], dtype=np.int64), np.array([centre]),
                       np.array([velocity]), np.array([radius_m]), np.zeros(1))


# ---------------------------------------------------------------------------------------
# Hand-built: the crossing falls between every sub-step end the tube can try
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("max_substeps", [2, 3, 64])
def test_crossing_between_substep_ends_is_not_a_clean_tick(max_substeps: int) -> None:
    """A 0.1 m ball at 2000 m/s passes 0.1 m beside the still centre (margin ρ_min = 0.1 m:
    it is inside the margin for ≈ 0.35 m of its 40 m path, ≈ 0.17 ms of the 20 ms tick).
    The end-of-sub-step checks see positive gaps at every candidate end; only the swept
    check sees the crossing: without it this tick is certified clean."""
    params = dataclasses.replace(STILL, max_substeps=max_substeps)
    task = _task(2)
    centre = np.array(task.start_m)
    dt = 0.02
    speed = 2000.0
    # crosses x = σ_x at t = 0.3137 dt: not a dyadic fraction of the tick, so no halving
    # of a sub-step lands on it
    y0 = centre[1] + speed * 0.3137 * dt
    obs = _ball(0.0, [centre[0] + 0.1, y0], [0.0, -speed], 0.1)
    # the oracle: the crossing happened, and the tick's ends are outside the margin
    assert exact_min_gap_m(centre, obs, 0.0, dt, params)[0] < -0.05
    assert dense_min_gap_m(centre, obs, 0.0, dt, params)[0] < 0.0
    for t in (0.0, dt):
        end = exact_min_gap_m(centre, obs, t, t, params)[0]
        assert end > 1.0
    tube = SpatiotemporalTube(task, params)
    s = tube.step(dt, obs)
    assert not _clean(s), s.certificate
    if not s.certificate.fallback_step:
        np.testing.assert_array_equal(s.centre_m, centre)


def test_a_near_miss_is_a_clean_tick() -> None:
    """The other half: the same ball passing 0.35 m beside the centre (0.15 m outside the
    margin) does not fail the tick, so the test above is about the crossing."""
    params = dataclasses.replace(STILL, max_substeps=3)
    task = _task(2)
    centre = np.array(task.start_m)
    dt, speed = 0.02, 2000.0
    obs = _ball(0.0, [centre[0] + 0.35, centre[1] + speed * 0.3137 * dt], [0.0, -speed], 0.1)
    assert exact_min_gap_m(centre, obs, 0.0, dt, params)[0] > 0.1
    s = SpatiotemporalTube(task, params).step(dt, obs)
    assert _clean(s), s.certificate
    np.testing.assert_array_equal(s.centre_m, centre)


# ---------------------------------------------------------------------------------------
# Random scenes biased toward failing ticks
# ---------------------------------------------------------------------------------------

PARAM_SETS = [
    STILL,
    dataclasses.replace(STILL, max_substeps=2),
    dataclasses.replace(STILL, max_substeps=3, vehicle_radius_m=0.1),
    dataclasses.replace(STILL, max_substeps=8, centre_accel_max_mps2=None),
    dataclasses.replace(STILL, max_substeps=5, rho_min_m=0.3, rho_max_m=1.2),
]


@st.composite
def aimed_scene(draw: Any) -> tuple[int, int, float, ObstacleSet]:
    """1-4 balls outside the margin at t0, flying at the still centre (with a random miss
    distance) fast enough to reach it within the tick more often than not."""
    dim = draw(st.sampled_from([2, 3]))
    p_ix = draw(st.integers(0, len(PARAM_SETS) - 1))
    dt = draw(st.sampled_from([0.005, 0.02, 0.05]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    params = PARAM_SETS[p_ix]
    centre = np.array(_task(dim).start_m)
    m = int(rng.integers(1, 5))
    radii = rng.uniform(0.05, 0.6, m)
    outside = radii + _inflate(params) + params.rho_min_m
    start_d = outside + rng.uniform(1e-3, 3.0, m)
    u = rng.normal(size=(m, dim))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    centres = centre + u * start_d[:, None]
    # aim point: within ± 1.5 × (radius + margin) of the centre, so some miss and some hit
    aim = centre + rng.uniform(-1.5, 1.5, (m, dim)) * outside[:, None]
    direction = aim - centres
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    # time to reach the aim point: a fraction 0.05-3 of the tick (log-uniform speed)
    reach_s = dt * np.exp(rng.uniform(math.log(0.05), math.log(3.0), m))
    speed = np.linalg.norm(aim - centres, axis=1) / reach_s
    obs = ObstacleSet(0.0, np.arange(m, dtype=np.int64), centres, direction * speed[:, None],
                      radii, np.zeros(m))
    return dim, p_ix, dt, obs


def test_clean_ticks_never_crossed_a_margin() -> None:
    counts = {"examples": 0, "failing": 0, "crossed": 0, "clean": 0}

    @settings(max_examples=300, deadline=None, derandomize=True, database=None)
    @given(aimed_scene())
    def one_tick(scene: tuple[int, int, float, ObstacleSet]) -> None:
        dim, p_ix, dt, obs = scene
        params = PARAM_SETS[p_ix]
        task = _task(dim)
        centre = np.array(task.start_m)
        tube = SpatiotemporalTube(task, params)
        s = tube.step(dt, obs)
        exact = exact_min_gap_m(centre, obs, 0.0, dt, params)
        dense = dense_min_gap_m(centre, obs, 0.0, dt, params)
        assert np.all(dense >= exact - 1e-9)  # the closed form is the minimum
        crossed = bool(exact.min() <= 0.0 or dense.min() <= 0.0)
        counts["examples"] += 1
        counts["crossed"] += crossed
        if _clean(s):
            counts["clean"] += 1
            np.testing.assert_array_equal(s.centre_m, centre)  # the path is known
            assert not crossed, (exact, dense, s.certificate)
        else:
            counts["failing"] += 1
            if not s.certificate.fallback_step:  # honest end facts: the end is in a margin
                assert s.certificate.centre_margin_m <= 0.0 or not s.certificate.tube_clear \
                    or not s.certificate.radius_positive

    one_tick()
    n = counts["examples"]
    assert n >= 250, counts
    # measured (seeded: derandomize): 244 of 300 ticks cross a margin (all flagged), 56 are
    # clean; the bounds keep both halves of the property exercised
    assert counts["crossed"] >= 0.5 * n, counts
    assert counts["failing"] >= counts["crossed"], counts
    assert counts["clean"] >= 0.1 * n, counts
