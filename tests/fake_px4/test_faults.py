"""Every fault kind, in lock-step time, plus scenario validation and scripted obstacles."""

from __future__ import annotations

import numpy as np
import pytest
from test_autopilot import ACCEPTED, TEMP_REJECTED, airborne_in_offboard

from stt_offboard.fake_px4.autopilot import FakePx4Config
from stt_offboard.fake_px4.faults import (
    FaultSchedule,
    ScenarioError,
    load_scenario,
    parse_fault,
    parse_scenario,
)
from stt_offboard.link import px4_modes as pm


def scenario(*faults: dict, **extra):
    return parse_scenario({"faults": list(faults), **extra}, "test.yaml")


def test_link_effects_schedule():
    s = FaultSchedule([
        parse_fault("t", "f0", {"kind": "packet_loss", "at_s": 1, "duration_s": 2, "percent": 50,
                                "direction": "in"}),
        parse_fault("t", "f1", {"kind": "latency", "at_s": 2, "ms": 80}),
        parse_fault("t", "f2", {"kind": "link_cut", "at_s": 5, "duration_s": 1}),
    ])
    assert s.link_effects(0.5).loss_in == 0.0
    e = s.link_effects(2.5)
    assert (e.loss_in, e.loss_out, e.latency_in_s, e.latency_out_s) == (0.5, 0.0, 0.08, 0.08)
    assert s.link_effects(3.0).loss_in == 0.0  # window [1, 3)
    assert s.link_effects(5.5).cut and not s.link_effects(6.0).cut


def test_pose_stream_stop_and_estimator_invalid(make_harness):
    h = make_harness(FakePx4Config(), scenario(
        {"kind": "pose_stream_stop", "at_s": 3, "duration_s": 1},
        {"kind": "estimator_invalid", "at_s": 5, "duration_s": 1}))
    h.run(3.0)
    assert h.last("LOCAL_POSITION_NED") is not None
    h.run(0.5)
    start = h.t
    h.run(0.4)
    assert h.of_type("LOCAL_POSITION_NED", start) == [] and h.of_type("ODOMETRY", start) == []
    assert h.last("ESTIMATOR_STATUS").flags & 8  # estimator itself still fine
    h.run(1.0)
    assert h.of_type("LOCAL_POSITION_NED", h.t - 0.3)
    h.run(max(0.0, 5.1 - h.t))
    start = h.t
    h.run(0.4)
    assert not h.fake.position_valid and h.of_type("LOCAL_POSITION_NED", start) == []
    assert h.arm() == TEMP_REJECTED
    h.run(max(0.0, 6.2 - h.t))
    assert h.fake.position_valid and h.arm() == ACCEPTED


def test_position_jump_increments_reset_counter(make_harness):
    h = make_harness(FakePx4Config(), scenario(
        {"kind": "position_jump", "at_s": 3, "offset_m": [1.0, -2.0, 0.0]}))
    h.run(2.9)
    odo0 = h.last("ODOMETRY")
    h.run(0.3)
    odo1 = h.last("ODOMETRY")
    assert odo1.reset_counter == (odo0.reset_counter + 1) % 256
    assert odo1.x - odo0.x == pytest.approx(1.0, abs=1e-3)
    assert odo1.y - odo0.y == pytest.approx(-2.0, abs=1e-3)
    np.testing.assert_allclose(h.fake.position_ned_m[:2], [0.0, 0.0], atol=1e-6)  # truth


def test_battery_low(make_harness):
    h = make_harness(FakePx4Config(params={"COM_LOW_BAT_ACT": 2}), scenario(
        {"kind": "battery_low", "at_s": 8, "remaining_percent": 10}))
    airborne_in_offboard(h)
    h.run(max(0.0, 8.2 - h.t))
    assert h.last("SYS_STATUS").battery_remaining == 10
    h.run(1.1)
    assert h.fake.nav_mode == pm.AUTO_LAND  # COM_LOW_BAT_ACT = 2: land
    assert any("Low battery" in s for s in h.fake.statustexts)


def test_pilot_mode_change_takes_over(make_harness):
    h = make_harness(FakePx4Config(), scenario({"kind": "pilot_mode_change", "at_s": 8}))
    airborne_in_offboard(h)
    h.run(max(0.0, 8.1 - h.t))
    assert h.fake.user_mode == pm.POSCTL and h.fake.nav_mode == pm.POSCTL
    h.run(0.3)
    assert h.last("SYS_STATUS").onboard_control_sensors_health & 0x10000  # RC receiver
    h.run(4.0)
    z = h.fake.position_ned_m[2]
    h.run(2.0)
    assert abs(h.fake.position_ned_m[2] - z) < 0.2  # RC present: Position mode holds
    assert h.fake.nav_mode == pm.POSCTL  # setpoints keep flowing, no re-entry: pilot owns it


