"""Every example file under missions/ must load, and each fake-PX4 scenario must run.

Examples that rot are worse than none: a user copies them.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from stt_offboard.fake_px4.autopilot import FakePx4, FakePx4Config
from stt_offboard.fake_px4.faults import load_scenario

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
FAKE_SCENARIOS = sorted((MISSIONS / "fake_px4").glob("*.yaml"))


def test_there_are_examples() -> None:
    assert FAKE_SCENARIOS, f"no fake-PX4 scenarios under {MISSIONS}"


@pytest.mark.parametrize("path", FAKE_SCENARIOS, ids=lambda p: p.name)
def test_fake_px4_scenario_loads_and_runs(path: Path) -> None:
    scenario = load_scenario(path)
    assert scenario.obstacles or scenario.faults, f"{path.name} scripts nothing"
    fake = FakePx4(FakePx4Config(), scenario)
    published: set[int] = set()
    t_s = 0.0
    for _ in range(500):  # 2 s at the server's 250 Hz
        t_s = round(t_s + 0.004, 9)
        for msg in fake.step(t_s):
            if msg.get_type() == "STT_OBSTACLE":
                published.add(int(msg.obstacle_id))
    assert published == {o.obstacle_id for o in scenario.obstacles}
