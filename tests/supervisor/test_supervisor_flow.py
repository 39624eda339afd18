"""The supervisor's transitions, driven through a fake PX4 in virtual time."""

from __future__ import annotations

from dataclasses import replace

import pytest
from supervisor_sim import DT_S, T0_S, Harness, fresh_at, make_mission, obs, telemetry

from stt_offboard.link.events import LandedState
from stt_offboard.link.px4_modes import AUTO_LAND, AUTO_LOITER, OFFBOARD, POSCTL
from stt_offboard.mission.schema import Ball, Leg, Mission
from stt_offboard.supervisor import (
    TRANSITIONS,
    Command,
    Finish,
    Notify,
    StartLeg,
    State,
    Stream,
    Supervisor,
    SupervisorConfig,
)


def _states(h: Harness) -> list[State]:
    seq = [State.IDLE]
    for _, _, new in h.sup.transitions:
        if new is not seq[-1]:
            seq.append(new)
    return seq


def test_happy_path_idle_to_done_with_two_legs_and_landing() -> None:
    h = Harness(make_mission(n_legs=2, stay_s=1.0))
    h.run_until(lambda h: False, max_s=60.0)
    fin = h.finish().outcome
    assert fin.success and fin.landed and fin.failsafe is None, fin
    assert _states(h) == [State.IDLE, State.PREFLIGHT, State.ARMING, State.TAKEOFF,
                          State.OFFBOARD_ENTRY, State.LEG, State.STAY, State.LEG, State.STAY,
                          State.LANDING, State.DONE]
    assert h.commands() == ["arm", "takeoff", "offboard", "land"]
    assert h.streams() == ["hold_here", "leg", "none"]
    starts = [a for a in h.actions() if isinstance(a, StartLeg)]
    assert [s.index for s in starts] == [0, 1]
    # leg 1 starts exactly when leg 0's stay ends: t_c + stay after leg 0's t0
    assert starts[1].t0_s - starts[0].t0_s == pytest.approx(6.0, abs=DT_S)
    for t, old, new in h.sup.transitions:
        assert new in TRANSITIONS[old] or new is old, (t, old, new)
    # every transition is announced
    notes = [a for a in h.actions() if isinstance(a, Notify)]
    assert sum("->" in n.text and n.severity == 6 for n in notes) >= len(h.sup.transitions)


def test_offboard_entry_streams_first_then_switches_after_the_configured_delay() -> None:
    h = Harness(make_mission(n_legs=1))
    h.run_until(lambda h: h.sup.state is State.OFFBOARD_ENTRY)
    t_entry = h.now_s
    h.run_until(lambda h: "offboard" in h.commands())
    t_cmd = h.log[-1][0]
    assert h.streams() == ["hold_here"]
    assert t_cmd - t_entry == pytest.approx(0.5, abs=DT_S + 1e-9)
    assert t_cmd - t_entry >= 0.5 - 1e-9


def test_stream_before_offboard_boundary() -> None:
    m = make_mission(n_legs=1)
    sup = Supervisor(m)
    sup.state = State.OFFBOARD_ENTRY
    sup._stream_t_s, sup._t_state_s = 200.0, 200.0
    tel = telemetry(200.4, armed=True, pos_ned_m=(0.0, 0.0, -2.5))
    o = obs(200.5 - 1e-9, tel, loop_overruns_in_row=0)
    assert Command("offboard") not in sup.step(o)
    assert Command("offboard") in sup.step(replace(o, now_s=200.5))


def test_transit_when_takeoff_point_is_outside_s() -> None:
    h = Harness(make_mission(n_legs=1, start_x_m=3.0))
    h.run_until(lambda h: False, max_s=60.0)
    assert h.finish().outcome.success
    assert State.TRANSIT in _states(h)
    assert h.streams() == ["hold_here", "transit", "leg", "none"]


