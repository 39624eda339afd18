"""The collision guard's (C7) order-1 rule pinned at its cap, on the guard and its numpy oracle
(tests/core/_guard_reference.py): the commanded
closing speed toward a constraint is capped at exactly max(g, 0) / contact_time_s. A slack of
a few cm/s in the trigger (``excess > 0.05``) went through the rest of the suite."""

from __future__ import annotations

import numpy as np
import pytest
from _guard_reference import ReferenceGuard  # test-only numpy oracle

from stt_offboard.core.guard import CollisionGuard
from stt_offboard.core.types import GuardParams, ObstacleSet
from stt_offboard.sim.scenarios import ROBOT_LIMITS

IMPLS = {"guard": CollisionGuard, "oracle": ReferenceGuard}
PARAMS = GuardParams()
# obstacle 0.62 m ahead (+x), radius 0.5: gap = 0.62 − 0.5 − margin 0.05 = 0.07 m
OBS = ObstacleSet(0.0, np.array([1], dtype=np.int64), np.array([[0.62, 0.0]]),
                  np.zeros((1, 2)), np.array([0.5]), np.zeros(1))
X, V = np.zeros(2), np.zeros(2)


@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize("over_mps", [0.001, 0.02, 0.1])
def test_order1_caps_the_closing_speed_exactly(impl: str, over_mps: float) -> None:
    g = IMPLS[impl](PARAMS, ROBOT_LIMITS, 2, 1)
    gap = 0.62 - 0.5 - PARAMS.margin_m
    allowed = gap / PARAMS.contact_time_s
    assert allowed + over_mps < ROBOT_LIMITS.speed_max_xy_mps  # no speed clip in play
    out = g.filter(np.array([allowed + over_mps, 0.3]), X, V, OBS)
    assert out.min_gap_m == pytest.approx(gap, abs=1e-12)
    assert out.active_constraints == 1
    assert out.command[0] == pytest.approx(allowed, abs=1e-12)  # capped, not more
    assert out.command[1] == pytest.approx(0.3, abs=1e-12)  # the tangential part is kept


@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize("under_mps", [0.001, 0.1])
def test_order1_passes_commands_under_the_cap(impl: str, under_mps: float) -> None:
    g = IMPLS[impl](PARAMS, ROBOT_LIMITS, 2, 1)
    allowed = (0.62 - 0.5 - PARAMS.margin_m) / PARAMS.contact_time_s
    u = np.array([allowed - under_mps, 0.3])
    out = g.filter(u, X, V, OBS)
    assert out.active_constraints == 0
    np.testing.assert_array_equal(out.command, u)
