"""The target approach (deviation C8, core/target_approach.py).

What must hold: before the window the funnel gets the tube's own sample; inside it the sub-ball
Γ' = B(σ + δ, ρ − ‖δ‖) lies in Γ, δ points at η, is at most the fraction of ρ and the distance
to η, moves no faster than its rate limit and grows only while the vehicle stays within the
vehicle fraction of Γ'; the feedforward carries δ's rate; end to end the vehicle is in T at
t_c in a scene where it trails its tube outside T without it; bad parameters name the field.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from stt_offboard.core.target_approach import (
    TargetApproach,
    TargetApproachParams,
    validate_target_approach,
)
from stt_offboard.core.types import ReachAvoidTask, TubeCertificate, TubeSample
from stt_offboard.sim.runner import simulate
from stt_offboard.sim.scenarios import random_scenario
from stt_offboard.sim.stt_method import SttMethod, stt_for

TASK = ReachAvoidTask(start_m=(1.0, 1.0), start_radius_m=1.0, target_m=(8.0, 8.0),
                      target_radius_m=1.0, t_c_s=18.0)
PARAMS = TargetApproachParams()
CERT = TubeCertificate(tube_clear=True, radius_positive=True, centre_margin_ok=True,
                       clearance_m=0.5, centre_margin_m=0.5, substeps=1,
                       substep_budget_exhausted=False, speed_limited=False)


def _sample(t_s: float, centre: tuple[float, float], radius_m: float,
            velocity: tuple[float, float] = (0.0, 0.0)) -> TubeSample:
    return TubeSample(t_s=t_s, centre_m=np.array(centre), centre_velocity_mps=np.array(velocity),
                      radius_m=radius_m, radius_rate_mps=0.0, phase="reach",
                      active_obstacles=0, certificate=CERT)


def test_before_the_window_the_tube_itself_is_tracked() -> None:
    a = TargetApproach(PARAMS, TASK)
    for k in range(int((TASK.t_c_s - PARAMS.window_s) / 0.02)):
        s = _sample(k * 0.02, (6.0, 6.0), 0.9)
        assert a.apply(k * 0.02, np.array([6.2, 6.1]), s) is s
    assert a.shift_m == 0.0


def test_sub_ball_inside_the_tube_toward_eta_within_its_bounds() -> None:
    """A random walk of σ, ρ and the vehicle through the window and past t_c: at every tick
    Γ' ⊆ Γ, δ ∥ η − σ where it is allowed to grow, ‖δ‖ ≤ α ρ, ‖Δδ‖ ≤ rate · dt."""
    rng = np.random.default_rng(7)
    a = TargetApproach(PARAMS, TASK)
    dt = 0.02
    centre = np.array([6.8, 7.0])
    prev_shift = np.zeros(2)
    grew = 0
    for k in range(int(15.0 / dt), int(21.0 / dt)):
        t = k * dt
        centre = centre + rng.normal(0.0, 0.02, 2)
        rho = float(np.clip(0.6 + 0.3 * math.sin(t), 0.05, 0.9))
        x = centre + rng.normal(0.0, 0.1, 2)
        s = _sample(t, tuple(centre), rho)
        out = a.apply(t, x, s)
        shift = out.centre_m - centre
        m = float(np.linalg.norm(shift))
        assert m == pytest.approx(a.shift_m, abs=1e-12)
        assert m + out.radius_m <= rho + 1e-12  # Γ' ⊆ Γ
        assert m <= PARAMS.max_shift_fraction * rho + 1e-12
        assert np.linalg.norm(shift - prev_shift) <= PARAMS.shift_rate_mps * dt + 1e-12
        np.testing.assert_allclose(out.centre_velocity_mps, (shift - prev_shift) / dt, atol=1e-9)
        if t < TASK.t_c_s - PARAMS.window_s:
            assert m == 0.0
        if m > float(np.linalg.norm(prev_shift)) + 1e-9:
            grew += 1
            # it grew: the vehicle is within γ of Γ' (checked against the wanted shift's bound)
            to_eta = np.asarray(TASK.target_m) - centre
            assert float(np.dot(shift, to_eta)) > 0.0
        prev_shift = shift
    assert grew > 10


def test_vehicle_bound_and_cap() -> None:
    """A vehicle held at σ bounds the shift at γρ/(1 + γ) (‖δ‖ ≤ γ(ρ − ‖δ‖)); a vehicle that
    follows Γ' lets it reach the cap α ρ."""
    centre, rho = (7.0, 7.0), 0.8
    a = TargetApproach(PARAMS, TASK)
    for k in range(int(16.0 / 0.02), int(18.0 / 0.02) + 1):
        a.apply(k * 0.02, np.array(centre), _sample(k * 0.02, centre, rho))
    g = PARAMS.vehicle_fraction
    assert a.shift_m == pytest.approx(g * rho / (1.0 + g), abs=1e-9)
    a = TargetApproach(PARAMS, TASK)
    x = np.array(centre)
    out = None
    for k in range(int(16.0 / 0.02), int(18.0 / 0.02) + 1):
        t = k * 0.02
        out = a.apply(t, x, _sample(t, centre, rho))
        x = out.centre_m.copy()
    assert out is not None
    expected = PARAMS.max_shift_fraction * rho
    assert a.shift_m == pytest.approx(expected, abs=1e-9)
    u = (np.asarray(TASK.target_m) - np.asarray(centre)) / math.sqrt(2.0)
    np.testing.assert_allclose(out.centre_m, np.asarray(centre) + expected * u, atol=1e-9)
    assert out.radius_m == pytest.approx(rho - expected)


