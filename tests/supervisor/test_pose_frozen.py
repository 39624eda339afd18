"""pose_frozen (issue 18, A2): bit-identical position and velocity for more than the threshold
while streaming fires the trigger with its configured action; not in TAKEOFF; after
pose_stale in the fixed order."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from supervisor_sim import HEALTHY, Harness, in_leg, make_mission

from stt_offboard.supervisor import (
    TRIGGER_ORDER,
    Command,
    Notify,
    State,
    Stream,
)

EPS = 1e-9


def leg_with(threshold: float = 0.3, action: str = "hold") -> tuple[Any, Any]:
    return in_leg(make_mission(n_legs=1, failsafe={
        "pose_frozen": {"action": action, "threshold": threshold}}))


def frozen_since(o, age_s: float):
    return replace(o, telemetry=replace(o.telemetry, position_changed_t_s=o.now_s - age_s))


def test_order_puts_pose_frozen_right_after_pose_stale() -> None:
    i = TRIGGER_ORDER.index("pose_stale")
    assert TRIGGER_ORDER[i + 1] == "pose_frozen"


def test_fires_just_past_the_threshold_with_its_action() -> None:
    sup, o = leg_with(0.25, "hold")
    assert sup.step(frozen_since(o, 0.25 - EPS)) == []
    sup, o = leg_with(0.25, "hold")
    acts = sup.step(frozen_since(o, 0.25 + EPS))
    assert acts[0] == Stream("none")
    assert [a for a in acts if isinstance(a, Command)] == [Command("hold")]
    assert sup.failsafe == "pose_frozen" and sup.state is State.FAILSAFE


def test_default_is_land_after_0_3_s() -> None:
    h = Harness(make_mission(n_legs=1))
    fs = h.sup.mission.failsafe.pose_frozen
    assert (fs.action, fs.threshold) == ("land", 0.3)


def test_never_seen_changing_does_not_fire_and_stale_wins() -> None:
    sup, o = leg_with()
    assert sup.step(replace(o, telemetry=replace(o.telemetry, position_changed_t_s=None))) == []
    # a pose both stale and frozen is pose_stale (first in the order), frozen named in also
    sup, o = leg_with()
    bad = frozen_since(o, 5.0)
    bad = replace(bad, telemetry=replace(bad.telemetry, position_t_s=o.now_s - 1.0))
    acts = sup.step(bad)
    assert sup.failsafe == "pose_stale"
    text = " ".join(a.text for a in acts if isinstance(a, Notify))
    assert "also: pose_frozen" in text


def test_not_checked_in_takeoff() -> None:
    """On the ground (PX4's takeoff ramp idles) a noise-free estimate may repeat itself."""
    h = Harness(make_mission(n_legs=1))
    h.tick_health = HEALTHY
    h.run_until(lambda h: h.sup.state is State.TAKEOFF)
    o = h.observation()
    h.sup.step(frozen_since(o, 10.0))
    assert h.sup.failsafe is None and h.sup.state is State.TAKEOFF