def test_next_leg_through_transit_when_target_not_inside_next_start() -> None:
    legs = [Leg(start=Ball(centre_m=(0.0, 0.0, 2.5), radius_m=0.6),
                target=Ball(centre_m=(4.0, 0.0, 2.5), radius_m=0.5), t_c_s=5.0),
            Leg(start=Ball(centre_m=(5.5, 0.0, 2.5), radius_m=0.6),
                target=Ball(centre_m=(8.0, 0.0, 2.5), radius_m=0.5), t_c_s=5.0)]
    h = Harness(Mission(name="gap", legs=legs, after_last_leg="hold"))
    h.run_until(lambda h: False, max_s=60.0)
    fin = h.finish().outcome
    assert fin.success and not fin.landed and fin.final_mode == "AUTO.LOITER", fin
    assert _states(h)[-4:] == [State.TRANSIT, State.LEG, State.LANDING, State.DONE]
    assert h.commands()[-1] == "hold"


def test_leg_deadline_boundary_at_t_c() -> None:
    h = Harness(make_mission(n_legs=1, stay_s=0.0))
    h.run_until(lambda h: h.sup.state is State.LEG)
    t0 = h.sup.leg_t0_s
    assert t0 is not None
    o = replace(h.observation(), inside_target=False)
    assert h.sup.step(fresh_at(o, t0 + 5.0 - 1e-9)) == []
    acts = h.sup.step(fresh_at(o, t0 + 5.0))
    assert acts[0] == Stream("none") and Command("hold") in acts
    assert h.sup.failsafe == "deadline_missed" and h.sup.state is State.FAILSAFE


def test_leg_reaching_t_c_inside_target_stays_then_lands() -> None:
    h = Harness(make_mission(n_legs=1, stay_s=2.0))
    h.run_until(lambda h: h.sup.state is State.STAY)
    t0 = h.sup.leg_t0_s
    assert t0 is not None and h.now_s - DT_S == pytest.approx(t0 + 5.0, abs=DT_S)
    o = replace(h.observation(), inside_target=True)
    assert h.sup.step(fresh_at(o, t0 + 7.0 - 1e-9)) == []
    acts = h.sup.step(fresh_at(o, t0 + 7.0))
    assert acts[0] == Stream("none") and Command("land") in acts
    assert h.sup.state is State.LANDING and h.sup.failsafe is None


def test_late_start_of_leg_zero_is_deadline_missed() -> None:
    cfg = SupervisorConfig(transit_budget_s=1.0)
    m = make_mission(n_legs=1, start_x_m=30.0)  # far away: still in TRANSIT at the deadline
    h = Harness(m, cfg)
    h.run_until(lambda h: h.sup.state is State.TRANSIT)
    t_sched = h.sup._scheduled_start_s
    o = h.observation()
    margin = m.legs[0].start_late_margin_s
    assert h.sup.step(fresh_at(o, t_sched + margin)) == []
    acts = h.sup.step(fresh_at(o, t_sched + margin + 1e-9))
    assert acts[0] == Stream("none") and h.sup.failsafe == "deadline_missed"


def test_arming_denied_finishes_without_any_further_command() -> None:
    h = Harness(make_mission())
    h.px4.refuse_always.add("arm")
    h.run_until(lambda h: False, max_s=30.0)
    assert h.commands() == ["arm"]
    fin = h.finish().outcome
    assert not fin.success and "arming denied" in fin.reason and fin.landed


def test_arming_timeout_without_heartbeat_armed_aborts() -> None:
    h = Harness(make_mission())
    h.px4.ignore.add("arm")  # ACCEPTED, but HEARTBEAT never shows armed
    h.run_until(lambda h: False, max_s=30.0)
    assert h.commands() == ["arm"]
    assert "not armed within" in h.finish().outcome.reason


def test_offboard_refused_retries_once_then_holds() -> None:
    h = Harness(make_mission())
    h.px4.refuse_always.add("offboard")
    h.run_until(lambda h: h.sup.state is State.FAILSAFE, max_s=60.0)
    assert h.commands() == ["arm", "takeoff", "offboard", "offboard", "hold"]
    assert h.sup.failsafe == "offboard_refused"
    assert h.streams()[-1] == "none"
    h.run_until(lambda h: False, max_s=30.0)
    fin = h.finish().outcome
    assert not fin.success and fin.failsafe == "offboard_refused" and "hold confirmed" in fin.reason


