"""Adversarial tests of the tube core: inputs built to make the certificate lie.

Every check here is independent of tube.py's internals where it can be: distances are
recomputed from σ, the obstacles as reported and extrapolated to t_s (radius rate floored
at 0), with the vehicle-radius inflation, and compared with the certificate.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stt_offboard.core.profiles import VEHICLE_TUBE
from stt_offboard.core.tube import (
    PAPER_PARAMS_2D,
    PAPER_PARAMS_3D,
    SpatiotemporalTube,
)
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask, TubeParams, TubeSample

TASK_2D = ReachAvoidTask((0.0, 0.0), 1.0, (10.0, 0.0), 1.0, 16.0)
TASK_3D = ReachAvoidTask((0.0, 0.0, 0.0), 1.0, (8.0, 3.0, -2.0), 1.0, 16.0)
UNLIMITED = dataclasses.replace(VEHICLE_TUBE, centre_accel_max_mps2=None)


def _obs(t_s: float, centres: list[list[float]], velocities: list[list[float]],
         radius_m: float) -> ObstacleSet:
    c = np.array(centres, dtype=np.float64)
    m = c.shape[0]
    return ObstacleSet(t_s, np.arange(m, dtype=np.int64), c,
                       np.array(velocities, dtype=np.float64), np.full(m, radius_m),
                       np.zeros(m))


def _exact_dhat(s: TubeSample, obs: ObstacleSet, params: TubeParams) -> np.ndarray:
    """d̂_j at s.t_s, from scratch: constant-velocity extrapolation, radius floored at 0."""
    dt = s.t_s - obs.t_s
    centres = obs.centres_m + dt * obs.velocities_mps
    radii = np.maximum(obs.radii_m + dt * obs.radius_rates_mps, 0.0)
    inflate = params.vehicle_radius_m if params.mode == "vehicle" else 0.0
    dhat: np.ndarray = np.linalg.norm(s.centre_m - centres, axis=1) - radii - inflate
    return dhat


def _assert_honest(s: TubeSample, obs: ObstacleSet, params: TubeParams) -> None:
    assert np.isfinite(s.centre_m).all() and np.isfinite(s.centre_velocity_mps).all()
    assert math.isfinite(s.radius_m) and math.isfinite(s.radius_rate_mps)
    cert = s.certificate
    dhat = _exact_dhat(s, obs, params)
    dmin = float(dhat.min()) if dhat.size else math.inf
    tol = 1e-9 * (1.0 + float(np.abs(s.centre_m).max()))
    if dhat.size:
        assert cert.centre_margin_m == pytest.approx(dmin - params.rho_min_m, abs=tol)
        assert cert.clearance_m == pytest.approx(dmin - s.radius_m, abs=tol)
    # A certificate that says ok must be true beyond rounding.
    if cert.tube_clear:
        assert s.radius_m <= dmin + tol
    if cert.centre_margin_ok:
        assert dmin - params.rho_min_m > -tol
    assert cert.radius_positive == (s.radius_m > 0.0)
    if dmin - s.radius_m > tol:
        assert cert.tube_clear
    if dmin - params.rho_min_m > tol:
        assert cert.centre_margin_ok


# ---------------------------------------------------------------------------------------
# Hand-built cases
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("max_substeps", [2, 64])
@pytest.mark.parametrize("speed_mps", [37.5, 3000.0])
def test_obstacle_crossing_the_centre_within_a_substep_is_flagged(
    max_substeps: int, speed_mps: float
) -> None:
    """An obstacle that starts and ends the tick outside the ρ_min margin but passes through
    σ(t0) in between. The centre moves at most v_max·dt = 0.04 m in the tick, so whatever
    path it took its margin was entered: the tick may not look like a clean step (regression:
    a positive gap that ended wider than it started skipped the swept check)."""
    params = dataclasses.replace(UNLIMITED, max_substeps=max_substeps)
    tube = SpatiotemporalTube(TASK_2D, params)
    obs = _obs(0.0, [[0.0, 0.35]], [[0.0, -speed_mps]], 0.1)
    s = tube.step(0.02, obs)
    _assert_honest(s, obs, params)
    # Independent: the obstacle centre passes through σ(0); the centre stays within
    # v_max·dt of σ(0), so the margin gap along the tick reached ≤ 0.
    reach = params.centre_speed_max_mps * 0.02
    assert 0.0 - 0.1 - params.rho_min_m + reach < 0.0
    assert s.certificate.fallback_step or not s.certificate.ok


@pytest.mark.parametrize("params", [VEHICLE_TUBE, UNLIMITED, PAPER_PARAMS_2D],
                         ids=["accel", "unlimited", "paper"])
@pytest.mark.parametrize("with_obstacle", [False, True], ids=["empty", "obstacle"])
@pytest.mark.parametrize("dt_s", [5e-324, 1e-320, 1e-300, 1e-13])
def test_negligible_tick_is_finite_and_honest(
    params: TubeParams, with_obstacle: bool, dt_s: float
) -> None:
    """Regression: a first tick of subnormal length made 1/dt = inf: NaN centre (acceleration
    limit, no obstacles), a ValueError (with obstacles) or a NaN centre velocity (all modes)."""
    obs = (_obs(0.0, [[3.0, 0.4]], [[-0.5, 0.0]], 0.5) if with_obstacle
           else ObstacleSet.empty(2))
    tube = SpatiotemporalTube(TASK_2D, params)
    s = tube.step(dt_s, obs)
    _assert_honest(s, obs, params)
    assert s.t_s == dt_s and tube.t_s == dt_s
    assert np.array_equal(s.centre_m, np.array(TASK_2D.start_m))
    # Normal ticks continue from there, and a negligible tick mid-flight keeps the rates.
    s1 = tube.step(0.02, obs)
    _assert_honest(s1, obs, params)
    s2 = tube.step(0.02 + 1e-13, obs)
    _assert_honest(s2, obs, params)
    assert np.array_equal(s2.centre_m, s1.centre_m)
    assert np.array_equal(s2.centre_velocity_mps, s1.centre_velocity_mps)
    s3 = tube.step(0.04, obs)
    _assert_honest(s3, obs, params)
    assert float(np.linalg.norm(s3.centre_m - s1.centre_m)) > 0.0


# ---------------------------------------------------------------------------------------
# Random adversarial scenes (hypothesis drives a seeded generator)
# ---------------------------------------------------------------------------------------

PAPER_MODERATE = dataclasses.replace(UNLIMITED, mode="paper")
PARAM_SETS: dict[str, TubeParams] = {
    "vehicle_accel": VEHICLE_TUBE,
    "vehicle_unlimited": UNLIMITED,
    "vehicle_inflated": dataclasses.replace(VEHICLE_TUBE, vehicle_radius_m=0.25),
    "vehicle_tight_budget": dataclasses.replace(UNLIMITED, max_substeps=3,
                                                vehicle_radius_m=0.1),
    "paper_moderate": PAPER_MODERATE,
    "paper_table1_3d": PAPER_PARAMS_3D,
}


def _field(rng: np.random.Generator, t_s: float, centre: np.ndarray, m: int, speed: float,
           id_mode: str, at_centre: bool, identical: bool) -> ObstacleSet:
    dim = centre.shape[0]
    c = centre + rng.uniform(-3.0, 3.0, (m, dim))
    v = rng.normal(size=(m, dim)) * speed
    r = rng.choice([0.0, 0.05, 0.3, 0.6], size=m)
    rr = np.where(rng.uniform(size=m) < 0.3, rng.uniform(-0.3, 0.3, m), 0.0)
    if m and at_centre:
        c[0] = centre  # obstacle exactly at σ
    if m and identical:
        c[:] = c[0]
        v[:] = v[0]
        r[:] = r[0]
        rr[:] = rr[0]
    if id_mode == "duplicate":
        ids = np.full(m, 7, dtype=np.int64)
    elif id_mode == "reused":
        ids = rng.integers(0, 4, m).astype(np.int64)
    else:
        ids = rng.permutation(m).astype(np.int64) * 5
    return ObstacleSet(t_s, ids, c, v, r, rr)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    seed=st.integers(0, 2**31 - 1),
    dim=st.sampled_from([2, 3]),
    pname=st.sampled_from(sorted(PARAM_SETS)),
    m=st.sampled_from([0, 1, 3, 12, 40, 200]),
    speed=st.sampled_from([0.0, 0.5, 3.0, 20.0]),
    id_mode=st.sampled_from(["unique", "duplicate", "reused"]),
    dt_kind=st.sampled_from(["50hz", "5hz", "tiny", "mixed"]),
    near_t_c=st.booleans(),
)
def test_certificate_never_lies_and_fast_path_equals_general_path(
    seed: int, dim: int, pname: str, m: int, speed: float, id_mode: str, dt_kind: str,
    near_t_c: bool,
) -> None:
    """Every tick: the certificate agrees with an independent exact computation, nothing is
    non-finite, and the fast path changes nothing: a copy of the tube's state forced onto the
    general path for the same tick gives the bit-identical centre and certificate."""
    rng = np.random.default_rng(seed)
    params = PARAM_SETS[pname]
    task = TASK_2D if dim == 2 else TASK_3D
    tube = SpatiotemporalTube(task, params)
    t = 0.0
    if near_t_c:  # start just before t_c with a clear field
        t = task.t_c_s - 0.05
        tube.step(t, ObstacleSet.empty(dim, t))
    for _ in range(12):
        if dt_kind == "50hz":
            dt = 0.02
        elif dt_kind == "5hz":
            dt = 0.2
        elif dt_kind == "tiny":
            dt = float(rng.choice([1e-9, 1e-6, 1e-4]))
        else:
            dt = float(rng.choice([1e-7, 0.013, 0.02, 0.2]))
        t_next = t + dt
        if near_t_c and t < task.t_c_s < t_next and rng.uniform() < 0.3:
            t_next = task.t_c_s  # land exactly on t_c
        t = t_next
        k = m if m < 40 else int(rng.integers(m // 2, m + 1))  # appear / disappear
        report_t = t + float(rng.uniform(-0.05, 0.05))  # report older or newer than t_s
        obs = _field(rng, report_t, tube.centre_m, k, speed, id_mode,
                     at_centre=rng.uniform() < 0.15, identical=rng.uniform() < 0.1)
        twin = copy.deepcopy(tube)  # same state, then forced onto the general path
        twin._near = True  # (private: this is its test)
        s = tube.step(t, obs)
        s_twin = twin.step(t, obs)
        _assert_honest(s, obs, params)
        assert s.certificate.substeps <= params.max_substeps
        assert np.array_equal(s.centre_m, s_twin.centre_m)
        # σ̇ = Δσ/dt: the fast path divides the proposed Δσ, the general one σ(t_s) − σ(t0);
        # they may differ by the rounding of σ (an ulp of σ over dt), nothing more.
        ulp_tol = 4.0 * float(np.spacing(1.0 + np.abs(s.centre_m).max())) / dt
        assert np.allclose(s.centre_velocity_mps, s_twin.centre_velocity_mps, rtol=0.0,
                           atol=ulp_tol)
        assert s.radius_m == s_twin.radius_m
        assert s.certificate == s_twin.certificate


# ---------------------------------------------------------------------------------------
# v_j memory after an id is reused by a different obstacle
# ---------------------------------------------------------------------------------------


@settings(max_examples=80, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), dim=st.sampled_from([2, 3, 4]),
       k=st.integers(1, 6), tilt=st.sampled_from([0.0, 1e-9, 1e-3, 0.1, 0.19]),
       stale=st.sampled_from(["parallel", "random", "antiparallel_goal"]))
def test_remembered_tangent_is_unit_and_orthogonal_after_id_reuse(
    seed: int, dim: int, k: int, tilt: float, stale: str
) -> None:
    """The memory holds v_j of *another* obstacle that had the same id (or several with a
    duplicated id): whatever it holds, the v_j used now is unit and ⟂ m_j."""
    from stt_offboard.core.tube_constants import _DEGENERATE_SIN, _KEEP_SIDE_SIN
    from stt_offboard.core.tube_geometry import _tangents  # private: the hysteresis itself

    rng = np.random.default_rng(seed)
    ghat = rng.normal(size=dim)
    ghat /= np.linalg.norm(ghat)
    # goal nearly straight behind / in front of each obstacle: the weak-projection branch
    mhat = np.sign(rng.uniform(-1.0, 1.0, (k, 1))) * ghat + tilt * rng.normal(size=(k, dim))
    mhat /= np.linalg.norm(mhat, axis=1)[:, None]
    ids = rng.integers(0, 3, k).astype(np.int64)  # duplicates among the current ones too
    mem_ids = np.sort(rng.integers(0, 3, 4).astype(np.int64))
    if stale == "parallel":  # previous v exactly along the new m_j: nothing left to project
        mem_v = np.repeat(mhat[:1], 4, axis=0)
    elif stale == "antiparallel_goal":
        mem_v = np.repeat(-ghat[None, :], 4, axis=0)
    else:
        mem_v = rng.normal(size=(4, dim))
        mem_v /= np.linalg.norm(mem_v, axis=1)[:, None]
    for has_goal in (True, False):
        g = ghat if has_goal else np.zeros(dim)
        v = _tangents(g, mhat, ids, mem_ids, mem_v, has_goal, np.zeros(k), False,
                      _KEEP_SIDE_SIN, _DEGENERATE_SIN)
        assert np.isfinite(v).all()
        np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-9)
        np.testing.assert_allclose(np.sum(v * mhat, axis=1), 0.0, atol=1e-9)


# ---------------------------------------------------------------------------------------
# Non-finite / invalid obstacle values
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "report_t_s", "centre", "velocity", "radius", "rate"),
    [
        ("velocities_mps", 0.02, [1.0, 0.5], [math.inf, 0.0], 0.2, 0.0),
        ("velocities_mps", 0.0, [1.0, 0.5], [math.inf, math.inf], 0.2, 0.0),
        ("velocities_mps", 0.02, [1.0, 0.5], [math.nan, 0.0], 0.2, 0.0),
        ("radius_rates_mps", 0.0, [1.0, 0.5], [0.0, 0.0], 0.2, math.inf),
        ("radius_rates_mps", 0.0, [1.0, 0.5], [0.0, 0.0], 0.2, -math.inf),
        ("radius_rates_mps", 0.02, [1.0, 0.5], [0.0, 0.0], 0.2, math.nan),
        ("centres_m", 0.02, [math.inf, 0.5], [0.0, 0.0], 0.2, 0.0),
        ("radii_m", 0.02, [3.0, 0.5], [0.0, 0.0], math.inf, 0.0),
        ("radii_m", 0.0, [3.0, 0.5], [0.0, 0.0], math.inf, 0.1),
        ("radii_m", 0.02, [3.0, 0.5], [0.0, 0.0], math.nan, 0.0),
        ("radii_m", 0.02, [0.5, 0.0], [0.0, 0.0], -0.3, 0.0),
        ("t_s", math.inf, [1.0, 0.5], [1.0, 1.0], 0.2, 0.0),
        ("t_s", math.nan, [1.0, 0.5], [1.0, 1.0], 0.2, 0.0),
    ],
)
def test_invalid_obstacle_values_raise_naming_the_field(
    field: str, report_t_s: float, centre: list[float], velocity: list[float], radius: float,
    rate: float,
) -> None:
    """Regression: an infinite entry did not come out as a NaN distance, so it was accepted:
    an obstacle at (or extrapolated to) infinity silently dropped out of an ok certificate,
    an infinite radius gave ρ = NaN; a negative radius was used as reported. A clear error
    instead, from step and from sample. A second obstacle at (5, 5) makes sure a finite d̂
    elsewhere does not hide the bad one."""
    obs = ObstacleSet(
        report_t_s, np.array([1, 2], dtype=np.int64),
        np.array([centre, [5.0, 5.0]]), np.array([velocity, [0.0, 0.0]]),
        np.array([radius, 0.3]), np.array([rate, 0.0]),
    )
    with pytest.raises(ValueError, match=field):
        SpatiotemporalTube(TASK_2D, VEHICLE_TUBE).step(0.02, obs)
    with pytest.raises(ValueError, match=field):
        SpatiotemporalTube(TASK_2D, UNLIMITED).sample(obs)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_value_screen_overflow_is_not_an_error() -> None:
    """The kernel's cheap screen (sum of centres + Frobenius speed bound) overflows for
    entries ~1e200; the exact check behind it must let such finite input through (the far
    obstacles drop out: ρ = ρ_max), and still name a NaN behind the overflow."""
    obs = ObstacleSet(0.0, np.array([1, 2], dtype=np.int64),
                      np.array([[1.5e308, 0.0], [1.5e308, 0.4]]),
                      np.array([[1e200, 0.0], [-0.5, 0.0]]), np.array([0.2, 0.3]),
                      np.array([0.0, 1e200]))
    sample = SpatiotemporalTube(TASK_2D, VEHICLE_TUBE).sample(obs)
    assert sample.radius_m == VEHICLE_TUBE.rho_max_m and sample.certificate.ok
    bad = dataclasses.replace(obs, radius_rates_mps=np.array([math.nan, 0.0]))
    with pytest.raises(ValueError, match="radius_rates_mps"):
        SpatiotemporalTube(TASK_2D, VEHICLE_TUBE).sample(bad)
