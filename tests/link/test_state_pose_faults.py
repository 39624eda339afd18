"""TelemetryTracker on pose faults (issue 18, A2): non-finite poses are dropped and counted
(the pose then goes stale), and ``position_changed_t_s`` moves only when a sample differs."""

from __future__ import annotations

import math

import pytest

from stt_offboard.link.events import LocalPosition
from stt_offboard.link.state import TelemetryTracker

P, V = (1.0, 2.0, -3.0), (0.1, 0.0, 0.0)


def lp(t_s: float, pos=P, vel=V) -> LocalPosition:
    return LocalPosition(t_s, int(t_s * 1000), pos, vel)


def test_changed_stamp_moves_only_on_a_new_value() -> None:
    tr = TelemetryTracker()
    tr.apply(lp(1.0))
    assert tr.state.position_changed_t_s == 1.0
    tr.apply(lp(1.02))
    tr.apply(lp(1.04))
    s = tr.state
    assert (s.position_t_s, s.position_changed_t_s) == (1.04, 1.0)  # fresh but frozen
    tr.apply(lp(1.06, vel=(0.1, 0.0, 1e-7)))  # one velocity bit differs
    assert tr.state.position_changed_t_s == 1.06


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field", ["pos", "vel"])
def test_non_finite_pose_is_dropped_and_counted(bad: float, field: str) -> None:
    tr = TelemetryTracker()
    tr.apply(lp(1.0))
    broken = (bad, 0.0, 0.0)
    tr.apply(lp(1.02, pos=broken) if field == "pos" else lp(1.02, vel=broken))
    s = tr.state
    assert tr.rejected == 1
    assert (s.pos_ned_m, s.vel_ned_mps, s.position_t_s, s.position_changed_t_s) == (
        P, V, 1.0, 1.0)  # the last good pose, going stale
    assert not s.position_fresh(1.3, 0.2)
