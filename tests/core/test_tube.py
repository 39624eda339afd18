"""The online tube (paper §3): hand values, exact goal term, hysteresis, discrete safety."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from _tube_reference import avoidance_terms, centre_velocity_mps  # the oracle's eqs. (6)-(7)

from stt_offboard.core.assumptions import check_mission_assumptions
from stt_offboard.core.profiles import VEHICLE_TUBE
from stt_offboard.core.smoothmin import smooth_min
from stt_offboard.core.tube import (
    PAPER_PARAMS_2D,
    PAPER_PARAMS_3D,
    SpatiotemporalTube,
)
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask, TubeParams, TubeSample

DT = 0.02


def obstacles(
    centres: list[list[float]],
    radii: list[float],
    velocities: list[list[float]] | None = None,
    t_s: float = 0.0,
    ids: list[int] | None = None,
    rates: list[float] | None = None,
) -> ObstacleSet:
    c = np.array(centres, dtype=np.float64)
    m = c.shape[0]
    return ObstacleSet(
        t_s=t_s,
        ids=np.array(ids if ids is not None else list(range(m)), dtype=np.int64),
        centres_m=c,
        velocities_mps=np.zeros_like(c) if velocities is None else np.array(velocities, float),
        radii_m=np.array(radii, dtype=np.float64),
        radius_rates_mps=np.zeros(m) if rates is None else np.array(rates, dtype=np.float64),
    )


def tube_radius_m(centre_m: np.ndarray, obs: ObstacleSet, params: TubeParams) -> float:
    """The radius (15) the tube reports at ``centre_m`` (its start) against ``obs`` as
    reported at t = 0: a sample of a tube that starts there."""
    c = tuple(float(x) for x in centre_m)
    return SpatiotemporalTube(ReachAvoidTask(c, 1.0, c, 1.0, 10.0), params).sample(obs).radius_m


def exact_dhat(centre: np.ndarray, obs: ObstacleSet, inflate: float = 0.0) -> np.ndarray:
    pairs = zip(obs.centres_m, obs.radii_m, strict=True)
    return np.array([math.dist(centre, o) - (r + inflate) for o, r in pairs])


def run(
    tube: SpatiotemporalTube, field: ObstacleSet, duration_s: float, dt: float = DT
) -> list[tuple[TubeSample, ObstacleSet]]:
    """Step at 1/dt (50 Hz); obstacles reported at each tick time (constant velocity)."""
    out = []
    for k in range(1, round(duration_s / dt) + 1):
        t = k * dt
        obs_t = field.extrapolated(t)
        out.append((tube.step(t, obs_t), obs_t))
    return out


TASK_2D = ReachAvoidTask((1.0, 1.0), 1.0, (8.0, 8.0), 1.0, 18.0)
TASK_3D = ReachAvoidTask((1.0, 1.0, 1.0), 1.0, (8.0, 8.0, 8.0), 1.0, 16.0)


# ------------------------------------------------------------------ radius (15)


def test_radius_hand_value_and_bounds() -> None:
    params = dataclasses.replace(VEHICLE_TUBE, nu_per_m=8.0)
    obs = obstacles([[1.0, 0.0], [0.0, 1.2]], [0.5, 0.4])
    centre = np.zeros(2)
    dhat = np.array([0.5, 0.8])
    expected = -math.log(math.exp(-8 * 0.9) + math.exp(-8 * 0.5) + math.exp(-8 * 0.8)) / 8
    rho = tube_radius_m(centre, obs, params)
    assert rho == pytest.approx(expected, abs=1e-14)
    d_smooth = smooth_min(dhat, 8.0)  # eq. (9)
    assert rho <= d_smooth <= dhat.min()
    assert rho <= params.rho_max_m


def test_radius_is_rho_max_when_clear_and_ignores_far_obstacles() -> None:
    params = VEHICLE_TUBE
    centre = np.zeros(3)
    assert tube_radius_m(centre, ObstacleSet.empty(3), params) == params.rho_max_m
    near = obstacles([[1.2, 0.0, 0.0]], [0.3])
    both = obstacles([[1.2, 0.0, 0.0], [30.0, 0.0, 0.0]], [0.3, 0.3])
    # The far one is > ρ_max + cutoff away: dropped; its weight is e^{-ν·28} anyway.
    assert tube_radius_m(centre, both, params) == tube_radius_m(centre, near, params)
    full = smooth_min(np.array([0.9, 0.9, 29.7]), params.nu_per_m)
    assert tube_radius_m(centre, both, params) == pytest.approx(full, abs=1e-12)


def test_vehicle_mode_inflates_paper_mode_does_not() -> None:
    obs = obstacles([[1.0, 0.0]], [0.3])
    vehicle = dataclasses.replace(VEHICLE_TUBE, vehicle_radius_m=0.2, nu_per_m=8.0)
    paper = dataclasses.replace(vehicle, mode="paper")
    c = np.zeros(2)
    assert tube_radius_m(c, obs, vehicle) == pytest.approx(smooth_min(np.array([0.9, 0.5]), 8.0))
    assert tube_radius_m(c, obs, paper) == pytest.approx(smooth_min(np.array([0.9, 0.7]), 8.0))


def test_theorem_3_1_iii_bound_fails_with_several_obstacles_at_the_margin() -> None:
    """Paper: ρ ≥ −1/ν ln(e^{−νρmax} + e^{−νρmin}) ≈ 0.0987 m with ν = 8. With m obstacles
    at the margin the true floor is −1/ν ln(m e^{−νρmin} + e^{−νρmax}) ≥ ρmin − ln(m+1)/ν."""
    params = dataclasses.replace(PAPER_PARAMS_2D, nu_per_m=8.0)
    paper_bound = -math.log(math.exp(-8 * 0.9) + math.exp(-8 * 0.1)) / 8
    eps = 1e-9
    rho_at = {}
    for m in (1, 2, 3):
        # m obstacles of radius 0.5 around the origin, each with d̂ = ρmin + eps.
        angles = 2 * math.pi * np.arange(m) / m
        centres = [[0.6 * math.cos(a) + eps * math.cos(a), 0.6 * math.sin(a) + eps * math.sin(a)]
                   for a in angles]
        obs = obstacles(centres, [0.5] * m)
        rho_at[m] = tube_radius_m(np.zeros(2), obs, params)
        true_floor = -math.log(m * math.exp(-8 * 0.1) + math.exp(-8 * 0.9)) / 8
        assert rho_at[m] == pytest.approx(true_floor, abs=1e-7)
        assert rho_at[m] >= 0.1 - math.log(m + 1) / 8
    assert rho_at[1] == pytest.approx(paper_bound, abs=1e-7)
    assert rho_at[2] < 0.02 < paper_bound  # positive, but 7x below the claimed bound
    assert rho_at[3] < 0.0  # Theorem 3.1 (iii) violated
    # The tube reports it: the certificate is not ok although Γ ∩ U = ∅ still holds.
    ang = 2 * math.pi * np.arange(3) / 3
    obs3 = obstacles([[0.6000001 * math.cos(a), 0.6000001 * math.sin(a)] for a in ang], [0.5] * 3)
    task = ReachAvoidTask((0.0, 0.0), 1.0, (0.0, 0.0), 1.0, 10.0)
    cert = SpatiotemporalTube(task, params).sample(obs3).certificate
    assert cert.tube_clear and cert.centre_margin_ok and not cert.radius_positive
    assert not cert.ok


# ------------------------------------------------------------------ eqs. (6)-(7)


def test_centre_velocity_hand_value_paper_mode() -> None:
    params = TubeParams(rho_max_m=0.9, rho_min_m=0.1, k1=1.0, k2=1.0, k3=1.0, mode="paper")
    task = ReachAvoidTask((0.0, 0.0), 1.0, (10.0, 0.0), 1.0, 10.0)
    obs = obstacles([[0.0, -0.6]], [0.2], ids=[7])
    centre = np.zeros(2)
    # By hand: diff = (0, 0.6), d̂ = 0.4, gap = 0.3.
    theta = 1 / 0.4 - 1 / 0.9
    m = np.array([0.0, 0.6]) / 0.3**3
    v = np.array([1.0, 0.0])  # ⟂ m, toward the goal
    goal = 1.0 * 10.0 / (10.0 - 5.0) * np.array([10.0, 0.0])
    expected = goal + theta * (m + v)
    terms = avoidance_terms(centre, obs, task, params)
    assert terms.indices.tolist() == [0]
    assert terms.theta[0] == pytest.approx(theta, rel=1e-14)
    np.testing.assert_allclose(terms.m[0], m, rtol=1e-13)
    np.testing.assert_allclose(terms.v[0], v, atol=1e-15)
    assert float(terms.m[0] @ terms.v[0]) == pytest.approx(0.0, abs=1e-12)
    got = centre_velocity_mps(5.0, centre, obs, task, params)
    np.testing.assert_allclose(got, expected, rtol=1e-13)


def test_centre_velocity_vehicle_mode_is_clipped_and_uses_activation_distance() -> None:
    params = dataclasses.replace(VEHICLE_TUBE, activation_distance_m=1.5)
    task = ReachAvoidTask((0.0, 0.0), 1.0, (10.0, 0.0), 1.0, 10.0)
    # d̂ = 1.2: beyond ρ_max (paper: inactive) but inside the activation distance.
    obs = obstacles([[0.0, -1.4]], [0.2])
    terms = avoidance_terms(np.zeros(2), obs, task, params)
    assert terms.theta[0] == pytest.approx(1 / 1.2 - 1 / 1.5)
    paper_terms = avoidance_terms(np.zeros(2), obs, task, dataclasses.replace(params, mode="paper"))
    assert paper_terms.indices.size == 0
    # Near t_c the goal term is 0.125·10/(10 − 9)·10 = 12.5 m/s: clipped, direction kept.
    raw = params.k1 * 10.0 / (10.0 - 9.0) * np.array([10.0, 0.0]) + terms.velocity_mps
    v = centre_velocity_mps(9.0, np.zeros(2), obs, task, params)
    np.testing.assert_allclose(v, raw / np.linalg.norm(raw) * params.centre_speed_max_mps,
                               rtol=1e-12)


def test_tangent_is_orthogonal_and_unit_in_3d_including_degenerate_goal() -> None:
    params = VEHICLE_TUBE
    task = ReachAvoidTask((0.0, 0.0, 0.0), 1.0, (5.0, 0.0, 0.0), 1.0, 10.0)
    rng = np.random.default_rng(3)
    centres = rng.uniform(-1.0, 1.0, size=(20, 3))
    centres /= np.linalg.norm(centres, axis=1)[:, None] / 0.8
    centres[0] = [0.8, 0.0, 0.0]  # goal straight behind this one: degenerate projection
    obs = ObstacleSet(0.0, np.arange(20), centres, np.zeros((20, 3)), np.full(20, 0.2),
                      np.zeros(20))
    t = avoidance_terms(np.zeros(3), obs, task, params)
    assert t.indices.size == 20
    np.testing.assert_allclose(np.linalg.norm(t.v, axis=1), 1.0, rtol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", t.v, t.m), 0.0, atol=1e-9)
    # Degenerate: deterministic fallback axis (least aligned with m̂ = −x: the y axis).
    np.testing.assert_allclose(t.v[0], [0.0, 1.0, 0.0], atol=1e-12)
    assert np.all(np.isfinite(t.velocity_mps))


# ------------------------------------------------------------------ exact goal term


# The exact goal solution is what eq. (6) integrates to without a centre acceleration limit
# (σ̇ jumps at t = 0); the limited centre is tested in test_tube_accel.py.
UNLIMITED = dataclasses.replace(VEHICLE_TUBE, centre_accel_max_mps2=None)


@pytest.mark.parametrize("task", [TASK_2D, TASK_3D], ids=["2d", "3d"])
@pytest.mark.parametrize("params", [UNLIMITED, PAPER_PARAMS_2D], ids=["vehicle", "paper"])
def test_reaches_target_exactly_at_t_c_without_obstacles(
    task: ReachAvoidTask, params: TubeParams
) -> None:
    tube = SpatiotemporalTube(task, params)
    eta = np.array(task.target_m)
    empty = ObstacleSet.empty(task.dim)
    assert tube.sample(empty).radius_m == params.rho_max_m
    samples = []
    # A tick length that does not divide t_c, so one tick straddles t_c.
    dt = 0.03
    k = 0
    while k * dt < task.t_c_s + 2.0:
        k += 1
        samples.append(tube.step(k * dt, ObstacleSet.empty(task.dim, k * dt)))
    before = [s for s in samples if s.t_s < task.t_c_s]
    after = [s for s in samples if s.t_s >= task.t_c_s]
    assert all(s.phase == "reach" for s in before) and all(s.phase == "stay" for s in after)
    # Analytic solution of the goal-only ODE at every tick: σ − η = (s − η)(1 − t/t_c)^{k1 t_c}.
    p = params.k1 * task.t_c_s
    s0 = np.array(task.start_m)
    for s in before[:: max(1, len(before) // 25)]:
        expect = eta + (s0 - eta) * (1 - s.t_s / task.t_c_s) ** p
        if params.mode == "vehicle":
            np.testing.assert_allclose(s.centre_m, expect, atol=1e-9)
        assert np.all(np.isfinite(s.centre_velocity_mps))
    # Through t_c: at η within 1e-9 (the straddling tick lands on t_c exactly, then stays).
    np.testing.assert_allclose(after[0].centre_m, eta, atol=1e-9)
    np.testing.assert_allclose(after[-1].centre_m, eta, atol=1e-9)
    assert all(s.radius_m == params.rho_max_m for s in samples)
    assert all(s.certificate.ok for s in samples)
    if params.mode == "vehicle":  # continuous: the tick speeds decay smoothly to ~0 at t_c
        speeds = [float(np.linalg.norm(s.centre_velocity_mps)) for s in samples]
        assert max(abs(a - b) for a, b in itertools.pairwise(speeds)) < 0.02
        assert speeds[len(before)] < 0.02


def test_stay_phase_pulls_back_to_target() -> None:
    task = ReachAvoidTask((0.0, 0.0), 1.0, (2.0, 0.0), 1.0, 2.0)
    tube = SpatiotemporalTube(task, VEHICLE_TUBE)
    run(tube, ObstacleSet.empty(2), 2.0)
    # An obstacle passes right over η after t_c: avoidance is still on, then σ returns.
    field = obstacles([[2.0, -3.0]], [0.3], [[0.0, 1.0]], t_s=2.0)
    worst = math.inf
    deviation = 0.0
    for k in range(1, 501):
        t = 2.0 + k * DT
        s = tube.step(t, field.extrapolated(t))
        assert s.phase == "stay"
        assert s.certificate.ok
        worst = min(worst, s.certificate.centre_margin_m)
        moved = float(np.linalg.norm(s.centre_m - task.target_m))
        deviation = max(deviation, moved)
    assert worst < 0.8 and deviation > 0.2  # it came close and was pushed aside ...
    assert moved < 0.05  # ... and returned once the obstacle had passed


def test_reported_rates_are_tick_differences() -> None:
    tube = SpatiotemporalTube(TASK_2D, VEHICLE_TUBE)
    field = obstacles([[4.0, 2.5]], [0.4], [[0.0, 0.2]])
    s0 = tube.sample(field)
    assert s0.radius_rate_mps == 0.0 and not s0.centre_velocity_mps.any()
    prev = s0
    for k in range(1, 120):
        s = tube.step(k * DT, field.extrapolated(k * DT))
        np.testing.assert_allclose(s.centre_velocity_mps, (s.centre_m - prev.centre_m) / DT,
                                   rtol=1e-9, atol=1e-12)
        assert s.radius_rate_mps == pytest.approx((s.radius_m - prev.radius_m) / DT, abs=1e-9)
        prev = s


# ------------------------------------------------------------------ hysteresis


def test_side_hysteresis_goal_straight_behind_obstacle() -> None:
    """Goal exactly behind a static obstacle whose reported position jitters ±5 cm sideways
    every tick, flipping the sign of R90 m̂ · ĝ. The stateless v_j flips with it; the tube's
    lateral motion must not (it keeps the side per obstacle id)."""
    task = ReachAvoidTask((0.0, 0.0), 1.0, (10.0, 0.0), 1.0, 16.0)
    params = dataclasses.replace(VEHICLE_TUBE, k1=0.2)
    tube = SpatiotemporalTube(task, params)
    flips_stateless = 0
    last_stateless = 0.0
    lateral_velocity_signs = set()
    lateral = []
    for k in range(1, 16 * 50):
        t = k * DT
        noise = 0.05 * (1 if k % 2 else -1)
        obs = obstacles([[4.0, noise]], [0.5], t_s=t, ids=[42])
        s = tube.step(t, obs)
        assert s.certificate.ok
        if s.active_obstacles and s.centre_m[0] < 3.5:
            side = float(avoidance_terms(s.centre_m, obs, task, params).v[0][1])
            flips_stateless += side * last_stateless < 0
            last_stateless = side
            if abs(s.centre_velocity_mps[1]) > 1e-6:
                lateral_velocity_signs.add(math.copysign(1.0, s.centre_velocity_mps[1]))
        lateral.append(float(s.centre_m[1]))
    assert flips_stateless >= 5  # the scene really provokes flipping
    assert len(lateral_velocity_signs) == 1  # the tube never turned back
    signs = {math.copysign(1.0, y) for y in lateral if abs(y) > 1e-3}
    assert len(signs) == 1  # went round one side only
    assert max(abs(y) for y in lateral) > 0.5  # and actually went round
    np.testing.assert_allclose(s.centre_m, task.target_m, atol=1e-6)


# ------------------------------------------------------------------ discrete safety


def _assert_safe(trace: list[tuple[TubeSample, ObstacleSet]], params: TubeParams) -> None:
    for s, obs in trace:
        c = s.certificate
        assert c.ok, (s.t_s, c)
        assert c.substeps <= params.max_substeps
        dhat = exact_dhat(s.centre_m, obs, params.vehicle_radius_m)
        assert dhat.min() - params.rho_min_m > 0.0  # centre outside every ρ_min margin
        assert s.radius_m <= dhat.min()  # Γ ∩ U = ∅, exact
        assert c.centre_margin_m == pytest.approx(dhat.min() - params.rho_min_m, abs=1e-12)
        assert float(np.linalg.norm(s.centre_velocity_mps)) <= params.centre_speed_max_mps * (
            1 + 1e-9
        )


def test_head_on_obstacle_at_1_mps() -> None:
    task = ReachAvoidTask((0.0, 0.0), 1.0, (10.0, 0.0), 1.0, 16.0)
    field = obstacles([[12.0, 0.0]], [0.5], [[-1.0, 0.0]])
    trace = run(SpatiotemporalTube(task, VEHICLE_TUBE), field, 18.0)
    _assert_safe(trace, VEHICLE_TUBE)
    assert min(s.certificate.centre_margin_m for s, _ in trace) < 0.8  # a real encounter
    np.testing.assert_allclose(trace[-1][0].centre_m, task.target_m, atol=0.05)


def test_fast_crossing_obstacle() -> None:
    task = ReachAvoidTask((0.0, 0.0, 0.0), 1.0, (10.0, 0.0, 0.0), 1.0, 16.0)
    # Crosses the straight path at 1.8 m/s (just under the 2 m/s centre limit) about when
    # the centre gets there.
    field = obstacles([[3.5, -5.0, 0.0]], [0.4], [[0.0, 1.8, 0.0]])
    trace = run(SpatiotemporalTube(task, VEHICLE_TUBE), field, 16.0)
    _assert_safe(trace, VEHICLE_TUBE)
    assert min(s.certificate.centre_margin_m for s, _ in trace) < 0.7
    assert any(s.certificate.speed_limited for s, _ in trace)
    # The same scene with late ticks (0.2 s, a scheduling hiccup): sub-steps keep it safe.
    late = run(SpatiotemporalTube(task, VEHICLE_TUBE), field, 16.0, dt=0.2)
    _assert_safe(late, VEHICLE_TUBE)
    assert max(s.certificate.substeps for s, _ in late) > 1


# Weak repulsion lets the centre get close to the margins, where sub-stepping has to work.
WEAK = dataclasses.replace(VEHICLE_TUBE, k2=0.0001, k3=0.05)


def _pincer(speed_mps: float) -> ObstacleSet:
    """Two obstacles converging on the centre's straight path from both sides."""
    y0 = 2.3 * speed_mps / 0.9
    return obstacles([[2.6, -y0], [2.6, y0]], [0.5, 0.5], [[0.0, speed_mps], [0.0, -speed_mps]])