def test_arming_and_offboard_denied(make_harness):
    h = make_harness(FakePx4Config(), scenario(
        {"kind": "arming_denied", "at_s": 0, "duration_s": 4},
        {"kind": "offboard_denied", "at_s": 0, "duration_s": 6}))
    h.boot_until_ready()
    h.stream(10.0, 3135)
    h.run(1.0)
    assert h.arm() == TEMP_REJECTED
    assert h.set_mode(pm.OFFBOARD) == [ACCEPTED, TEMP_REJECTED]
    h.run(max(0.0, 4.1 - h.t))
    assert h.arm() == ACCEPTED
    assert h.set_mode(pm.OFFBOARD) == [ACCEPTED, TEMP_REJECTED]
    h.run(max(0.0, 6.1 - h.t))
    assert h.set_mode(pm.OFFBOARD) == [ACCEPTED, ACCEPTED]


def test_obstacles_published_as_stt_obstacle(make_harness):
    sc = parse_scenario({"obstacle_rate_hz": 20, "obstacles": [
        {"id": 1, "kind": "constant_velocity", "radius_m": 0.3, "start_m": [4, 0, -2],
         "velocity_mps": [-0.5, 0, 0]},
        {"id": 2, "kind": "bounce", "radius_m": 0.4, "start_m": [0.5, 0, -2],
         "velocity_mps": [1.0, 0, 0], "box_min_m": [0, -1, -3], "box_max_m": [1, 1, -1]},
        {"id": 3, "kind": "circle", "radius_m": 0.2, "centre_m": [0, 0, -2],
         "orbit_radius_m": 1.0, "period_s": 4.0, "radius_amplitude_m": 0.1,
         "radius_rate_rad_s": 2.0}]}, "obs.yaml")
    h = make_harness(FakePx4Config(), sc)
    h.run(2.0)
    obs = h.of_type("STT_OBSTACLE")
    assert len(obs) / 3 / 2.0 == pytest.approx(20.0, abs=1.5)
    first = {m.obstacle_id: m.action for _, m in reversed(obs)}
    assert first == {1: 0, 2: 0, 3: 0}  # ADD first, UPDATE afterwards
    o1 = [m for _, m in obs if m.obstacle_id == 1][-1]
    assert o1.frame == 1 and o1.x == pytest.approx(4.0 - 0.5 * o1.time_usec * 1e-6, abs=1e-3)
    for _, m in obs:
        if m.obstacle_id == 2:
            assert 0.0 <= m.x <= 1.0  # bounces inside its box
        if m.obstacle_id == 3:
            assert np.hypot(m.x, m.y) == pytest.approx(1.0, abs=1e-4)
            assert m.radius == pytest.approx(0.2 + 0.1 * np.sin(2.0 * m.time_usec * 1e-6),
                                             abs=1e-5)


@pytest.mark.parametrize(("raw", "needle"), [
    ({"faults": [{"kind": "nope", "at_s": 1}]}, "faults[0].kind: unknown fault kind 'nope'"),
    ({"faults": [{"kind": "latency", "at_s": 1}]}, "faults[0].ms: required"),
    ({"faults": [{"kind": "packet_loss", "at_s": 1, "percent": 120}]}, "faults[0].percent"),
    ({"faults": [{"kind": "link_cut", "at_s": -1}]}, "faults[0].at_s: must be ≥ 0, got -1"),
    ({"faults": [{"kind": "link_cut", "at_s": 1, "bogus": 2}]}, "faults[0].bogus: unknown key"),
    ({"faults": [{"kind": "position_jump", "at_s": 1, "offset_m": [1, 2]}]},
     "faults[0].offset_m: expected [x, y, z]"),
    ({"obstacles": [{"id": 1, "kind": "circle", "radius_m": -1, "centre_m": [0, 0, 0],
                     "orbit_radius_m": 1, "period_s": 2}]}, "obstacles[0].radius_m: must be > 0"),
    ({"obstacles": [{"id": 1, "kind": "bounce", "radius_m": 1, "start_m": [5, 0, 0],
                     "velocity_mps": [1, 0, 0], "box_min_m": [0, 0, 0], "box_max_m": [1, 1, 1]}]},
     "obstacles[0]: bouncing obstacle 0: start"),
    ({"params": {"COM_OF_LOSS_T": "x"}}, "params.COM_OF_LOSS_T: expected a number, got 'x'"),
    ({"fault": []}, "fault: unknown key"),
])
def test_scenario_validation_names_file_key_value(raw, needle):
    with pytest.raises(ScenarioError) as exc:
        parse_scenario(raw, "scn.yaml")
    assert str(exc.value).startswith("scn.yaml: ") and needle in str(exc.value)


def test_load_scenario_file(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("seed: 3\nparams: {COM_OBL_RC_ACT: 5}\nfaults:\n"
                 "  - {at_s: 2, duration_s: 1, kind: link_cut}\n")
    sc = load_scenario(p)
    assert sc.seed == 3 and sc.params == {"COM_OBL_RC_ACT": 5.0} and sc.faults[0].kind == "link_cut"
    p.write_text("faults: [{at_s: 2, kind: warp}]\n")
    with pytest.raises(ScenarioError, match=str(p).replace(".", r"\.")):
        load_scenario(p)