def test_offboard_not_seen_in_heartbeat_times_out_and_retries() -> None:
    h = Harness(make_mission())
    h.px4.ignore.add("offboard")
    h.run_until(lambda h: h.sup.state is State.FAILSAFE, max_s=60.0)
    assert h.commands().count("offboard") == 2 and h.sup.failsafe == "offboard_refused"


def test_takeoff_timeout_lands() -> None:
    m = make_mission(takeoff={"altitude_m": 2.5, "timeout_s": 3.0})
    h = Harness(m)
    h.px4.ignore.add("takeoff")
    h.run_until(lambda h: h.sup.state is State.FAILSAFE, max_s=30.0)
    assert h.sup.failsafe == "takeoff_timeout" and h.commands()[-1] == "land"


def test_pilot_takeover_stops_streaming_with_no_command() -> None:
    h = Harness(make_mission(n_legs=1))
    h.run_until(lambda h: h.sup.state is State.LEG)
    n_cmds = len(h.commands())
    h.px4.mode = POSCTL
    h.px4.intended_offboard = False
    h.run_until(lambda h: h.sup.state is State.FAILSAFE, max_s=3.0)
    last = h.log[-1][2]
    assert last[0] == Stream("none") and not any(isinstance(a, Command) for a in last)
    assert h.sup.failsafe == "pilot_takeover"
    for _ in range(300):  # the pilot flies on: nothing is commanded, nothing streamed
        h.tick()
    assert len(h.commands()) == n_cmds and h.streams()[-1] == "none"
    assert h.sup.state is State.FAILSAFE
    h.obs_overrides["signal"] = "SIGINT"
    h.tick()
    assert h.sup.state is State.DONE and h.finish().outcome.failsafe == "pilot_takeover"
    assert len(h.commands()) == n_cmds


def test_gcs_hold_mid_leg_counts_as_takeover() -> None:
    h = Harness(make_mission(n_legs=1))
    h.run_until(lambda h: h.sup.state is State.LEG)
    n = len(h.commands())
    h.px4.command("hold")  # a GCS user pressed Hold
    h.px4.results.clear()
    h.run_until(lambda h: h.sup.state is State.FAILSAFE, max_s=3.0)
    assert h.sup.failsafe == "pilot_takeover" and len(h.commands()) == n


def test_sigint_mid_leg_stream_none_and_hold_then_finish_after_confirmation() -> None:
    h = Harness(make_mission(n_legs=1))
    h.run_until(lambda h: h.sup.state is State.LEG)
    h.obs_overrides["signal"] = "SIGINT"
    acts = h.tick()
    assert acts[0] == Stream("none") and Command("hold") in acts
    assert h.sup.failsafe == "signal" and h.sup.state is State.FAILSAFE
    h.run_until(lambda h: False, max_s=10.0)
    fin = h.finish().outcome
    assert fin.final_mode == "AUTO.LOITER" and "hold confirmed" in fin.reason
    assert h.commands()[-1] == "hold" and h.streams()[-1] == "none"


def test_escalation_hold_to_land_when_hold_not_confirmed() -> None:
    h = Harness(make_mission(n_legs=1))
    h.run_until(lambda h: h.sup.state is State.LEG)
    h.px4.ignore.add("hold")
    h.px4.intended_offboard = False
    h.px4.mode = OFFBOARD
    h.obs_overrides["signal"] = "SIGTERM"
    h.tick()
    t_fs = h.log[-1][0]
    # PX4 stays in OFFBOARD (no setpoints → its own failsafe would hold after 1 s; here we
    # stop that too, to see our escalation)
    h.px4.last_setpoint_s = 1e9
    h.run_until(lambda h: "land" in h.commands(), max_s=10.0)
    t_land = h.log[-1][0]
    assert t_land - t_fs == pytest.approx(3.0, abs=DT_S + 1e-9) and t_land - t_fs > 3.0
    h.run_until(lambda h: False, max_s=30.0)
    fin = h.finish().outcome
    assert fin.final_mode in ("AUTO.LAND", "AUTO.LOITER") and not fin.success