def test_two_obstacles_closing_a_gap_substeps_rise() -> None:
    task = ReachAvoidTask((0.0, 0.0), 1.0, (10.0, 0.0), 1.0, 16.0)
    trace = run(SpatiotemporalTube(task, WEAK), _pincer(0.9), 16.0)
    _assert_safe(trace, WEAK)
    subs = [s.certificate.substeps for s, _ in trace]
    margins = [s.certificate.centre_margin_m for s, _ in trace]
    assert min(margins) < 0.1  # really close to the ρ_min margin ...
    assert max(subs) > 1  # ... sub-steps rise there ...
    assert all(m < 0.2 for m, n in zip(margins, subs, strict=True) if n > 1)  # ... only there
    assert not any(s.certificate.substep_budget_exhausted for s, _ in trace)
    np.testing.assert_allclose(trace[-1][0].centre_m, task.target_m, atol=1e-6)


def _honest(trace: list[tuple[TubeSample, ObstacleSet]], params: TubeParams) -> None:
    for s, obs in trace:
        assert np.all(np.isfinite(s.centre_m)) and math.isfinite(s.radius_m)
        dhat = exact_dhat(s.centre_m, obs, params.vehicle_radius_m)
        facts = s.radius_m <= dhat.min() and s.radius_m > 0 and dhat.min() > params.rho_min_m
        assert s.certificate.ok == facts
        assert s.certificate.substeps <= params.max_substeps


