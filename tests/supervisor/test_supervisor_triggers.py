"""Every failsafe trigger fires just past its threshold, not at it, with its configured action."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import pytest
from supervisor_sim import HEALTHY, Harness, fresh_at, in_leg, make_mission

from stt_offboard.mission.schema import Mission
from stt_offboard.supervisor import (
    TRIGGER_ORDER,
    Command,
    Notify,
    Observation,
    State,
    Stream,
)

EPS = 1e-9


def tel(o: Observation, **kw: object) -> Observation:
    return replace(o, telemetry=replace(o.telemetry, **kw))  # type: ignore[arg-type]


def tick(o: Observation, **kw: object) -> Observation:
    assert o.tick is not None
    return replace(o, tick=replace(o.tick, **kw))  # type: ignore[arg-type]


Case = tuple[str, str, float, Callable[[Observation, float], Observation]]
# (trigger, configured action (non-default where the schema allows), threshold, make(o, x))
CASES: list[Case] = [
    ("pose_stale", "hold", 0.25,
     lambda o, x: tel(o, position_t_s=o.now_s - x)),
    ("obstacles_stale", "land", 0.4,
     lambda o, x: replace(o, obstacle_age_s=x)),
    ("tube_exit", "land", 0.35,
     lambda o, x: tick(o, tube_exit_m=x)),
    ("geofence", "rtl", 0.1,
     lambda o, x: tick(o, outside_geofence_m=x)),
    ("battery_low", "land", 25.0,  # fires below: remaining_pct is an int, so 24 vs 25
     lambda o, x: tel(o, battery_remaining_pct=24 if x > 25.0 else 25)),
    ("loop_overrun", "land", 4.0,  # ≥ threshold: 4 fires, 3 does not
     lambda o, x: replace(o, loop_overruns_in_row=4 if x > 4.0 else 3)),
    ("pose_stale", "land", 0.2,  # through the tick's own pose age
     lambda o, x: tick(o, pose_age_s=x)),
]


def _mission_with(name: str, action: str, threshold: float) -> Mission:
    return make_mission(n_legs=1, failsafe={name: {"action": action, "threshold": threshold}})


@pytest.mark.parametrize(("name", "action", "threshold", "make"), CASES,
                         ids=[c[0] + "-" + c[1] for c in CASES])
def test_trigger_fires_just_past_threshold_only(name: str, action: str, threshold: float,
                                                make: Callable[[Observation, float],
                                                               Observation]) -> None:
    sup, o = in_leg(_mission_with(name, action, threshold))
    assert sup.step(make(o, threshold - EPS)) == []
    exact = make(o, threshold)
    if exact.telemetry.position_t_s == o.telemetry.position_t_s:  # not a float-derived age
        assert sup.step(exact) == []  # at the threshold: strict, does not fire
    sup, o = in_leg(_mission_with(name, action, threshold))
    acts = sup.step(make(o, threshold + EPS))
    assert acts[0] == Stream("none"), acts
    assert [a for a in acts if isinstance(a, Command)] == [Command(action)]  # type: ignore[arg-type]
    assert sup.failsafe == name and sup.state is State.FAILSAFE


def test_link_loss_boundary_stops_streaming_and_defers_the_command() -> None:
    # pose_stale (0.2 s by default) would fire first on a silent link: give it room
    m = make_mission(n_legs=1, failsafe={"link_loss": {"action": "hold", "threshold": 1.2},
                                         "pose_stale": {"action": "land", "threshold": 5.0}})
    sup, o = in_leg(m)

    def silent_since(t_s: float) -> Observation:  # no frame of any kind after t_s
        return tel(o, heartbeat_t_s=t_s, position_t_s=t_s, rx_t_s=t_s)

    # one stale stamp alone is no link loss while other frames arrive
    assert sup.step(tel(o, heartbeat_t_s=o.now_s - 1.2 - EPS, rx_t_s=o.now_s)) == []
    assert sup.step(silent_since(o.now_s - 1.2 + EPS)) == []
    acts = sup.step(silent_since(o.now_s - 1.2 - EPS))
    assert acts[0] == Stream("none") and not any(isinstance(a, Command) for a in acts)
    assert sup.failsafe == "link_loss"
    back = fresh_at(o, o.now_s + 0.5)
    assert sup.step(back)[-1] == Command("hold")  # the link is back: now command it


def test_heartbeat_loss_while_other_frames_flow_is_link_loss_at_its_own_bound() -> None:
    """The 50 Hz pose keeps the link alive, but without HEARTBEATs the mode (a takeover) is
    unknown: link_loss at SupervisorConfig.heartbeat_loss_s (3.5 s), not the 1.5 s frame bound."""
    sup, o = in_leg(make_mission(n_legs=1))
    hb_loss_s = sup.config.heartbeat_loss_s
    assert hb_loss_s > sup.mission.failsafe.link_loss.threshold
    assert sup.step(tel(o, heartbeat_t_s=o.now_s - hb_loss_s + EPS, rx_t_s=o.now_s)) == []
    acts = sup.step(tel(o, heartbeat_t_s=o.now_s - hb_loss_s - EPS, rx_t_s=o.now_s))
    assert acts[0] == Stream("none") and sup.failsafe == "link_loss"
    assert not any(isinstance(a, Command) for a in acts)  # commands wait for the HEARTBEAT


def test_certificate_fails_for_longer_than_threshold() -> None:
    m = _mission_with("certificate", "land", 0.5)
    sup, o = in_leg(m)
    bad = tick(o, certificate_ok=False)
    assert sup.step(bad) == []  # failing since o.now_s
    assert sup.step(fresh_at(bad, o.now_s + 0.5)) == []
    acts = sup.step(fresh_at(bad, o.now_s + 0.5 + EPS))
    assert acts[0] == Stream("none") and Command("land") in acts
    assert sup.failsafe == "certificate"


def test_certificate_recovering_resets_the_clock() -> None:
    sup, o = in_leg(make_mission(n_legs=1))
    bad = tick(o, certificate_ok=False)
    assert sup.step(bad) == []
    assert sup.step(fresh_at(o, o.now_s + 0.4)) == []  # ok again
    assert sup.step(fresh_at(bad, o.now_s + 0.45)) == []
    assert sup.step(fresh_at(bad, o.now_s + 0.9)) == []  # 0.45 s of failure < 0.5
    assert sup.step(fresh_at(bad, o.now_s + 0.95 + EPS)) != []


def test_estimator_reset_during_leg() -> None:
    sup, o = in_leg(_mission_with("estimator_reset", "land", 0.5))
    assert sup.step(o) == []
    acts = sup.step(tel(o, ekf_reset_count=o.telemetry.ekf_reset_count + 1))
    assert acts[0] == Stream("none") and Command("land") in acts
    assert sup.failsafe == "estimator_reset"


def test_estimator_reset_during_px4_takeoff_is_not_a_failsafe() -> None:
    """PX4 v1.16.0 SITL resets its EKF once ~5 s into the climb: PX4 flies on it, and the
    count that matters starts at offboard entry (a reset under our tube still fires)."""
    h = Harness(_mission_with("estimator_reset", "land", 0.5))
    h.tick_health = HEALTHY
    h.run_until(lambda h: h.sup.state is State.TAKEOFF)
    h.px4.ekf_resets += 1
    h.run_until(lambda h: h.sup.state is State.LEG)
    assert h.sup.failsafe is None
    h.px4.ekf_resets += 1
    h.run_until(lambda h: h.sup.failsafe is not None, max_s=1.0)
    assert h.sup.failsafe == "estimator_reset"


def test_constant_position_flag_at_rest_does_not_block_arming() -> None:
    """EKF2 sets CONST_POS_MODE whenever the vehicle is at rest (ekf_helper.cpp): seen on
    v1.16.0 SITL, where preflight never passed while it counted as a bad estimate."""
    from stt_offboard.link.events import EstimatorFlags
    from stt_offboard.supervisor.supervisor import POSE_BAD_FLAGS

    assert not POSE_BAD_FLAGS & EstimatorFlags.CONST_POS_MODE
    h = Harness(make_mission(n_legs=1))
    h.px4.extra_flags = EstimatorFlags.CONST_POS_MODE
    h.run_until(lambda h: h.sup.state is State.TAKEOFF)
    assert "arm" in h.commands()


def test_crash_lands_and_signal_holds() -> None:
    sup, o = in_leg(make_mission(n_legs=1))
    acts = sup.step(replace(o, crashed="ZeroDivisionError"))
    assert acts[0] == Stream("none") and Command("land") in acts and sup.failsafe == "crashed"
    sup, o = in_leg(make_mission(n_legs=1))
    acts = sup.step(replace(o, signal="SIGTERM"))
    assert acts[0] == Stream("none") and Command("hold") in acts and sup.failsafe == "signal"


def test_geofence_action_of_the_geofence_block_wins_when_given() -> None:
    m = make_mission(n_legs=1, geofence={"lo_m": (-10, -10, 0), "hi_m": (10, 10, 5),
                                         "action": "land"})
    sup, o = in_leg(m)
    acts = sup.step(tick(o, outside_geofence_m=0.01))
    assert Command("land") in acts and sup.failsafe == "geofence"


def test_trigger_order_first_wins_and_the_others_are_named() -> None:
    assert TRIGGER_ORDER.index("pilot_takeover") < TRIGGER_ORDER.index("crashed")
    assert TRIGGER_ORDER.index("link_loss") < TRIGGER_ORDER.index("pose_stale")
    sup, o = in_leg(make_mission(n_legs=1))
    acts = sup.step(tick(replace(o, loop_overruns_in_row=9), tube_exit_m=2.0))
    assert sup.failsafe == "tube_exit"
    text = next(a.text for a in acts if isinstance(a, Notify) and "failsafe" in a.text)
    assert "also: loop_overrun" in text
    sev = next(a.severity for a in acts if isinstance(a, Notify) and "failsafe" in a.text)
    assert sev in (2, 4)


def test_no_trigger_on_a_healthy_leg_for_its_whole_duration() -> None:
    sup, o = in_leg(make_mission(n_legs=1, stay_s=0.0))
    for k in range(1, 150):
        assert sup.step(fresh_at(o, o.now_s + k * 0.02)) == [], k


def test_link_lost_for_good_finishes_after_link_lost_exit_s() -> None:
    """With the link gone nothing we send arrives: after SupervisorConfig.link_lost_exit_s the
    run finishes (failure) and leaves the vehicle to PX4's offboard-loss failsafe; a link back
    before then resumes commanding."""
    from stt_offboard.supervisor import SupervisorConfig

    h = Harness(make_mission(n_legs=1), config=SupervisorConfig(link_lost_exit_s=30.0))
    h.tick_health = HEALTHY
    h.run_until(lambda h: h.sup.state is State.LEG)
    h.px4.link_up = False
    h.run_until(lambda h: h.sup.state is State.FAILSAFE, max_s=5.0)
    t_lost = h.now_s
    h.run_until(lambda h: h.sup.state is State.DONE, max_s=40.0)
    fin = h.finish()
    assert not fin.outcome.success and "link down for more than 30 s" in fin.outcome.reason
    # counted from when the closing state saw the link down: HEARTBEAT older than the
    # link_loss threshold (1.5 s), the failsafe itself fired earlier on pose_stale (0.2 s)
    assert 30.0 < h.now_s - t_lost < 30.0 + 1.5 + 0.1
