"""Tests that kill mutants tools/mutation.py found surviving in the supervisor (docs/testing.md).

Two kinds: (1) every scenario's actions are well-formed values the runtime can execute
(a Notify has a MAV_SEVERITY and a text, every transition is stamped with the tick that made
it, the Outcome says success True or False, a failsafe's severity matches its action) and
end with the expected outcome; (2) each timer and HEARTBEAT-stamp comparison at its exact
boundary. Pure, virtual time.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import get_args

import pytest
from supervisor_sim import DT_S, T0_S, Harness, make_mission, obs, telemetry

from stt_offboard.link.px4_modes import AUTO_LOITER, AUTO_TAKEOFF, OFFBOARD, POSCTL
from stt_offboard.supervisor import (
    TRIGGER_ORDER,
    Action,
    Command,
    Finish,
    Notify,
    StartLeg,
    State,
    Stream,
    Supervisor,
    SupervisorConfig,
)
from stt_offboard.supervisor.actions import CommandName, Severity, StreamKind

FAILSAFES = {*TRIGGER_ORDER, "takeoff_refused", "takeoff_timeout", "offboard_refused",
             "deadline_missed"}


class CheckedHarness(Harness):
    """Harness whose every tick checks the actions and transitions it produced."""

    def tick(self, dt_s: float = DT_S) -> list[Action]:
        n_log, n_tr, now = len(self.log), len(self.sup.transitions), self.now_s
        out = super().tick(dt_s)
        for _, _, acts, _ in self.log[n_log:]:
            for a in acts:
                _check_action(a, now)
        for t, _old, _new in self.sup.transitions[n_tr:]:
            assert t == now, (t, now, _old, _new)
        assert self.sup.failsafe is None or self.sup.failsafe in FAILSAFES, self.sup.failsafe
        return out


def _check_action(a: Action, now: float) -> None:
    if isinstance(a, Notify):
        assert isinstance(a.severity, Severity) and isinstance(a.text, str) and a.text, a
    elif isinstance(a, Command):
        assert a.name in get_args(CommandName), a
    elif isinstance(a, Stream):
        assert a.kind in get_args(StreamKind), a
    elif isinstance(a, StartLeg):
        assert a.t0_s == now and isinstance(a.index, int), a
    else:
        assert isinstance(a, Finish), a
        o = a.outcome
        assert isinstance(o.success, bool) and isinstance(o.landed, bool), o
        assert isinstance(o.reason, str) and o.reason, o
        assert o.failsafe is None or o.failsafe in FAILSAFES, o


def _leg(h: Harness) -> None:
    h.run_until(lambda h: h.sup.state is State.LEG)


def _sig(key: str, value: str) -> Callable[[Harness], None]:
    def f(h: Harness) -> None:
        _leg(h)
        h.obs_overrides[key] = value
    return f


def _early(key: str, value: str, state: State) -> Callable[[Harness], None]:
    def f(h: Harness) -> None:
        h.run_until(lambda h: h.sup.state is state)
        h.obs_overrides[key] = value
    return f


def _disarm_mid_leg(h: Harness) -> None:
    _leg(h)
    h.px4.armed = False  # the next 1 Hz HEARTBEAT shows it


def _pilot_in_landing(h: Harness) -> None:
    h.run_until(lambda h: h.sup.state is State.LANDING)
    h.px4.mode = POSCTL
    h.px4.ignore.add("land")
    h.px4.tel = replace(h.px4.tel, heartbeat_t_s=None)


def _link_lost_for_good(h: Harness) -> None:
    _leg(h)
    h.px4.link_up = False


def _heartbeats_stop(h: Harness) -> None:
    _leg(h)
    h.px4.heartbeat_period_s = 1e9  # the rest of the telemetry flows


def _takeover(h: Harness) -> None:
    _leg(h)
    h.px4.mode, h.px4.intended_offboard = POSCTL, False


def _then_sigint_after(s: float, setup: Callable[[Harness], None]) -> Callable[[Harness], None]:
    def f(h: Harness) -> None:
        setup(h)
        end = h.now_s + s
        h.run_until(lambda h: h.now_s >= end, max_s=s + 1.0)
        h.obs_overrides["signal"] = "SIGINT"
    return f


def _refuse(name: str, *, always: bool = True) -> Callable[[Harness], None]:
    def f(h: Harness) -> None:
        (h.px4.refuse_always if always else h.px4.refuse).add(name)
    return f


def _ignore(name: str) -> Callable[[Harness], None]:
    def f(h: Harness) -> None:
        h.px4.ignore.add(name)
    return f


def _preflight_timeout(h: Harness) -> None:
    h.obs_overrides["kernels_warm"] = False


def _params(h: Harness) -> None:
    h.obs_overrides.update(params_ok=False, param_problems=("MPC_XY_VEL_MAX",))


def _already_armed(h: Harness) -> None:
    h.px4.armed = True
    h.px4.advance(0.0)
    h.px4.tel = replace(h.px4.tel, armed=True)


# (id, setup, mission kw, success, failsafe, reason fragment, last command)
SCENARIOS: list[tuple[str, Callable[[Harness], None], dict[str, object], bool, str | None,
                      str, str | None]] = [
    ("happy", lambda h: None, {}, True, None, "mission: landed", "land"),
    ("arming_denied", _refuse("arm"), {}, False, None, "arming denied", "arm"),
    ("arming_timeout", _ignore("arm"), {}, False, None, "not armed within", "arm"),
    ("signal_in_preflight", _early("signal", "SIGTERM", State.PREFLIGHT), {}, False, None,
     "aborted before arming: SIGTERM", None),
    ("crash_in_preflight", _early("crashed", "boom", State.PREFLIGHT), {}, False, None,
     "aborted before arming: boom", None),
    ("params_refused", _params, {}, False, None, "parameters refused: MPC_XY_VEL_MAX", None),
    ("already_armed", _already_armed, {}, False, None, "vehicle already armed", None),
    ("preflight_timeout", _preflight_timeout, {}, False, None,
     "preflight timeout, still waiting for: kernels", None),
    ("offboard_refused", _refuse("offboard"), {}, False, "offboard_refused",
     "offboard_refused: hold confirmed", "hold"),
    ("takeoff_refused", _refuse("takeoff"), {}, False, "takeoff_refused",
     "takeoff_refused: landed", "land"),
    ("takeoff_timeout", _ignore("takeoff"), {"takeoff": {"altitude_m": 2.5, "timeout_s": 3.0}},
     False, "takeoff_timeout", "takeoff_timeout: landed", "land"),
    ("sigint_leg", _sig("signal", "SIGINT"), {}, False, "signal",
     "signal SIGINT: hold confirmed", "hold"),
    ("crash_leg", _sig("crashed", "boom"), {}, False, "crashed", "crashed: landed", "land"),
    ("disarmed_leg", _disarm_mid_leg, {}, False, "disarmed", "vehicle disarmed in LEG",
     "offboard"),
    ("takeover_then_sigint", _then_sigint_after(2.0, _takeover), {}, False, "pilot_takeover",
     "pilot_takeover: exit on SIGINT", "offboard"),
    ("pilot_in_landing", _then_sigint_after(2.0, _pilot_in_landing), {}, False,
     "pilot_takeover", "pilot_takeover: exit on SIGINT", "land"),
    ("heartbeats_stop", _heartbeats_stop, {}, False, "link_loss",
     "link_loss: link down for more than 120 s", "offboard"),
    ("link_lost_for_good", _link_lost_for_good, {}, False, "pose_stale",
     "pose_stale: link down for more than 120 s", "land"),  # sent before the link was seen down
]


@pytest.mark.parametrize(("setup", "kw", "success", "failsafe", "reason", "last_cmd"),
                         [s[1:] for s in SCENARIOS], ids=[s[0] for s in SCENARIOS])
def test_scenario_actions_are_well_formed_and_end_as_expected(
        setup: Callable[[Harness], None], kw: dict[str, object], success: bool,
        failsafe: str | None, reason: str, last_cmd: str | None) -> None:
    h = CheckedHarness(make_mission(n_legs=1, **kw))
    setup(h)
    h.run_until(lambda h: False, max_s=200.0)
    fin = h.finish().outcome
    assert fin.success is success and fin.failsafe == failsafe, fin
    assert reason in fin.reason, fin.reason
    assert (h.commands() or [None])[-1] == last_cmd, h.commands()
    last = [a for a in h.actions() if isinstance(a, Notify)][-1]
    assert last.severity == (Severity.INFO if success else Severity.ERROR), last
    assert last.text == f"finished: {'success' if success else 'failure'}: {fin.reason}"
    note = next((a for a in h.actions()
                 if isinstance(a, Notify) and a.text.startswith(f"failsafe {failsafe}:")), None)
    if note is not None:
        assert "(also:" not in note.text, note  # one trigger fired
        if failsafe == "link_loss":
            assert note.text.endswith("-> land once the link is back"), note
        if failsafe == "pilot_takeover":
            assert note.text.endswith("-> no command (yield)"), note
    if failsafe not in (None, "disarmed") and note is not None:  # (a takeover in LANDING: none)
        # the first action (before any escalation): hold for these, none after a takeover
        first = {"offboard_refused": "hold", "signal": "hold",
                 "pilot_takeover": None}.get(failsafe, "land")
        severe = first in (None, "land") or failsafe in ("link_loss", "crashed")
        assert note.severity == (Severity.CRITICAL if severe else Severity.WARNING), note


def test_signal_while_arming_disarms_and_fails() -> None:
    h = CheckedHarness(make_mission(n_legs=1))
    h.px4.ignore.add("arm")
    h.run_until(lambda h: h.sup.state is State.ARMING)
    h.obs_overrides["signal"] = "SIGINT"
    h.tick()
    assert h.commands() == ["arm", "disarm"]
    fin = h.finish().outcome
    assert fin.success is False and fin.reason == "aborted while arming: SIGINT"


def test_a_second_failsafe_is_named_in_the_first_ones_notice() -> None:
    h = CheckedHarness(make_mission(n_legs=1))
    _leg(h)
    h.obs_overrides.update(crashed="boom", signal="SIGINT")
    acts = h.tick()
    note = next(a for a in acts if isinstance(a, Notify) and a.text.startswith("failsafe"))
    assert note.text == "failsafe crashed: runtime task failed: boom (also: signal) -> land"


# ------------------------------------------------------------------ boundaries, pure


def _to_arming(cfg: SupervisorConfig | None = None) -> tuple[Supervisor, float]:
    sup = Supervisor(make_mission(n_legs=1), cfg)
    sup.step(obs(T0_S))
    acts = sup.step(obs(T0_S + DT_S))
    assert Command("arm") in acts and sup.state is State.ARMING
    return sup, T0_S + DT_S


def test_arm_confirm_timeout_is_strict() -> None:
    sup, t_arm = _to_arming()
    t = t_arm + sup.config.arm_confirm_timeout_s
    assert sup.step(obs(t)) == [] and sup.state is State.ARMING
    sup.step(obs(t + 1e-6))
    assert sup.state is State.DONE and sup.outcome is not None and not sup.outcome.success


def test_heartbeat_stamped_at_the_arm_command_confirms_it() -> None:
    sup, t_arm = _to_arming()
    tel = telemetry(t_arm, armed=True, heartbeat_t_s=t_arm)
    acts = sup.step(obs(t_arm + DT_S, tel))
    assert sup.state is State.TAKEOFF and acts[-1] == Command("takeoff")


def test_preflight_timeout_is_strict() -> None:
    sup = Supervisor(make_mission(n_legs=1), SupervisorConfig(preflight_timeout_s=5.0))
    sup.step(obs(T0_S, kernels_warm=False))
    sup.step(obs(T0_S + 5.0, kernels_warm=False))
    assert sup.state is State.PREFLIGHT
    sup.step(obs(T0_S + 5.0 + 1e-6, kernels_warm=False))
    assert sup.state is State.DONE


def test_preflight_notices_once_each_and_waiting_list_changes() -> None:
    sup = Supervisor(make_mission(n_legs=1))
    sup.step(obs(T0_S))
    tel = telemetry(T0_S, battery_remaining_pct=None)
    o = obs(T0_S, tel, kernels_warm=False, param_problems=("P1",))
    first = sup.step(o)
    texts = [a.text for a in first if isinstance(a, Notify)]
    assert texts == ["parameters: P1", "battery level unknown",
                     "preflight waiting for: kernels"]
    assert all(a.severity == Severity.WARNING for a in first[:2])  # type: ignore[union-attr]
    assert sup.step(replace(o, now_s=T0_S + DT_S)) == []  # nothing new: nothing said
    again = sup.step(replace(o, now_s=T0_S + 2 * DT_S, mission_valid=False))
    assert [a.text for a in again] == ["preflight waiting for: mission, kernels"]  # type: ignore[union-attr]


@pytest.mark.parametrize(("pct", "arms"), [(24, False), (25, True)])
def test_preflight_battery_margin_boundary(pct: int, arms: bool) -> None:
    # battery_low 20 % (default) + the 5 % margin: 25 % arms, 24 % does not
    sup = Supervisor(make_mission(n_legs=1))
    cfg = sup.config
    assert sup.mission.failsafe.battery_low.threshold + cfg.preflight_battery_margin_pct == 25
    sup.step(obs(T0_S))
    sup.step(obs(T0_S + DT_S, telemetry(T0_S + DT_S, battery_remaining_pct=pct)))
    assert (sup.state is State.ARMING) is arms


def test_unknown_battery_refuses_only_when_required() -> None:
    for required, arms in ((False, True), (True, False)):
        sup = Supervisor(make_mission(n_legs=1), SupervisorConfig(require_battery_pct=required))
        sup.step(obs(T0_S))
        sup.step(obs(T0_S + DT_S, telemetry(T0_S + DT_S, battery_remaining_pct=None)))
        assert (sup.state is State.ARMING) is arms


def test_invalid_mission_blocks_arming() -> None:
    sup = Supervisor(make_mission(n_legs=1))
    sup.step(obs(T0_S))
    assert sup.preflight_failures(obs(T0_S, mission_valid=False)) == ("mission",)
    assert sup.preflight_failures(obs(T0_S, params_ok=None)) == ("params",)
    assert sup.preflight_failures(obs(T0_S, telemetry(T0_S, armed=True))) == ("disarmed",)


def test_takeoff_done_within_the_altitude_tolerance_only() -> None:
    sup, t_arm = _to_arming()
    tel = telemetry(t_arm, armed=True, heartbeat_t_s=t_arm, mode=AUTO_LOITER,
                    pos_ned_m=(0.0, 0.0, -0.1))
    sup.step(obs(t_arm + DT_S, tel))  # ground z = -0.1 m (NED)
    assert sup.state is State.TAKEOFF
    alt, tol = sup.mission.takeoff.altitude_m, sup.config.takeoff_alt_tolerance_m
    t = t_arm + 2 * DT_S
    for z_up, done in ((alt - tol - 1e-3, False), (alt + tol + 1e-3, False),
                       (alt - tol + 1e-3, True)):
        o = obs(t, replace(tel, pos_ned_m=(0.0, 0.0, -0.1 - z_up), position_t_s=t,
                           heartbeat_t_s=t, mode=AUTO_TAKEOFF))
        sup.step(o)
        assert (sup.state is State.OFFBOARD_ENTRY) is done, (z_up, sup.state)
        t += DT_S


def test_offboard_confirm_timeout_is_strict() -> None:
    h = Harness(make_mission(n_legs=1))
    h.px4.ignore.add("offboard")
    h.run_until(lambda h: "offboard" in h.commands())
    t_sent = h.log[-1][0]
    timeout = h.sup.config.offboard_confirm_timeout_s
    h.run_until(lambda h: h.commands().count("offboard") == 2, max_s=10.0)
    t_retry = h.log[-1][0]
    assert t_retry - t_sent > timeout and t_retry - t_sent <= timeout + DT_S + 1e-9


def test_escalation_timeout_is_strict() -> None:
    h = Harness(make_mission(n_legs=1))
    _leg(h)
    h.px4.ignore.add("hold")
    h.px4.last_setpoint_s = 1e9
    h.px4.intended_offboard, h.px4.mode = False, OFFBOARD
    h.obs_overrides["signal"] = "SIGTERM"
    h.tick()
    t_hold = h.log[-1][0]
    timeout = h.mission.failsafe.escalation_timeout_s
    sup = h.sup
    o = h.observation()
    at = replace(o, now_s=t_hold + timeout,
                 telemetry=replace(o.telemetry, heartbeat_t_s=t_hold + timeout,
                                   position_t_s=t_hold + timeout,
                                   rx_t_s=t_hold + timeout))
    assert not [a for a in sup.step(at) if isinstance(a, Command)]
    past = replace(at, now_s=at.now_s + 1e-6)
    assert Command("land") in sup.step(past)


def test_offboard_retries_as_configured() -> None:
    h = Harness(make_mission(n_legs=1), SupervisorConfig(offboard_retries=2))
    h.px4.refuse_always.add("offboard")
    h.run_until(lambda h: h.sup.state is State.FAILSAFE, max_s=60.0)
    assert h.commands() == ["arm", "takeoff", "offboard", "offboard", "offboard", "hold"]


def test_results_for_commands_not_awaited_are_ignored() -> None:
    sup, t_arm = _to_arming()
    assert sup.on_command_result("takeoff", False, "DENIED", t_arm) == []
    assert sup.on_command_result("arm", True, "ACCEPTED", t_arm) == []
    (note,) = sup.on_command_result("params", False, "timeout", t_arm)
    assert note == Notify(Severity.WARNING, "parameter read failed: timeout")
    tel = telemetry(t_arm, armed=True, heartbeat_t_s=t_arm)
    sup.step(obs(t_arm + DT_S, tel))
    assert sup.state is State.TAKEOFF
    for name in ("arm", "offboard", "land", "hold"):
        assert sup.on_command_result(name, False, "DENIED", t_arm + DT_S) == [], name
    acts = sup.on_command_result("takeoff", False, "DENIED", t_arm + DT_S)
    assert sup.state is State.FAILSAFE and sup.failsafe == "takeoff_refused"
    assert Command("land") in acts


def test_mode_at_arm_is_allowed_in_takeoff_only_until_auto_takeoff_shows() -> None:
    sup = Supervisor(make_mission(n_legs=1))
    sup.step(obs(T0_S, telemetry(T0_S, mode=POSCTL)))
    sup.step(obs(T0_S + DT_S, telemetry(T0_S + DT_S, mode=POSCTL)))
    assert sup.state is State.ARMING
    t = T0_S + 2 * DT_S
    sup.step(obs(t, telemetry(t, armed=True, mode=POSCTL)))
    assert sup.state is State.TAKEOFF
    for mode in (POSCTL, AUTO_TAKEOFF):  # the mode PX4 was in when armed, then its takeoff
        t += DT_S
        assert sup.step(obs(t, telemetry(t, armed=True, mode=mode))) == [], mode
    t += DT_S
    sup.step(obs(t, telemetry(t, armed=True, mode=POSCTL)))  # after AUTO.TAKEOFF: a pilot
    assert sup.failsafe == "pilot_takeover"


def test_offboard_refusal_retries_at_once_and_only_after_the_command_was_sent() -> None:
    h = Harness(make_mission(n_legs=1))
    h.px4.ignore.add("offboard")
    h.run_until(lambda h: h.sup.state is State.OFFBOARD_ENTRY)
    sup, t = h.sup, h.now_s
    assert sup.on_command_result("offboard", False, "DENIED", t) == []  # not sent yet
    h.run_until(lambda h: "offboard" in h.commands())
    t = h.now_s
    assert sup.on_command_result("offboard", False, "DENIED", t) == [
        Notify(Severity.WARNING, "OFFBOARD refused: DENIED; retry 2"), Command("offboard")]


def test_a_refused_land_is_left_to_the_escalation_timer() -> None:
    h = Harness(make_mission(n_legs=1))
    _leg(h)
    h.px4.ignore.add("land")
    h.obs_overrides["crashed"] = "boom"
    h.tick()
    assert h.sup.failsafe == "crashed" and h.commands()[-1] == "land"
    assert h.sup.on_command_result("land", False, "DENIED", h.now_s) == [
        Notify(Severity.CRITICAL, "land refused (DENIED); retrying")]
    # not the action in progress: ignored
    assert h.sup.on_command_result("hold", False, "DENIED", h.now_s) == []