def test_obstacle_faster_than_the_centre_is_reported_not_hidden() -> None:
    """A big obstacle ramming the centre at 3 m/s (> 2 m/s limit): the tube cannot escape; it
    must say so through the certificate and still return finite values."""
    task = ReachAvoidTask((0.0, 0.0), 1.0, (10.0, 0.0), 1.0, 16.0)
    field = obstacles([[12.0, 0.0]], [3.0], [[-3.0, 0.0]])
    trace = run(SpatiotemporalTube(task, VEHICLE_TUBE), field, 6.0)
    _honest(trace, VEHICLE_TUBE)
    assert sum(not s.certificate.ok for s, _ in trace) > 10
    assert any(s.certificate.fallback_step for s, _ in trace)
    assert any(s.certificate.substep_budget_exhausted for s, _ in trace)


def test_substep_budget_floor_is_reported() -> None:
    task = ReachAvoidTask((0.0, 0.0), 1.0, (10.0, 0.0), 1.0, 16.0)
    # The pincer's timing assumes the unlimited centre (full speed from t = 0).
    params = dataclasses.replace(WEAK, max_substeps=2, k2=0.0005, centre_accel_max_mps2=None)
    trace = run(SpatiotemporalTube(task, params), _pincer(1.5), 16.0)
    _honest(trace, params)
    assert any(s.certificate.substep_budget_exhausted for s, _ in trace)


