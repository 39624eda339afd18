"""One obstacle parser (sim.obstacles.parse_obstacle_entry) for mission and fake-PX4 files."""

from __future__ import annotations

import numpy as np
import pytest

from stt_offboard.fake_px4.faults import ScenarioError, parse_scenario
from stt_offboard.mission.loader import load_mission_text
from stt_offboard.sim.obstacles import ObstacleSpecError, parse_obstacle_entry

CIRCLE = {"id": 4, "kind": "circle", "radius_m": 0.5, "centre_m": [3.0, 2.0, -2.0],
          "orbit_radius_m": 1.0, "period_s": 8.0, "axis1": [0.0, 0.6, 0.8],
          "axis2": [1.0, 0.0, 0.0]}


def test_fake_and_mission_share_the_parser() -> None:
    scenario = parse_scenario({"obstacles": [CIRCLE]}, "s.yaml")
    oid, spec = parse_obstacle_entry(CIRCLE, dim=3)
    assert scenario.obstacles[0].obstacle_id == oid == 4
    assert scenario.obstacles[0].spec == spec
    # the same entry in an NED mission evaluates the same
    text = ("name: t\nframe: ned\nlegs:\n  - start: {centre_m: [8, 8, -2], radius_m: 1}\n"
            "    target: {centre_m: [12, 12, -2], radius_m: 1}\n    t_c_s: 16\n"
            "obstacles:\n  virtual:\n    - " + str(CIRCLE).replace("'", "") + "\n")
    m = load_mission_text(text)
    from stt_offboard.fake_px4.obstacles import ObstacleScript
    a = ObstacleScript(scenario.obstacles).at(3.0)
    b = m.virtual_obstacles.at(3.0)
    assert np.allclose(a.centres_m, b.centres_m) and list(a.ids) == list(b.ids) == [4]


def test_parser_errors_name_the_key() -> None:
    with pytest.raises(ObstacleSpecError) as exc:
        parse_obstacle_entry({**CIRCLE, "axis1": [1.0, 1.0, 0.0]}, dim=3)
    assert exc.value.key == "" and "orthonormal" in exc.value.detail
    with pytest.raises(ObstacleSpecError) as exc:
        parse_obstacle_entry({**CIRCLE, "period_s": 0}, dim=3)
    assert exc.value.key == "period_s" and "must be > 0, got 0" in exc.value.detail
    with pytest.raises(ObstacleSpecError) as exc:
        parse_obstacle_entry({**CIRCLE, "centre_m": [1.0, 2.0, 3.0]}, dim=2)
    assert exc.value.key == "centre_m" and "expected [x, y]" in exc.value.detail
    # the fake keeps its own message format: FILE: obstacles[i].key: detail
    with pytest.raises(ScenarioError, match=r"^s\.yaml: obstacles\[0\]\.period_s: must be > 0"):
        parse_scenario({"obstacles": [{**CIRCLE, "period_s": -1}]}, "s.yaml")