def test_refused_hold_escalates_to_land_at_once() -> None:
    h = Harness(make_mission(n_legs=1))
    h.run_until(lambda h: h.sup.state is State.LEG)
    h.px4.refuse.add("hold")
    h.obs_overrides["signal"] = "SIGINT"
    h.tick()
    assert h.commands()[-2:] == ["hold", "land"]


def test_land_not_confirmed_is_retried() -> None:
    h = Harness(make_mission(n_legs=1))
    h.run_until(lambda h: h.sup.state is State.LEG)
    h.px4.ignore.add("land")
    h.px4.last_setpoint_s = 1e9
    h.obs_overrides["crashed"] = "RuntimeError('tube task')"
    h.tick()
    assert h.sup.failsafe == "crashed" and h.commands()[-1] == "land"
    for _ in range(int(10 / DT_S)):
        h.tick()
    assert h.commands().count("land") >= 3
    h.px4.ignore.discard("land")
    h.run_until(lambda h: False, max_s=30.0)
    assert h.finish().outcome.landed


def test_link_loss_stops_streaming_then_commands_action_when_link_returns() -> None:
    h = Harness(make_mission(n_legs=1))
    h.run_until(lambda h: h.sup.state is State.LEG)
    n_cmds = len(h.commands())
    h.px4.heartbeat_period_s = 1e9  # HEARTBEATs stop; the rest of the telemetry flows
    h.run_until(lambda h: h.sup.state is State.FAILSAFE, max_s=5.0)
    assert h.sup.failsafe == "link_loss" and h.streams()[-1] == "none"
    assert len(h.commands()) == n_cmds  # nothing commanded into a dead link
    for _ in range(100):  # PX4's offboard-loss failsafe: AUTO.LOITER, intended OFFBOARD
        h.tick()
    assert len(h.commands()) == n_cmds and h.px4.mode == AUTO_LOITER
    h.px4.heartbeat_period_s = 1.0
    h.run_until(lambda h: len(h.commands()) > n_cmds, max_s=5.0)
    assert h.commands()[-1] == "land"  # the mission's default link_loss action
    h.run_until(lambda h: False, max_s=30.0)
    fin = h.finish().outcome
    assert fin.landed and fin.failsafe == "link_loss" and not fin.success
    assert not h.px4.reentered_offboard


def test_total_link_loss_is_seen_as_stale_pose_first_and_land_is_resent_on_return() -> None:
    h = Harness(make_mission(n_legs=1))
    h.run_until(lambda h: h.sup.state is State.LEG)
    h.px4.link_up = False
    for _ in range(int(4.0 / DT_S)):
        h.tick()
    assert h.sup.failsafe == "pose_stale" and h.px4.mode == AUTO_LOITER  # land was lost
    h.px4.link_up = True
    h.run_until(lambda h: False, max_s=40.0)
    assert h.commands()[-2:] == ["land", "land"] and h.finish().outcome.landed
    assert not h.px4.reentered_offboard


def test_pilot_during_failsafe_land_is_never_overridden() -> None:
    h = Harness(make_mission(n_legs=1))
    h.run_until(lambda h: h.sup.state is State.LEG)
    h.obs_overrides["crashed"] = "boom"
    h.tick()
    n = len(h.commands())
    h.run_until(lambda h: h.px4.mode == AUTO_LAND and h.px4.tel.mode == AUTO_LAND, max_s=5.0)
    h.px4.mode = POSCTL
    for _ in range(400):
        h.tick()
    assert len(h.commands()) == n and h.sup.state is State.FAILSAFE


