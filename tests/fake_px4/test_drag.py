"""Linear drag, hover-thrust error and filler traffic of the fake PX4 (PX4 SITL SIH has both)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stt_offboard.fake_px4.autopilot import GRAVITY_MPS2, FakePx4Config
from stt_offboard.link import px4_modes as pm
from stt_offboard.sim.vehicle import PointMassQuad, QuadModelParams

ACCEPTED = 0


def lagged_drag_velocity(t_s: float, a_mps2: float, k_per_s: float, tau_s: float) -> float:
    """v(t) of v̇ = a_lag − k·v, ȧ_lag = (a − a_lag)/τ from rest (a_lag(0) = v(0) = 0).

    v = a·[(1 − e^{−kt})/k + τ/(1 − kτ)·(e^{−t/τ} − e^{−kt})] (for kτ ≠ 1).
    """
    c = tau_s / (1.0 - k_per_s * tau_s)
    return a_mps2 * ((1.0 - math.exp(-k_per_s * t_s)) / k_per_s
                     + c * (math.exp(-t_s / tau_s) - math.exp(-k_per_s * t_s)))


def test_expected_value_is_the_lag_corrected_one() -> None:
    v = lagged_drag_velocity(1.0, 1.0, 1.0, 0.05)
    assert v == pytest.approx(0.6127, abs=1e-4)  # (1 − e⁻¹) = 0.632 less the 50 ms lag
    assert v < 1.0 - math.exp(-1.0)


def test_model_drag_one_second_step_matches_the_lagged_solution() -> None:
    q = PointMassQuad(QuadModelParams(dim=3, lag_s=0.05, drag_per_s=1.0))
    q.reset((0.0, 0.0, -5.0))
    for _ in range(50):
        q.step(np.array([1.0, 0.0, 0.0]), 0.02)
    assert q.velocity_mps[0] == pytest.approx(lagged_drag_velocity(1.0, 1.0, 1.0, 0.05), rel=0.01)
    assert q.velocity_mps[1] == 0.0 and q.velocity_mps[2] == 0.0


@pytest.mark.parametrize("k_per_s", [0.5, 1.0, 2.0])
def test_model_terminal_speed_is_accel_over_drag(k_per_s: float) -> None:
    q = PointMassQuad(QuadModelParams(dim=3, lag_s=0.05, drag_per_s=k_per_s))
    q.reset((0.0, 0.0, -5.0))
    for _ in range(int(12.0 / k_per_s / 0.02)):
        q.step(np.array([0.0, 1.5, 0.0]), 0.02)
    assert q.velocity_mps[1] == pytest.approx(1.5 / k_per_s, rel=1e-3)


def test_defaults_are_sih_and_idealised_is_the_old_vehicle(make_harness) -> None:
    fake = make_harness(FakePx4Config()).fake  # PX4 SITL's SIH quadrotor
    assert fake.vehicle.params.drag_per_s == 1.0  # SIH_KDV / SIH_MASS
    assert fake.vehicle.params.bias_mps2[2] == pytest.approx(-0.025 * GRAVITY_MPS2)  # climbs
    old = make_harness(FakePx4Config.idealised()).fake
    assert old.vehicle.params.drag_per_s == 0.0
    assert old.vehicle.params.bias_mps2 == (0.0, 0.0, 0.25)
    assert old.cfg.tilt_lag_s == 0.0 and not old.cfg.takeoff_ramp
    assert FakePx4Config.idealised(drag_per_s=0.5).drag_per_s == 0.5  # overrides win


def test_config_reaches_the_vehicle(make_harness) -> None:
    fake = make_harness(FakePx4Config(drag_per_s=1.0, hover_bias_mps2=0.25,
                                      hover_thrust_error=0.1)).fake
    assert fake.vehicle.params.drag_per_s == 1.0
    bz = fake.vehicle.params.bias_mps2[2]
    assert bz == pytest.approx(0.25 - 0.1 * GRAVITY_MPS2)  # + is down (NED): net up-bias


@pytest.mark.parametrize(
    "bad", [dict(drag_per_s=-1.0), dict(drag_per_s=math.nan), dict(hover_thrust_error=1.5),
            dict(traffic_msgs_per_s=-5.0)])
def test_bad_config_is_refused(bad) -> None:
    with pytest.raises(ValueError, match=next(iter(bad))):
        FakePx4Config(**bad)


def airborne(h, up_mps2: float = 2.0) -> None:
    """Boot, stream an up acceleration, arm in OFFBOARD, climb for 2 s."""
    h.boot_until_ready()
    h.stream(50.0, 3135, 1, (0, 0, 0), (0, 0, 0), (0.0, 0.0, -up_mps2))
    h.run(1.0)
    assert h.set_mode(pm.OFFBOARD) == [ACCEPTED, ACCEPTED]
    assert h.arm() == ACCEPTED
    h.run(2.0)
    assert -h.fake.position_ned_m[2] > 1.0


def test_offboard_accel_north_with_drag_matches_the_model(make_harness) -> None:
    """+1 m/s² north for 1 s from rest through the whole fake (setpoint parsing, 250 Hz steps)."""
    h = make_harness(FakePx4Config(drag_per_s=1.0, hover_bias_mps2=0.0, hover_thrust_error=0.0,
                                   tilt_lag_s=0.0))  # the vehicle model alone
    airborne(h)
    assert h.fake.velocity_ned_mps[0] == 0.0
    h.stream(50.0, 3135, 1, (0, 0, 0), (0, 0, 0), (1.0, 0.0, 0.0))
    h.run(0.02)  # the first setpoint of the new stream is taken at this step
    t0 = h.t
    h.run(1.0)
    lag_s = h.fake.vehicle.params.lag_s
    expected = lagged_drag_velocity(h.t - t0, 1.0, 1.0, lag_s)
    assert h.fake.velocity_ned_mps[0] == pytest.approx(expected, rel=0.03)
    # and the vertical climb of the first 2 s is being damped toward a/k = 2 m/s
    assert -h.fake.velocity_ned_mps[2] < 2.0


@pytest.mark.parametrize("error, climbs", [(0.1, True), (-0.1, False)])
def test_hover_thrust_error_sign(make_harness, error: float, climbs: bool) -> None:
    """Estimate too high (+): a = 0 climbs at error·g (SITL: +0.77 m in 3 s); too low sinks."""
    h = make_harness(FakePx4Config(hover_bias_mps2=0.0, hover_thrust_error=error,
                                   drag_per_s=0.0))
    airborne(h, up_mps2=2.0)
    h.stream(20.0, 0b1101_1100_0111, 1, (0, 0, 0), (0.0, 0.0, 0.0))  # stop: v = 0 (PX4's PI)
    h.run(8.0)
    vz0 = h.fake.velocity_ned_mps[2]
    assert abs(vz0) < 0.1
    h.stream(50.0, 3135)  # a = 0
    z0 = h.fake.position_ned_m[2]
    h.run(1.0)
    dz = h.fake.position_ned_m[2] - z0 - vz0 * 1.0  # NED: negative = up; less the drift
    assert (dz < 0.0) == climbs
    assert abs(dz) == pytest.approx(0.5 * abs(error) * GRAVITY_MPS2, rel=0.15)


def test_traffic_rate_and_source(make_harness) -> None:
    h = make_harness(FakePx4Config(traffic_msgs_per_s=5000.0))
    plain = make_harness(FakePx4Config())
    h.run(1.0)
    plain.run(1.0)
    filler = h.of_type("NAMED_VALUE_FLOAT")
    assert abs(len(filler) - 5000) <= 1
    assert {m.get_srcSystem() for _, m in filler} == {1}
    # everything else is as without the filler
    for mtype in ("HEARTBEAT", "ATTITUDE", "SYS_STATUS"):
        assert len(h.of_type(mtype)) == len(plain.of_type(mtype)) > 0
    # spread over the second, not one burst: at least 15 per 4 ms step on average per 0.1 s
    times = np.array([t for t, _ in filler])
    counts, _ = np.histogram(times, bins=10, range=(0.0, 1.0))
    assert counts.min() >= 450
