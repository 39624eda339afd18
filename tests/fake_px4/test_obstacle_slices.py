"""A large obstacle set is published in slices spread over the period, each ball once per period."""

from __future__ import annotations

import collections

import pytest

from stt_offboard.fake_px4.autopilot import FakePx4, FakePx4Config
from stt_offboard.fake_px4.faults import parse_scenario


def _scenario(n: int, rate_hz: float = 10.0) -> object:
    obstacles = [{"id": i, "kind": "constant_velocity", "radius_m": 0.2,
                  "start_m": [float(i % 30), float(i // 30), -2.0], "velocity_mps": [0, 0, 0]}
                 for i in range(n)]
    return parse_scenario({"obstacles": obstacles, "obstacle_rate_hz": rate_hz})


@pytest.mark.parametrize(("n", "burst", "max_per_step"), [(5, 50, 5), (1000, 50, 50),
                                                           (120, 50, 40)])
def test_each_ball_once_per_period_and_no_step_over_the_burst(n: int, burst: int,
                                                              max_per_step: int) -> None:
    fake = FakePx4(FakePx4Config(obstacle_burst_max=burst), _scenario(n))  # type: ignore[arg-type]
    per_step: list[int] = []
    seen: collections.Counter[int] = collections.Counter()
    t = 0.0
    for _ in range(int(2.0 / 0.004)):  # 2 s at the server's 250 Hz
        t = round(t + 0.004, 9)
        ids = [int(m.obstacle_id) for m in fake.step(t) if m.get_type() == "STT_OBSTACLE"]
        per_step.append(len(ids))
        seen.update(ids)
    assert max(per_step) == max_per_step
    assert set(seen) == set(range(n))
    # 10 Hz for 2 s: 20 (or 21, the boundary) reports of every ball, no ball twice as often
    assert min(seen.values()) >= 19 and max(seen.values()) <= 21


def test_bad_burst_is_refused() -> None:
    with pytest.raises(ValueError, match="obstacle_burst_max"):
        FakePx4Config(obstacle_burst_max=0)