def test_no_growth_while_the_vehicle_is_outside_the_allowed_part() -> None:
    """The vehicle on the far side of Γ from η: shifting toward η would leave it outside Γ'."""
    a = TargetApproach(PARAMS, TASK)
    centre, rho = (7.0, 7.0), 0.8
    x = np.array([7.0 - 0.7 / math.sqrt(2), 7.0 - 0.7 / math.sqrt(2)])  # 0.7 m from σ, away from η
    for k in range(int(16.0 / 0.02), int(18.5 / 0.02)):
        t = k * 0.02
        s = _sample(t, centre, rho)
        assert a.apply(t, x, s) is s
    assert a.shift_m == 0.0


def test_shift_stops_at_eta_and_shrinks_with_the_tube() -> None:
    a = TargetApproach(PARAMS, TASK)
    # σ 0.1 m from η: δ no longer than that
    for k in range(int(16.0 / 0.02), int(18.0 / 0.02)):
        t = k * 0.02
        a.apply(t, np.array([7.9, 8.0]), _sample(t, (7.9, 8.0), 0.9))
    assert a.shift_m == pytest.approx(0.1, abs=1e-9)
    # the radius collapses in one tick: δ is cut to α ρ at once (Γ' ⊆ Γ before the rate limit)
    out = a.apply(18.0, np.array([7.9, 8.0]), _sample(18.0, (7.9, 8.0), 0.1))
    assert a.shift_m == pytest.approx(0.05, abs=1e-12)
    assert out.radius_m == pytest.approx(0.05, abs=1e-12)
    # a non-positive radius: no shift at all, the tube itself
    s = _sample(18.02, (7.9, 8.0), -0.01)
    assert a.apply(18.02, np.array([7.9, 8.0]), s) is s
    assert a.shift_m == 0.0


def test_a_non_finite_position_does_not_grow_or_poison_the_shift() -> None:
    a = TargetApproach(PARAMS, TASK)
    centre, rho = (7.0, 7.0), 0.8
    for k in range(int(16.0 / 0.02), int(17.5 / 0.02)):
        a.apply(k * 0.02, np.array(centre), _sample(k * 0.02, centre, rho))
    before = a.shift_m
    assert before > 0.0
    out = a.apply(17.5, np.array([math.nan, 7.0]), _sample(17.5, centre, rho))
    assert math.isfinite(a.shift_m) and a.shift_m <= before
    assert np.all(np.isfinite(out.centre_m)) and math.isfinite(out.radius_m)
    a.apply(17.52, np.array(centre), _sample(17.52, centre, rho))
    assert math.isfinite(a.shift_m)


@pytest.mark.parametrize(("field", "value"), [
    ("window_s", 0.0), ("window_s", -1.0), ("window_s", math.nan), ("ramp_s", -0.1),
    ("ramp_s", math.inf), ("max_shift_fraction", 0.0), ("max_shift_fraction", 1.0),
    ("vehicle_fraction", 1.0), ("vehicle_fraction", 0.0), ("shift_rate_mps", 0.0),
    ("shift_rate_mps", math.nan),
])
def test_bad_parameters_name_the_field(field: str, value: float) -> None:
    bad = replace(PARAMS, **{field: value})
    with pytest.raises(ValueError, match=f"TargetApproachParams.{field}"):
        validate_target_approach(bad)
    with pytest.raises(ValueError, match=field):
        TargetApproach(bad, TASK)


def test_end_to_end_the_vehicle_is_in_the_target_at_t_c() -> None:
    """Table-2 tuning scene 1561 (2D quad, 39 obstacles, nominal): the tube's centre is held
    1.07 m from η at t_c by the crowd round the target and the quad trails it outside T; with
    the sub-ball nearest η it is inside T at t_c. The tube itself is the same in both runs.
    (The look-ahead without wall twins, T17, as when C8 was chosen: with them this tube
    reaches η in time by itself.)"""
    sc = random_scenario(seed=1561, dim=2, n_obstacles=39, max_speed_mps=1.0)
    assert sc.target_approach is not None and sc.lookahead is not None
    sc = replace(sc, lookahead=replace(sc.lookahead, wall_images=False))
    cfg = replace(sc.sim_config, disturbed=False, accel_bias_mps2=None,
                  position_noise_std_m=0.0, velocity_noise_std_mps=0.0)
    plain = SttMethod(sc.tube_params, sc.funnel_params, sc.limits, lookahead=sc.lookahead,
                      guard=sc.guard)
    r0 = simulate(sc, plain, cfg)
    r1 = simulate(sc, stt_for(sc), cfg)
    assert not r0.collided and not r1.collided
    assert not r0.reached_on_time and r1.reached_on_time
    assert not np.any(r0.traces["target_shift_m"])
    window = r1.traces["t_s"] >= sc.task.t_c_s - sc.target_approach.window_s
    assert np.all(r1.traces["target_shift_m"][~window] == 0.0)
    assert np.max(r1.traces["target_shift_m"][window]) > 0.1
    # the tube is the same tick for tick (the approach changes only what the funnel tracks)
    np.testing.assert_array_equal(r0.traces["centre_m"], r1.traces["centre_m"])
    np.testing.assert_array_equal(r0.traces["radius_m"], r1.traces["radius_m"])