@pytest.mark.parametrize(
    ("task", "params"), [(TASK_2D, PAPER_PARAMS_2D), (TASK_3D, PAPER_PARAMS_3D),
                         (TASK_2D, VEHICLE_TUBE), (TASK_3D, VEHICLE_TUBE)],
    ids=["paper-2d", "paper-3d", "vehicle-2d", "vehicle-3d"],
)
def test_basic_reach_with_an_obstacle_on_the_straight_path(
    task: ReachAvoidTask, params: TubeParams
) -> None:
    mid = [4.5] * task.dim
    field = obstacles([mid], [0.5], [[0.05] + [0.0] * (task.dim - 1)])
    trace = run(SpatiotemporalTube(task, params), field, task.t_c_s + 1.0)
    assert all(s.certificate.ok for s, _ in trace)
    assert all(exact_dhat(s.centre_m, o).min() > params.rho_min_m for s, o in trace)
    np.testing.assert_allclose(trace[-1][0].centre_m, task.target_m, atol=1e-6)


# ------------------------------------------------------------------ validation


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"rho_min_m": 0.9}, "rho_min_m"),
        ({"rho_min_m": 0.0}, "rho_min_m"),
        ({"nu_per_m": 0.0}, "nu_per_m"),
        ({"nu_per_m": math.nan}, "nu_per_m"),
        ({"k1": -1.0}, "k1"),
        ({"k2": 0.0}, "k2"),
        ({"k3": -0.1}, "k3"),
        ({"centre_speed_max_mps": 0.0}, "centre_speed_max_mps"),
        ({"max_substeps": 1}, "max_substeps"),
        ({"substep_gap_fraction": 1.0}, "substep_gap_fraction"),
        ({"mode": "fast"}, "mode"),
        ({"vehicle_radius_m": -0.1}, "vehicle_radius_m"),
    ],
)
def test_rejects_bad_params(change: dict[str, object], field: str) -> None:
    params = dataclasses.replace(VEHICLE_TUBE, **change)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=field):
        SpatiotemporalTube(TASK_2D, params)


