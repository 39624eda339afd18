"""The fake's state and obstacle faults (issue 18, A2) in lock-step time: pose_freeze,
pose_nan, obstacle_appear / obstacle_fast / obstacle_burst, and their validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_autopilot import airborne_in_offboard

from stt_offboard.fake_px4.autopilot import FakePx4Config
from stt_offboard.fake_px4.faults import ScenarioError, parse_scenario


def scenario(*faults: dict):
    return parse_scenario({"faults": list(faults)}, "test.yaml")


def lpn_fields(m) -> tuple[float, ...]:
    return (m.x, m.y, m.z, m.vx, m.vy, m.vz)


def test_pose_freeze_repeats_the_latched_pose_with_fresh_stamps(make_harness):
    h = make_harness(FakePx4Config(), scenario({"kind": "pose_freeze", "at_s": 8,
                                                "duration_s": 1}))
    airborne_in_offboard(h)
    h.run(max(0.0, 8.05 - h.t))
    frozen = h.of_type("LOCAL_POSITION_NED", 8.0)
    h.run(0.9)
    during = h.of_type("LOCAL_POSITION_NED", 8.0)
    assert len(during) > 20 and len(during) > len(frozen)
    assert len({lpn_fields(m) for _, m in during}) == 1  # bit-identical values ...
    stamps = [m.time_boot_ms for _, m in during]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)  # ... fresh stamps
    odo = h.of_type("ODOMETRY", 8.0)
    assert len({(m.x, m.y, m.z) for _, m in odo}) == 1
    assert not np.allclose(h.fake.position_ned_m, [during[0][1].x, during[0][1].y,
                                                   during[0][1].z], atol=1e-4)  # truth moved
    h.run(0.3)
    after = h.of_type("LOCAL_POSITION_NED", 9.05)
    assert len({lpn_fields(m) for _, m in after}) == len(after) > 3  # alive again
    assert h.fake.counters["fault_pose_freeze"] == 1


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_pose_nan_fills_the_pose_fields(make_harness, value):
    h = make_harness(FakePx4Config(), scenario({"kind": "pose_nan", "at_s": 3,
                                                "duration_s": 0.5, "value": value}))
    h.run(3.4)
    bad = h.of_type("LOCAL_POSITION_NED", 3.004)
    assert len(bad) >= 10
    want = float(value)
    for _, m in bad:
        for v in lpn_fields(m):
            assert (math.isnan(v) if value == "nan" else v == want)
    h.run(0.3)
    assert all(math.isfinite(v) for v in lpn_fields(h.last("LOCAL_POSITION_NED")))
    assert h.fake.counters["nonfinite_command"] == 0  # the fake's own loops fly on truth


def test_obstacle_appear_is_ahead_of_the_vehicle(make_harness):
    h = make_harness(FakePx4Config(), scenario(
        {"kind": "obstacle_appear", "at_s": 8, "ahead_m": 1.5, "radius_m": 0.4}))
    airborne_in_offboard(h)
    assert h.of_type("STT_OBSTACLE") == []
    h.run(max(0.0, 8.0 - h.t))
    h.run(0.004)
    pos, vel = h.fake.position_ned_m.copy(), h.fake.velocity_ned_mps.copy()
    h.run(0.3)
    obs = h.of_type("STT_OBSTACLE")
    assert obs and {m.obstacle_id for _, m in obs} == {60000}
    m = obs[-1][1]
    heading = vel / np.linalg.norm(vel)  # climbing: the ball is 1.5 m above (NED −z)
    np.testing.assert_allclose([m.x, m.y, m.z], pos + 1.5 * heading, atol=0.05)
    assert m.radius == pytest.approx(0.4) and (m.vx, m.vy, m.vz) == (0.0, 0.0, 0.0)
    assert h.fake.truth_min_clearance_m < 1.5


def test_obstacle_fast_flies_at_the_vehicle_and_contact_is_recorded(make_harness):
    h = make_harness(FakePx4Config(), scenario(
        {"kind": "obstacle_fast", "at_s": 8, "speed_mps": 5.0, "distance_m": 3.0}))
    airborne_in_offboard(h)
    h.stream(20.0, 3135, 1, (0, 0, 0), (0, 0, 0), (0.0, 0.0, 0.0))
    h.run(max(0.0, 8.1 - h.t))
    m = h.last("STT_OBSTACLE")
    assert math.hypot(m.vx, m.vy) == pytest.approx(5.0, abs=1e-4) and m.vz == 0.0
    h.run(1.0)
    assert h.fake.truth_collision_t_s is not None  # a straight-flying quad is hit ...
    assert 8.4 <= h.fake.truth_collision_t_s - h.fake.boot_s <= 8.7  # ... after ~0.6 s
    assert h.fake.truth_min_clearance_m < 0.0


def test_obstacle_burst_streams_all_in_slices_then_vanishes(make_harness):
    h = make_harness(FakePx4Config(), scenario(
        {"kind": "obstacle_burst", "at_s": 3, "duration_s": 1, "count": 1000, "seed": 4,
         "box_min_m": [-5, -5, -4], "box_max_m": [5, 5, -1]}))
    h.run(3.6)
    obs = h.of_type("STT_OBSTACLE", 3.0)
    ids = {m.obstacle_id for _, m in obs}
    assert ids == set(range(61000, 62000))
    per_step: dict[float, int] = {}
    for t, _ in obs:
        per_step[t] = per_step.get(t, 0) + 1
    assert max(per_step.values()) <= h.fake.cfg.obstacle_burst_max
    assert all(-5 <= m.x <= 5 and -4 <= m.z <= -1 for _, m in obs)
    h.run(0.6)
    start = h.t
    h.run(0.3)
    assert h.of_type("STT_OBSTACLE", start) == [] and len(h.fake.obstacles) == 0


@pytest.mark.parametrize(("raw", "needle"), [
    ({"kind": "pose_nan", "at_s": 1, "value": "zero"}, "faults[0].value: expected one of"),
    ({"kind": "obstacle_appear", "at_s": 1, "radius_m": 0}, "faults[0].radius_m: must be > 0"),
    ({"kind": "obstacle_fast", "at_s": 1, "speed_mps": -2}, "faults[0].speed_mps: must be > 0"),
    ({"kind": "obstacle_burst", "at_s": 1, "box_min_m": [0, 0, 0]},
     "faults[0].box_max_m: required"),
    ({"kind": "obstacle_burst", "at_s": 1, "count": 2.5, "box_min_m": [0, 0, 0],
      "box_max_m": [1, 1, 1]}, "faults[0].count: must be an integer"),
    ({"kind": "obstacle_burst", "at_s": 1, "box_min_m": [0, 0, 0], "box_max_m": [1, 0, 1]},
     "faults[0].box_max_m: must exceed box_min_m"),
    ({"kind": "obstacle_appear", "at_s": 1, "obstacle_id": 70000},
     "faults[0].obstacle_id: must be an integer in [0, 65535]"),
])
def test_validation_names_file_key_value(raw, needle):
    with pytest.raises(ScenarioError) as exc:
        parse_scenario({"faults": [raw]}, "scn.yaml")
    assert str(exc.value).startswith("scn.yaml: ") and needle in str(exc.value)


def test_pose_nan_value_from_yaml_float():
    (f,) = parse_scenario({"faults": [{"kind": "pose_nan", "at_s": 1, "value": float("inf")}]},
                          "s.yaml").faults
    assert f.args["value"] == "inf"