def test_preflight_waits_then_times_out_without_arming() -> None:
    h = Harness(make_mission(), SupervisorConfig(preflight_timeout_s=5.0))
    h.obs_overrides["kernels_warm"] = False
    h.run_until(lambda h: False, max_s=20.0)
    assert h.commands() == []
    fin = h.finish().outcome
    assert "kernels" in fin.reason and not fin.success


def test_params_refused_aborts_with_the_problems() -> None:
    h = Harness(make_mission())
    h.obs_overrides.update(params_ok=False, param_problems=("COM_OF_LOSS_T=0 (want 1)",))
    h.run_until(lambda h: False, max_s=5.0)
    assert h.commands() == []
    assert "COM_OF_LOSS_T" in h.finish().outcome.reason


def test_no_heartbeat_times_out_in_idle() -> None:
    sup = Supervisor(make_mission())
    tel = replace(telemetry(T0_S), link_up=False, heartbeat_t_s=None)
    assert sup.step(obs(T0_S, tel)) == []
    assert sup.step(obs(T0_S + 30.0, tel)) == []
    acts = sup.step(obs(T0_S + 30.0 + 1e-9, tel))
    assert isinstance(acts[-1], Finish) and "no HEARTBEAT" in acts[-1].outcome.reason


@pytest.mark.parametrize(("field", "value", "check"), [
    ("battery_remaining_pct", 24, "battery"),  # battery_low 20 + margin 5
    ("estimator_flags", 0, "pose"),
    ("armed", True, "already armed"),
])
def test_preflight_refuses_bad_vehicle(field: str, value: object, check: str) -> None:
    sup = Supervisor(make_mission(), SupervisorConfig(preflight_timeout_s=1.0))
    acts = []
    for k in range(80):
        t = T0_S + k * DT_S
        acts += sup.step(obs(t, telemetry(t, **{field: value})))
    assert not any(isinstance(a, Command) for a in acts)
    fin = [a for a in acts if isinstance(a, Finish)]
    assert fin and check in fin[0].outcome.reason


def test_arm_is_sent_on_the_tick_the_gate_opens() -> None:
    sup = Supervisor(make_mission())
    assert sup.step(obs(T0_S, kernels_warm=False)) != []  # → PREFLIGHT
    assert Command("arm") not in sup.step(obs(T0_S + 0.02, kernels_warm=False))
    assert Command("arm") not in sup.step(obs(T0_S + 0.04, params_ok=None))
    assert Command("arm") in sup.step(obs(T0_S + 0.06))
    assert sup.state is State.ARMING


def test_heartbeat_age_gate_boundary() -> None:
    for age, armed in ((1.5, True), (1.5 + 1e-9, False)):
        sup = Supervisor(make_mission())
        t = T0_S + 2.0
        sup.step(obs(t, telemetry(t)))
        acts = sup.step(obs(t + 0.02, replace(telemetry(t + 0.02), heartbeat_t_s=t + 0.02 - age)))
        assert (Command("arm") in acts) is armed, age


def test_landing_done_on_ground() -> None:
    h = Harness(make_mission(n_legs=1))
    h.run_until(lambda h: h.sup.state is State.LANDING, max_s=60.0)
    o = h.observation()
    t = o.now_s + 0.5
    tel = replace(o.telemetry, heartbeat_t_s=t, armed=True, landed_state=LandedState.ON_GROUND,
                  landed_state_t_s=t, mode=AUTO_LAND)
    acts = h.sup.step(replace(o, now_s=t, telemetry=tel))
    assert isinstance(acts[-1], Finish) and acts[-1].outcome.success


def test_no_stream_other_than_none_after_failsafe_even_if_legs_would_continue() -> None:
    h = Harness(make_mission(n_legs=3))
    h.run_until(lambda h: h.sup.state is State.LEG)
    h.obs_overrides["loop_overruns_in_row"] = 5
    h.tick()
    k = len(h.streams())
    h.obs_overrides["loop_overruns_in_row"] = 0
    h.obs_overrides["inside_target"] = True
    h.run_until(lambda h: False, max_s=30.0)
    assert set(h.streams()[k - 1:]) == {"none"}
    assert h.px4.mode != OFFBOARD