@pytest.mark.parametrize(
    ("task", "field"),
    [
        (ReachAvoidTask((0.0, 0.0), 1.0, (1.0, 1.0, 1.0), 1.0, 10.0), "target_m"),
        (ReachAvoidTask((0.0, 0.0), 1.0, (1.0, 1.0), 1.0, 0.0), "t_c_s"),
        (ReachAvoidTask((0.0, 0.0), 1.0, (1.0, 1.0), 1.0, -3.0), "t_c_s"),
        (ReachAvoidTask((0.0, math.inf), 1.0, (1.0, 1.0), 1.0, 10.0), r"start_m\[1\]"),
        (ReachAvoidTask((0.0, 0.0), 0.0, (1.0, 1.0), 1.0, 10.0), "start_radius_m"),
        (ReachAvoidTask((0.0,), 1.0, (1.0,), 1.0, 10.0), "start_m"),
    ],
)
def test_rejects_bad_task(task: ReachAvoidTask, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        SpatiotemporalTube(task, VEHICLE_TUBE)


def test_rejects_bad_obstacles_and_time() -> None:
    tube = SpatiotemporalTube(TASK_2D, VEHICLE_TUBE)
    with pytest.raises(ValueError, match="centres_m"):
        tube.step(DT, ObstacleSet.empty(3, DT))
    nan_obs = obstacles([[math.nan, 2.0]], [0.3])
    with pytest.raises(ValueError, match="centres_m"):
        tube.step(DT, nan_obs)
    tube.step(DT, ObstacleSet.empty(2))
    with pytest.raises(ValueError, match="t_s"):
        tube.step(0.0, ObstacleSet.empty(2))
    same = tube.step(DT, ObstacleSet.empty(2))  # no advance: a sample at the same time
    assert same.t_s == DT and same.certificate.substeps == 0


# ------------------------------------------------------------------ mission assumptions


def test_mission_assumptions_ok_and_each_failure_named() -> None:
    clear = obstacles([[4.0, 4.0]], [0.5])
    ok = check_mission_assumptions(TASK_2D, VEHICLE_TUBE, clear)
    assert ok.ok and ok.messages == ()
    bad_k1 = check_mission_assumptions(
        TASK_2D, dataclasses.replace(VEHICLE_TUBE, k1=0.05), clear
    )
    assert not bad_k1.k1_tc_gt_1 and "0.9" in bad_k1.messages[0]
    bad_rho = check_mission_assumptions(
        dataclasses.replace(TASK_2D, target_radius_m=0.5), VEHICLE_TUBE, clear
    )
    assert not bad_rho.rho_max_fits and "0.5" in bad_rho.messages[0]
    blocked = check_mission_assumptions(TASK_2D, VEHICLE_TUBE, obstacles([[1.3, 1.0]], [0.25]))
    assert not blocked.start_clear and "centre margin" in blocked.messages[0]
    fast = check_mission_assumptions(dataclasses.replace(TASK_2D, t_c_s=6.0), VEHICLE_TUBE, clear)
    assert not fast.speed_feasible and "1.64992" in fast.messages[-1] and "1.4" in fast.messages[-1]
    paper = check_mission_assumptions(dataclasses.replace(TASK_2D, t_c_s=6.0), PAPER_PARAMS_2D,
                                      clear)
    assert paper.speed_feasible
    with pytest.raises(ValueError, match="speed_margin"):
        check_mission_assumptions(TASK_2D, VEHICLE_TUBE, clear, speed_margin=0.0)


def test_four_dimensional_tube_goes_round_an_obstacle() -> None:
    """v_j is defined for any n ≥ 3 (projection on the plane ⊥ m_j), not only for 3D."""
    task = ReachAvoidTask((0.0,) * 4, 1.0, (6.0,) * 4, 1.0, 16.0)
    field = obstacles([[3.0] * 4], [0.6], [[0.0, 0.05, 0.0, -0.05]])
    trace = run(SpatiotemporalTube(task, VEHICLE_TUBE), field, 17.0)
    _assert_safe(trace, VEHICLE_TUBE)
    assert max(s.active_obstacles for s, _ in trace) == 1
    np.testing.assert_allclose(trace[-1][0].centre_m, task.target_m, atol=1e-6)


def test_growing_obstacle_and_vehicle_radius() -> None:
    """Radius rates are extrapolated across sub-steps; vehicle mode inflates everything."""
    task = ReachAvoidTask((0.0, 0.0), 1.0, (10.0, 0.0), 1.0, 16.0)
    params = dataclasses.replace(VEHICLE_TUBE, vehicle_radius_m=0.25)
    field = obstacles([[4.0, 0.3]], [0.2], [[-0.2, 0.0]], rates=[0.1])
    trace = run(SpatiotemporalTube(task, params), field, 16.0)
    _assert_safe(trace, params)
    assert min(s.certificate.centre_margin_m for s, _ in trace) < 1.0


def test_stale_obstacle_report_is_extrapolated_to_the_tick() -> None:
    task = ReachAvoidTask((0.0, 0.0), 1.0, (10.0, 0.0), 1.0, 16.0)
    truth = obstacles([[9.0, 0.2]], [0.4], [[-0.8, 0.0]])
    tube = SpatiotemporalTube(task, VEHICLE_TUBE)
    for k in range(1, 600):
        t = k * DT
        stale = truth.extrapolated(t - 0.1)  # the report is 100 ms old
        s = tube.step(t, stale)
        now = truth.extrapolated(t)
        d = exact_dhat(s.centre_m, now).min()
        assert s.certificate.centre_margin_m == pytest.approx(d - 0.1, abs=1e-9)
        assert s.certificate.ok


def test_obstacle_appearing_inside_the_margin_is_reported_then_escaped() -> None:
    task = ReachAvoidTask((0.0, 0.0), 1.0, (10.0, 0.0), 1.0, 16.0)
    tube = SpatiotemporalTube(task, VEHICLE_TUBE)
    run(tube, ObstacleSet.empty(2), 2.0)
    c = tube.centre_m
    # A static obstacle pops up 0.05 m from the centre: inside the ρ_min margin.
    pop = obstacles([[c[0] + 0.25, c[1] + 0.05]], [0.2], t_s=2.0)
    margins = []
    oks = []
    for k in range(1, 100):
        s = tube.step(2.0 + k * DT, pop)
        assert np.all(np.isfinite(s.centre_m)) and math.isfinite(s.radius_m)
        margins.append(s.certificate.centre_margin_m)
        oks.append(s.certificate.ok)
    assert not oks[0] and margins[0] < 0.0  # reported, not hidden
    assert all(b >= a - 1e-12 for a, b in itertools.pairwise(margins[: oks.index(True)]))
    assert all(oks[oks.index(True):])  # once out, it stays out
