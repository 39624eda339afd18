"""What the operator sees, pinned: the supervisor's Notify texts and severities, the failsafe
notice, the Outcome reason the JSON result carries, and that no action is dropped on the way.

Second file for tools/mutation.py's supervisor target (docs/testing.md): the first
(test_supervisor_mutants.py) pins the decisions; the survivors left were mostly messages and
lists built with ``out = ...`` where ``out += ...`` keeps an earlier Notify. Each flight here is
compared with its whole transcript (every action, in order), written out by hand from the
state table in docs/supervisor.md. Pure, virtual time.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import pytest
from supervisor_sim import DT_S, T0_S, Harness, fresh_at, in_leg, make_mission, obs, telemetry
from test_supervisor_mutants import CheckedHarness

from stt_offboard.link.events import LandedState
from stt_offboard.link.px4_modes import AUTO_LAND, AUTO_LOITER, AUTO_TAKEOFF, OFFBOARD, POSCTL
from stt_offboard.mission.schema import Ball, Failsafe, Mission, Trigger
from stt_offboard.supervisor import (
    Action,
    Command,
    Finish,
    Notify,
    Observation,
    StartLeg,
    State,
    Stream,
    Supervisor,
    SupervisorConfig,
    TickHealth,
)
from stt_offboard.supervisor.actions import Severity
from stt_offboard.supervisor.supervisor import _contains


def _line(a: Action) -> str:
    if isinstance(a, Notify):
        return f"{a.severity.name} {a.text}"
    if isinstance(a, Command):
        return f"cmd {a.name}"
    if isinstance(a, Stream):
        return f"stream {a.kind}"
    if isinstance(a, StartLeg):
        return f"leg {a.index}"
    assert isinstance(a, Finish)
    o = a.outcome
    return f"finish {o.success} [{o.reason}] {o.failsafe} {o.final_mode} {o.landed}"


def transcript(acts: list[Action]) -> list[str]:
    return [_line(a) for a in acts]


def _step(sup: Supervisor, o: Observation) -> list[Action]:
    """``sup.step(o)``, checking that each transition it made is stamped with ``o.now_s``."""
    n = len(sup.transitions)
    acts = sup.step(o)
    assert all(t == o.now_s for t, _, _ in sup.transitions[n:]), sup.transitions[n:]
    return acts


# ------------------------------------------------------------------ whole flights

PREFLIGHT = [
    "INFO IDLE -> PREFLIGHT: HEARTBEAT seen (mode AUTO.LOITER)",
    "INFO preflight ok",
    "INFO PREFLIGHT -> ARMING: preflight checks passed",
    "cmd arm",
]
TO_OFFBOARD = [
    *PREFLIGHT,
    "INFO ARMING -> TAKEOFF: armed (HEARTBEAT)",
    "cmd takeoff",
    "INFO TAKEOFF -> OFFBOARD_ENTRY: takeoff altitude reached",
    "stream hold_here",
    "cmd offboard",
]
TO_LEG = [
    *TO_OFFBOARD,
    "INFO OFFBOARD_ENTRY -> LEG: leg 0 'L0' starts: OFFBOARD confirmed inside S",
    "leg 0",
    "stream leg",
]


def _last_leg_done(action: str) -> list[str]:
    return [*TO_LEG,
            "INFO LEG -> STAY: leg 0 in T at t_c, staying 1.0 s",
            "stream none",
            f"INFO STAY -> LANDING: last leg done: {action}",
            f"cmd {action}"]


def _done(state: str, reason: str, success: bool) -> list[str]:
    sev, word = ("INFO", "success") if success else ("ERROR", "failure")
    return [f"INFO {state} -> DONE: {reason}", f"{sev} finished: {word}: {reason}"]


def _leg(h: Harness) -> None:
    h.run_until(lambda h: h.sup.state is State.LEG)


def _after(s: float, then: Callable[[Harness], None]) -> Callable[[Harness], None]:
    def f(h: Harness) -> None:
        end = h.now_s + s
        h.run_until(lambda h: h.now_s >= end - 1e-9, max_s=s + 1.0)
        then(h)
    return f


def _chain(*steps: Callable[[Harness], None]) -> Callable[[Harness], None]:
    def f(h: Harness) -> None:
        for s in steps:
            s(h)
    return f


def _set(**kw: object) -> Callable[[Harness], None]:
    def f(h: Harness) -> None:
        h.obs_overrides.update(kw)
    return f


def _px4(**kw: object) -> Callable[[Harness], None]:
    def f(h: Harness) -> None:
        for k, v in kw.items():
            setattr(h.px4, k, v)
    return f


def _refuse(name: str) -> Callable[[Harness], None]:
    return lambda h: h.px4.refuse_always.add(name)


def _ignore(name: str) -> Callable[[Harness], None]:
    return lambda h: h.px4.ignore.add(name)


def _landing(h: Harness) -> None:
    h.run_until(lambda h: h.sup.state is State.LANDING)


def _pilot_in_landing(h: Harness) -> None:
    _landing(h)
    h.px4.mode = POSCTL
    h.px4.ignore.add("land")
    h.px4.tel = replace(h.px4.tel, heartbeat_t_s=None)  # the next tick: no HEARTBEAT at all


def _already_armed(h: Harness) -> None:
    h.px4.armed = True
    h.px4.tel = replace(h.px4.tel, armed=True)


LINK_LOST = "CRITICAL link lost: PX4's own failsafe flies"
POSE_STALE = [
    "stream none",
    "CRITICAL failsafe pose_stale: no LOCAL_POSITION_NED for > 0.2 s -> land",
    "INFO LEG -> FAILSAFE: failsafe pose_stale",
    "cmd land",
]
PX4_HAS_IT = "link down for more than 120 s: PX4's own failsafe has the vehicle"

# (id, mission kw, setup, the whole transcript, the Finish line)
FLIGHTS: list[tuple[str, dict[str, object], Callable[[Harness], None], list[str], str]] = [
    ("happy", {}, lambda h: None,
     [*_last_leg_done("land"), "INFO land confirmed (AUTO.LAND)",
      *_done("LANDING", "mission: landed", True)],
     "finish True [mission: landed] None AUTO.LAND True"),
    ("after_last_leg_hold", {"after_last_leg": "hold"}, lambda h: None,
     [*_last_leg_done("hold"), "INFO hold confirmed (AUTO.LOITER)",
      *_done("LANDING", "mission: hold confirmed", True)],
     "finish True [mission: hold confirmed] None AUTO.LOITER False"),
    ("after_last_leg_rtl", {"after_last_leg": "rtl"}, lambda h: None,
     [*_last_leg_done("rtl"), "INFO rtl confirmed (AUTO.RTL)",
      *_done("LANDING", "mission: landed", True)],
     "finish True [mission: landed] None AUTO.RTL True"),
    ("sigint_after_land_confirmed", {}, _chain(_landing, _after(0.14, _set(signal="SIGINT"))),
     [*_last_leg_done("land"), "INFO land confirmed (AUTO.LAND)",
      *_done("LANDING", "mission: land confirmed, exit on SIGINT", True)],
     "finish True [mission: land confirmed, exit on SIGINT] None AUTO.LAND False"),
    ("arming_denied", {}, _refuse("arm"),
     [*PREFLIGHT, "CRITICAL arming denied: TEMPORARILY_REJECTED",
      *_done("ARMING", "arming denied: TEMPORARILY_REJECTED", False)],
     "finish False [arming denied: TEMPORARILY_REJECTED] None AUTO.LOITER True"),
    ("arming_timeout", {}, _ignore("arm"),
     [*PREFLIGHT, "CRITICAL not armed within 5.0 s",
      *_done("ARMING", "not armed within 5.0 s", False)],
     "finish False [not armed within 5.0 s] None AUTO.LOITER True"),
    ("sigterm_in_preflight", {}, _chain(_after(DT_S / 2, _set(signal="SIGTERM"))),
     ["INFO IDLE -> PREFLIGHT: HEARTBEAT seen (mode AUTO.LOITER)",
      *_done("PREFLIGHT", "aborted before arming: SIGTERM", False)],
     "finish False [aborted before arming: SIGTERM] None AUTO.LOITER True"),
    ("params_refused", {}, _set(params_ok=False, param_problems=("A", "B")),
     ["INFO IDLE -> PREFLIGHT: HEARTBEAT seen (mode AUTO.LOITER)",
      "CRITICAL parameters refused: A; B",
      *_done("PREFLIGHT", "parameters refused: A; B", False)],
     "finish False [parameters refused: A; B] None AUTO.LOITER True"),
    ("params_refused_without_a_list", {}, _set(params_ok=False),
     ["INFO IDLE -> PREFLIGHT: HEARTBEAT seen (mode AUTO.LOITER)",
      "CRITICAL parameters refused: mismatch",
      *_done("PREFLIGHT", "parameters refused: mismatch", False)],
     "finish False [parameters refused: mismatch] None AUTO.LOITER True"),
    ("already_armed", {}, _already_armed,
     ["INFO IDLE -> PREFLIGHT: HEARTBEAT seen (mode AUTO.LOITER)",
      *_done("PREFLIGHT", "vehicle already armed: not taking over an armed vehicle", False)],
     "finish False [vehicle already armed: not taking over an armed vehicle] None "
     "AUTO.LOITER True"),  # landed: on the ground, though armed
    ("preflight_timeout", {}, _set(kernels_warm=False),
     ["INFO IDLE -> PREFLIGHT: HEARTBEAT seen (mode AUTO.LOITER)",
      "INFO preflight waiting for: kernels",
      *_done("PREFLIGHT", "preflight timeout, still waiting for: kernels", False)],
     "finish False [preflight timeout, still waiting for: kernels] None AUTO.LOITER True"),
    ("offboard_refused", {}, _refuse("offboard"),
     [*TO_OFFBOARD,
      "WARNING OFFBOARD refused: TEMPORARILY_REJECTED; retry 2", "cmd offboard",
      "stream none",
      "WARNING failsafe offboard_refused: OFFBOARD refused: TEMPORARILY_REJECTED -> hold",
      "INFO OFFBOARD_ENTRY -> FAILSAFE: failsafe offboard_refused",
      "cmd hold",
      "INFO hold confirmed (AUTO.LOITER)",
      *_done("FAILSAFE", "offboard_refused: hold confirmed", False)],
     "finish False [offboard_refused: hold confirmed] offboard_refused AUTO.LOITER False"),
    ("offboard_never_confirmed", {}, _ignore("offboard"),
     [*TO_OFFBOARD,
      "WARNING OFFBOARD not in HEARTBEAT within 3.0 s; retry 2", "cmd offboard",
      "stream none",
      "WARNING failsafe offboard_refused: OFFBOARD not in HEARTBEAT within 3.0 s -> hold",
      "INFO OFFBOARD_ENTRY -> FAILSAFE: failsafe offboard_refused",
      "cmd hold",
      "INFO hold confirmed (AUTO.LOITER)",
      *_done("FAILSAFE", "offboard_refused: hold confirmed", False)],
     "finish False [offboard_refused: hold confirmed] offboard_refused AUTO.LOITER False"),
    ("takeoff_refused", {}, _refuse("takeoff"),
     [*PREFLIGHT, "INFO ARMING -> TAKEOFF: armed (HEARTBEAT)", "cmd takeoff",
      "stream none",
      "CRITICAL failsafe takeoff_refused: TEMPORARILY_REJECTED -> land",
      "INFO TAKEOFF -> FAILSAFE: failsafe takeoff_refused",
      "cmd land",
      *_done("FAILSAFE", "takeoff_refused: landed", False)],
     "finish False [takeoff_refused: landed] takeoff_refused AUTO.LOITER True"),
    ("takeoff_timeout", {"takeoff": {"altitude_m": 2.5, "timeout_s": 3.0}}, _ignore("takeoff"),
     [*PREFLIGHT, "INFO ARMING -> TAKEOFF: armed (HEARTBEAT)", "cmd takeoff",
      "stream none",
      "CRITICAL failsafe takeoff_timeout: not at 2.5 m within 3.0 s -> land",
      "INFO TAKEOFF -> FAILSAFE: failsafe takeoff_timeout",
      "cmd land",
      *_done("FAILSAFE", "takeoff_timeout: landed", False)],
     "finish False [takeoff_timeout: landed] takeoff_timeout AUTO.LOITER True"),
    ("sigint_in_leg", {}, _chain(_leg, _set(signal="SIGINT")),
     [*TO_LEG, "stream none",
      "WARNING failsafe signal: SIGINT received -> hold",
      "INFO LEG -> FAILSAFE: failsafe signal",
      "cmd hold",
      "INFO hold confirmed (AUTO.LOITER)",
      *_done("FAILSAFE", "signal SIGINT: hold confirmed", False)],
     "finish False [signal SIGINT: hold confirmed] signal AUTO.LOITER False"),
    ("crash_in_leg", {}, _chain(_leg, _set(crashed="boom")),
     [*TO_LEG, "stream none",
      "CRITICAL failsafe crashed: runtime task failed: boom -> land",
      "INFO LEG -> FAILSAFE: failsafe crashed",
      "cmd land",
      "INFO land confirmed (AUTO.LAND)",
      *_done("FAILSAFE", "crashed: landed", False)],
     "finish False [crashed: landed] crashed AUTO.LAND True"),
    ("disarmed_in_leg", {}, _chain(_leg, _px4(armed=False)),
     [*TO_LEG, "stream none",
      "CRITICAL failsafe disarmed: HEARTBEAT shows the vehicle disarmed",
      *_done("LEG", "vehicle disarmed in LEG", False)],
     "finish False [vehicle disarmed in LEG] disarmed OFFBOARD True"),
    ("takeover_then_sigint", {},
     _chain(_leg, _px4(mode=POSCTL, intended_offboard=False), _after(2.0, _set(signal="SIGINT"))),
     [*TO_LEG, "stream none",
      "CRITICAL failsafe pilot_takeover: mode changed to POSCTL by someone else (pilot, GCS or "
      "PX4 failsafe) -> no command (yield)",
      "INFO LEG -> FAILSAFE: failsafe pilot_takeover",
      *_done("FAILSAFE", "pilot_takeover: exit on SIGINT", False)],
     "finish False [pilot_takeover: exit on SIGINT] pilot_takeover POSCTL False"),
    ("pilot_in_landing", {}, _chain(_pilot_in_landing, _after(2.0, _set(signal="SIGINT"))),
     [*_last_leg_done("land"),
      LINK_LOST,  # the tick without a HEARTBEAT
      "WARNING link back",
      "CRITICAL pilot in control (POSCTL): no more commands",
      "INFO LANDING -> FAILSAFE: pilot took over during landing",
      *_done("FAILSAFE", "pilot_takeover: exit on SIGINT", False)],
     "finish False [pilot_takeover: exit on SIGINT] pilot_takeover POSCTL False"),
    ("heartbeats_stop", {}, _chain(_leg, _px4(heartbeat_period_s=1e9)),
     [*TO_LEG, "stream none",
      "CRITICAL failsafe link_loss: no HEARTBEAT for > 3.5 s (last 3.52 s ago; other frames "
      "0.00 s ago): the vehicle's mode is unknown -> land once the link is back",
      "INFO LEG -> FAILSAFE: failsafe link_loss",
      LINK_LOST,
      *_done("FAILSAFE", f"link_loss: {PX4_HAS_IT}", False)],
     f"finish False [link_loss: {PX4_HAS_IT}] link_loss OFFBOARD False"),
    ("link_lost_for_good", {}, _chain(_leg, _px4(link_up=False)),
     [*TO_LEG, *POSE_STALE, LINK_LOST,
      *_done("FAILSAFE", f"pose_stale: {PX4_HAS_IT}", False)],
     f"finish False [pose_stale: {PX4_HAS_IT}] pose_stale OFFBOARD False"),
    ("link_lost_then_back", {},
     _chain(_leg, _px4(link_up=False), _after(3.0, _px4(link_up=True))),
     [*TO_LEG, *POSE_STALE, LINK_LOST,
      "WARNING link back",
      "WARNING commanding land", "cmd land",  # the first one went into the dead link
      "INFO land confirmed (AUTO.LAND)",
      *_done("FAILSAFE", "pose_stale: landed", False)],
     "finish False [pose_stale: landed] pose_stale AUTO.LAND True"),
    ("sigterm_with_the_link_down", {},
     _chain(_leg, _px4(link_up=False), _after(3.0, _set(signal="SIGTERM"))),
     [*TO_LEG, *POSE_STALE, LINK_LOST,
      *_done("FAILSAFE", "pose_stale: SIGTERM with the link down", False)],
     "finish False [pose_stale: SIGTERM with the link down] pose_stale OFFBOARD False"),
]


@pytest.mark.parametrize(("kw", "setup", "expected", "finish"), [f[1:] for f in FLIGHTS],
                         ids=[f[0] for f in FLIGHTS])
def test_flight_transcript(kw: dict[str, object], setup: Callable[[Harness], None],
                           expected: list[str], finish: str) -> None:
    """Every action of the flight, in order: texts, severities, commands, streams, Finish."""
    h = CheckedHarness(make_mission(n_legs=1, **kw))  # type: ignore[arg-type]
    setup(h)  # CheckedHarness: each transition is stamped with the tick that made it
    h.run_until(lambda h: False, max_s=200.0)
    assert h.sup.state is State.DONE
    assert transcript(h.actions()) == [*expected, finish]


def test_two_legs_chained_and_via_transit() -> None:
    """Leg 1 starts in T of leg 0 when T ⊂ S; with a gap it flies TRANSIT first."""
    for start_x_gap, via in ((0.0, False), (3.0, True)):
        m = make_mission(n_legs=2, stay_s=0.0)
        if via:
            legs = list(m.legs)
            s1 = legs[1].start
            legs[1] = legs[1].model_copy(update={"start": s1.model_copy(
                update={"centre_m": (s1.centre_m[0] + start_x_gap, 0.0, 2.5)})})
            m = m.model_copy(update={"legs": legs})
        h = CheckedHarness(m)
        h.run_until(lambda h: False, max_s=200.0)
        tail = transcript(h.actions())[len(TO_LEG):]
        if via:
            assert tail[:4] == ["INFO LEG -> TRANSIT: leg 0 done, flying to S of leg 1",
                                "stream transit",
                                "INFO TRANSIT -> LEG: leg 1 'L1' starts: reached S",
                                "leg 1"], tail
            assert tail[4] == "stream leg", tail
        else:
            assert tail[:2] == ["INFO LEG -> LEG: leg 1 'L1' starts: in T of leg 0, which lies "
                                "in S", "leg 1"], tail
            assert tail[2] == "stream none", tail  # no second Stream("leg"): it streams already
        assert tail[-3:] == [*_done("LANDING", "mission: landed", True),
                             "finish True [mission: landed] None AUTO.LAND True"]


# ------------------------------------------------------------------ a new supervisor


def test_a_new_supervisor_shows_nothing_done_yet() -> None:
    """The runtime reads these before the first step (leg_index picks the S and T it tests
    the position against every tick, failsafe / state are logged on change)."""
    sup = Supervisor(make_mission(n_legs=2))
    assert sup.state is State.IDLE and sup.failsafe is None and sup.outcome is None
    assert sup.leg_index == 0 and sup.leg_t0_s is None
    assert sup.stream == "none" and sup.transitions == []


# ------------------------------------------------------------------ IDLE


def _no_hb(now_s: float, **kw: object) -> Observation:
    return obs(now_s, telemetry(now_s, heartbeat_t_s=None), **kw)


def test_idle_waits_for_the_first_heartbeat_until_the_connect_timeout() -> None:
    sup = Supervisor(make_mission(n_legs=1, connection={"connect_timeout_s": 4.0}))
    assert _step(sup, _no_hb(T0_S)) == []
    assert _step(sup, _no_hb(T0_S + 4.0)) == [] and sup.state is State.IDLE
    acts = _step(sup, _no_hb(T0_S + 4.0 + 1e-6))
    assert transcript(acts) == [*_done("IDLE", "no HEARTBEAT within 4.0 s", False),
                                "finish False [no HEARTBEAT within 4.0 s] None AUTO.LOITER "
                                "True"]


@pytest.mark.parametrize(("key", "value"), [("signal", "SIGINT"), ("crashed", "boom")])
def test_idle_aborts_on_a_signal_or_a_crash(key: str, value: str) -> None:
    sup = Supervisor(make_mission(n_legs=1))
    assert _step(sup, _no_hb(T0_S)) == []
    acts = _step(sup, _no_hb(T0_S + DT_S, **{key: value}))
    why = f"aborted before arming: {value}"
    assert transcript(acts) == [*_done("IDLE", why, False),
                                f"finish False [{why}] None AUTO.LOITER True"]


def test_idle_names_an_unknown_mode() -> None:
    sup = Supervisor(make_mission(n_legs=1))
    (note,) = _step(sup, obs(T0_S, telemetry(T0_S, mode=None)))
    assert note == Notify(Severity.INFO, "IDLE -> PREFLIGHT: HEARTBEAT seen (mode None)")


# ------------------------------------------------------------------ link loss: the detail


def _link_fs(o_at: Callable[[Observation], Observation]) -> Notify:
    sup, o = in_leg(make_mission(n_legs=1))
    acts = _step(sup, o_at(o))
    assert sup.failsafe == "link_loss" and acts[0] == Stream("none"), acts
    assert not [a for a in acts if isinstance(a, Command)], acts  # nothing into a dead link
    assert isinstance(acts[1], Notify)
    return acts[1]


def test_link_loss_detail_no_frames() -> None:
    def at(o: Observation) -> Observation:
        o2 = fresh_at(o, o.now_s + 2.0)
        t = o.now_s
        tel = replace(o2.telemetry, rx_t_s=t, heartbeat_t_s=t, position_t_s=t)
        return replace(o2, telemetry=tel)
    note = _link_fs(at)
    assert note == Notify(Severity.CRITICAL, "failsafe link_loss: no frame from the autopilot "
                          "for > 1.5 s (last 2.00 s ago) (also: pose_stale) -> land once the "
                          "link is back")


def test_link_loss_detail_link_down_without_any_frame() -> None:
    def at(o: Observation) -> Observation:
        tel = replace(o.telemetry, link_up=False, rx_t_s=None,
                      heartbeat_t_s=None, position_t_s=None)
        return replace(o, telemetry=tel)
    note = _link_fs(at)
    # pose_stale is named as well: no LOCAL_POSITION_NED either
    assert note.text == ("failsafe link_loss: no frame from the autopilot for > 1.5 s (last "
                         "never) (also: pose_stale) -> land once the link is back"), note


def test_link_loss_detail_frames_but_no_heartbeat() -> None:
    def at(o: Observation) -> Observation:
        t = o.now_s
        o2 = fresh_at(o, t + 4.0)
        return replace(o2, telemetry=replace(o2.telemetry, heartbeat_t_s=t, rx_t_s=t + 3.75))
    note = _link_fs(at)
    assert note.text == ("failsafe link_loss: no HEARTBEAT for > 3.5 s (last 4.00 s ago; other "
                         "frames 0.00 s ago): the vehicle's mode is unknown -> land once the "
                         "link is back"), note


def test_link_loss_detail_frames_but_never_a_heartbeat() -> None:
    def at(o: Observation) -> Observation:
        o2 = fresh_at(o, o.now_s + DT_S)
        return replace(o2, telemetry=replace(o2.telemetry, heartbeat_t_s=None,
                                             rx_t_s=o2.now_s - 0.25))
    note = _link_fs(at)
    assert note.text == ("failsafe link_loss: no HEARTBEAT for > 3.5 s (last never; other "
                         "frames 0.00 s ago): the vehicle's mode is unknown -> land once the "
                         "link is back"), note


# ------------------------------------------------------------------ the failsafe notice


def _mission_with(**triggers: Trigger) -> Mission:
    return make_mission(n_legs=1, failsafe=Failsafe(**triggers))  # type: ignore[arg-type]


@pytest.mark.parametrize(("mission_kw", "cfg", "override", "expected"), [
    # hold / rtl: a WARNING; land and "no command": CRITICAL
    ({}, SupervisorConfig(signal_action="rtl"), {"signal": "SIGTERM"},
     (Severity.WARNING, "failsafe signal: SIGTERM received -> rtl", "rtl")),
    ({}, SupervisorConfig(signal_action="land"), {"signal": "SIGTERM"},
     (Severity.CRITICAL, "failsafe signal: SIGTERM received -> land", "land")),
    # a crash is CRITICAL whatever the action
    ({}, SupervisorConfig(crash_action="hold"), {"crashed": "boom"},
     (Severity.CRITICAL, "failsafe crashed: runtime task failed: boom -> hold", "hold")),
    ({"obstacles_stale": Trigger(action="rtl", threshold=0.5)}, None, {"obstacle_age_s": 0.75},
     (Severity.WARNING, "failsafe obstacles_stale: obstacle report 0.750 s old (> 0.5 s) -> rtl",
      "rtl")),
    ({"loop_overrun": Trigger(action="land", threshold=3.0)}, None, {"loop_overruns_in_row": 4},
     (Severity.CRITICAL, "failsafe loop_overrun: 4 control loop overruns in a row (≥ 3) -> land",
      "land")),
])
def test_failsafe_notice_wording_and_severity(
        mission_kw: dict[str, Trigger], cfg: SupervisorConfig | None,
        override: dict[str, object], expected: tuple[Severity, str, str]) -> None:
    h = Harness(_mission_with(**mission_kw), cfg or SupervisorConfig())
    _leg(h)
    h.obs_overrides.update(override)
    acts = h.tick()
    sev, text, action = expected
    assert acts == [Stream("none"), Notify(sev, text),
                    Notify(Severity.INFO, f"LEG -> FAILSAFE: {text.split(':')[0]}"),
                    Command(action)]  # type: ignore[arg-type]


def test_link_loss_with_hold_is_critical_and_waits_for_the_link() -> None:
    # pose_stale (0.2 s) would fire first with the link down; raise it out of the way
    m = _mission_with(link_loss=Trigger(action="hold", threshold=1.5),
                      pose_stale=Trigger(action="land", threshold=10.0))
    h = Harness(m)
    _leg(h)
    h.px4.link_up = False
    h.run_until(lambda h: h.sup.failsafe is not None, max_s=5.0)
    acts = h.log[-1][2]
    assert h.sup.failsafe == "link_loss"
    assert acts[1] == Notify(Severity.CRITICAL, "failsafe link_loss: no frame from the autopilot "
                             "for > 1.5 s (last 1.52 s ago) -> hold once the link is back")
    assert not [a for a in acts if isinstance(a, Command)]


# ------------------------------------------------------------------ LANDING / FAILSAFE


def _in_failsafe(**cause: object) -> tuple[Supervisor, float, Observation]:
    """FAILSAFE from a leg on ``cause`` (kept in every later observation, as the runtime keeps
    its signal_name / crashed / obstacle age), the action commanded at t; PX4 stays in OFFBOARD
    (the action never shows unless a test says so)."""
    sup, o = in_leg(make_mission(n_legs=1))
    t = o.now_s + DT_S
    o = replace(o, **cause)  # type: ignore[arg-type]
    acts = _step(sup, fresh_at(o, t))
    assert isinstance(acts[-1], Command) and sup.state is State.FAILSAFE, acts
    return sup, t, o


def _stale_obstacles() -> tuple[Supervisor, float, Observation]:
    sup, t, o = _in_failsafe(obstacle_age_s=0.75)
    assert sup.failsafe == "obstacles_stale" and sup._closing is not None
    assert sup._closing.action == "hold"
    return sup, t, o


def test_an_unconfirmed_hold_escalates_to_land_with_its_reason() -> None:
    sup, t, o = _stale_obstacles()
    timeout = sup.mission.failsafe.escalation_timeout_s
    assert _step(sup, fresh_at(o, t + timeout)) == []
    acts = _step(sup, fresh_at(o, t + timeout + DT_S))
    assert acts == [Notify(Severity.CRITICAL, "hold not in HEARTBEAT within 3.0 s: escalating "
                           "hold -> land"), Command("land")]
    # then AUTO.LAND in a HEARTBEAT confirms the land
    o2 = fresh_at(o, t + timeout + 2 * DT_S)
    acts = _step(sup, replace(o2, telemetry=replace(o2.telemetry, mode=AUTO_LAND)))
    assert acts == [Notify(Severity.INFO, "land confirmed (AUTO.LAND)")]


def test_a_refused_hold_escalates_at_once() -> None:
    sup, t, _o = _stale_obstacles()
    assert sup.on_command_result("hold", False, "DENIED", t) == [
        Notify(Severity.CRITICAL, "hold refused: DENIED: escalating hold -> land"),
        Command("land")]


def test_link_notices_in_failsafe_then_pilot_takes_over() -> None:
    """Link lost, back, a pilot mode: each notice once, none dropped, then the exit."""
    sup, t, o = _in_failsafe(crashed="boom")
    assert sup.failsafe == "crashed"
    down = replace(o, now_s=t + 5.0)  # no frame for 5 s
    assert _step(sup, down) == [
        Notify(Severity.CRITICAL, "link lost: PX4's own failsafe flies")]
    assert _step(sup, replace(down, now_s=t + 5.02)) == []
    back = fresh_at(o, t + 6.0)
    back = replace(back, telemetry=replace(back.telemetry, mode=POSCTL))
    assert _step(sup, back) == [
        Notify(Severity.WARNING, "link back"),
        Notify(Severity.CRITICAL, "pilot in control (POSCTL): no more commands")]
    assert sup.state is State.FAILSAFE and sup.failsafe == "crashed"  # not renamed in FAILSAFE
    assert _step(sup, fresh_at(back, t + 6.02)) == []
    acts = _step(sup, replace(fresh_at(back, t + 6.04), signal="SIGTERM"))
    assert transcript(acts) == [
        *_done("FAILSAFE", "crashed: exit on SIGTERM", False),
        "finish False [crashed: exit on SIGTERM] crashed POSCTL False"]


def test_link_back_then_the_action_is_commanded_again() -> None:
    sup, t, o = _stale_obstacles()
    _step(sup, replace(o, now_s=t + 5.0))
    back = fresh_at(o, t + 6.0)
    assert _step(sup, back) == [Notify(Severity.WARNING, "link back"),
                              Notify(Severity.WARNING, "commanding hold"), Command("hold")]
    o3 = fresh_at(o, t + 6.02)
    acts = _step(sup, replace(o3, telemetry=replace(o3.telemetry, mode=AUTO_LOITER)))
    assert transcript(acts) == [
        "INFO hold confirmed (AUTO.LOITER)",
        *_done("FAILSAFE", "obstacles_stale: hold confirmed", False),
        "finish False [obstacles_stale: hold confirmed] obstacles_stale AUTO.LOITER False"]


def test_a_confirmed_land_exits_on_a_signal_with_both_named() -> None:
    sup, t, o = _in_failsafe(crashed="boom")
    o2 = fresh_at(o, t + DT_S)
    o2 = replace(o2, telemetry=replace(o2.telemetry, mode=AUTO_LAND))
    assert _step(sup, o2) == [Notify(Severity.INFO, "land confirmed (AUTO.LAND)")]
    acts = _step(sup, replace(fresh_at(o2, t + 2 * DT_S), signal="SIGINT"))
    why = "crashed: land confirmed, exit on SIGINT"
    assert transcript(acts) == [*_done("FAILSAFE", why, False),
                                f"finish False [{why}] crashed AUTO.LAND False"]


def test_a_pilot_in_landing_is_announced_before_the_transition() -> None:
    h = Harness(make_mission(n_legs=1))
    _landing(h)
    h.px4.mode = POSCTL
    h.px4.ignore.add("land")
    h.run_until(lambda h: h.sup.state is State.FAILSAFE, max_s=3.0)
    acts = h.log[-1][2] if h.log[-1][1] == "step" else []
    assert acts == [
        Notify(Severity.CRITICAL, "pilot in control (POSCTL): no more commands"),
        Notify(Severity.INFO, "LANDING -> FAILSAFE: pilot took over during landing")], acts
    assert h.sup.failsafe == "pilot_takeover"


# ------------------------------------------------------------------ per-flight memory


def test_a_certificate_failing_from_the_first_tick_counts_from_that_tick() -> None:
    """The failed-certificate clock starts at the first failing tick, even one before
    streaming; it fires (STREAMING only) as soon as OFFBOARD_ENTRY is entered."""
    h = Harness(make_mission(n_legs=1))
    h.tick_health = TickHealth(certificate_ok=False, tube_exit_m=0.0, outside_geofence_m=0.0,
                               pose_age_s=0.01)
    h.run_until(lambda h: h.sup.failsafe is not None)
    assert h.sup.failsafe == "certificate"
    assert h.sup.transitions[-1][1:] == (State.OFFBOARD_ENTRY, State.FAILSAFE)
    t, _, acts, _ = next(e for e in h.log if Stream("none") in e[2])
    note = acts[1]
    assert note == Notify(Severity.WARNING, f"failsafe certificate: tube certificate failed for "
                          f"{t - T0_S:.3f} s (> 0.5 s) -> hold")


def test_three_chained_legs_start_each_in_the_previous_target() -> None:
    """T_i ⊂ S_{i+1} for every i: each leg starts on the tick the previous one ends, no
    TRANSIT (the containment of legs 1 → 2 is checked, not only 0 → 1)."""
    h = CheckedHarness(make_mission(n_legs=3, stay_s=0.0))
    h.run_until(lambda h: False, max_s=200.0)
    lines = transcript(h.actions())[len(TO_LEG):]
    assert lines == [
        "INFO LEG -> LEG: leg 1 'L1' starts: in T of leg 0, which lies in S", "leg 1",
        "INFO LEG -> LEG: leg 2 'L2' starts: in T of leg 1, which lies in S", "leg 2",
        "stream none", "INFO LEG -> LANDING: last leg done: land", "cmd land",
        "INFO land confirmed (AUTO.LAND)", *_done("LANDING", "mission: landed", True),
        "finish True [mission: landed] None AUTO.LAND True"]


# ------------------------------------------------------------------ exact times, by hand

EPS_S = 1.0 / 64  # exact in binary: t + EPS_S - t == EPS_S for the times below


class Pure:
    """A supervisor stepped by hand at exact binary times, so a boundary holds to the bit.
    ``tel`` holds sticky telemetry overrides; every stamp is fresh at the step's time."""

    def __init__(self, mission: Mission | None = None, cfg: SupervisorConfig | None = None):
        self.sup = Supervisor(mission or make_mission(n_legs=1), cfg)
        self.tel: dict[str, object] = {}

    def at(self, t: float, tel: dict[str, object] | None = None, **kw: object) -> list[Action]:
        o = obs(t, telemetry(t, **{**self.tel, **(tel or {})}), **kw)
        return _step(self.sup, o)

    def to_takeoff(self, **arm_tel: object) -> None:
        """PREFLIGHT at 100, arm sent at 100.5, armed at 101 (TAKEOFF entered)."""
        self.at(100.0)
        assert self.at(100.5)[-1] == Command("arm")
        self.tel.update(armed=True, landed_state=LandedState.IN_AIR)
        assert self.at(101.0, arm_tel)[-1] == Command("takeoff")

    def to_offboard_sent(self) -> None:
        """At altitude at 101.5 (OFFBOARD_ENTRY), DO_SET_MODE OFFBOARD sent at 102."""
        self.to_takeoff()
        self.tel["pos_ned_m"] = (0.0, 0.0, -2.5)
        assert self.at(101.5)[-1] == Stream("hold_here")
        assert self.at(102.0) == [Command("offboard")]

    def to_transit(self) -> None:
        """OFFBOARD confirmed at 102.25 outside S: TRANSIT, leg 0 scheduled at 132.25."""
        self.to_offboard_sent()
        self.tel["mode"] = OFFBOARD
        assert self.at(102.25)[-1] == Stream("transit")
        assert self.sup.state is State.TRANSIT


def test_offboard_is_confirmed_by_a_heartbeat_stamped_at_the_command() -> None:
    p = Pure()
    p.to_offboard_sent()
    p.tel.update(mode=OFFBOARD, heartbeat_t_s=102.0)
    acts = p.at(102.25)
    assert transcript(acts) == ["INFO OFFBOARD_ENTRY -> TRANSIT: OFFBOARD confirmed, flying to S "
                                "of leg 0", "stream transit"]


def test_offboard_confirm_timeout_at_the_exact_second() -> None:
    p = Pure()
    p.to_offboard_sent()
    assert p.at(105.0) == []  # sent at 102, timeout 3 s
    assert p.at(105.0 + EPS_S) == [
        Notify(Severity.WARNING, "OFFBOARD not in HEARTBEAT within 3.0 s; retry 2"),
        Command("offboard")]


def test_transit_deadline_at_the_exact_margin() -> None:
    p = Pure()
    p.to_transit()
    assert p.at(142.25) == []  # scheduled 132.25, start_late_margin_s 10
    acts = p.at(142.25 + EPS_S)
    assert acts[1] == Notify(Severity.WARNING, "failsafe deadline_missed: leg 0 not started "
                             "10.02 s after schedule (> 10.0 s) -> hold")
    assert acts[-1] == Command("hold") and p.sup.failsafe == "deadline_missed"


@pytest.mark.parametrize("late_s", [10.0, 10.0 + EPS_S])
def test_a_leg_reached_late_starts_only_within_the_margin(late_s: float) -> None:
    p = Pure()
    p.to_transit()
    acts = p.at(132.25 + late_s, inside_start=True)
    if late_s == 10.0:
        assert transcript(acts) == ["INFO TRANSIT -> LEG: leg 0 'L0' starts: reached S", "leg 0",
                                    "stream leg"]
    else:
        assert acts[1] == Notify(Severity.WARNING, "failsafe deadline_missed: leg 0 would start "
                                 "10.02 s late (> 10.0 s) -> hold")
        assert p.sup.state is State.FAILSAFE


def test_outside_t_at_t_c_misses_the_deadline() -> None:
    p = Pure()
    p.to_transit()
    p.at(110.0, inside_start=True)  # leg 0 starts at 110, t_c 5 s
    assert p.at(115.0 - EPS_S) == []
    acts = p.at(115.0, inside_target=False)
    assert transcript(acts) == [
        "stream none",
        "WARNING failsafe deadline_missed: leg 0 at t_c = 5.0 s outside T -> hold",
        "INFO LEG -> FAILSAFE: failsafe deadline_missed", "cmd hold"]
    p.tel.update(mode=AUTO_LOITER)
    assert p.at(115.25)[0] == Notify(Severity.INFO, "hold confirmed (AUTO.LOITER)")


def test_the_next_leg_is_scheduled_after_the_stay() -> None:
    """Leg 1 is due at t0 + t_c + stay of leg 0 (not chained here: not in T at the end)."""
    p = Pure(make_mission(n_legs=2, stay_s=1.0))
    p.to_transit()
    p.at(110.0, inside_start=True)  # leg 0: t0 110, t_c 5, stay 1
    assert transcript(p.at(115.0, inside_target=True)) == [
        "INFO LEG -> STAY: leg 0 in T at t_c, staying 1.0 s"]
    assert transcript(p.at(116.0)) == ["INFO STAY -> TRANSIT: leg 0 done, flying to S of leg 1",
                                       "stream transit"]
    assert p.at(126.0) == []  # due at 116, margin 10 s
    acts = p.at(126.0 + EPS_S)
    assert acts[1] == Notify(Severity.WARNING, "failsafe deadline_missed: leg 1 not started "
                             "10.02 s after schedule (> 10.0 s) -> hold")


def test_takeoff_timeout_at_the_exact_second() -> None:
    p = Pure(make_mission(n_legs=1, takeoff={"altitude_m": 2.5, "timeout_s": 4.0}))
    p.to_takeoff()
    assert p.at(105.0) == []  # TAKEOFF entered at 101
    acts = p.at(105.0 + EPS_S)
    assert acts[1] == Notify(Severity.CRITICAL, "failsafe takeoff_timeout: not at 2.5 m within "
                             "4.0 s -> land")


@pytest.mark.parametrize(("z_up_m", "done"), [(2.25, True), (2.75, True), (2.25 - EPS_S, False)])
def test_takeoff_altitude_tolerance_is_inclusive(z_up_m: float, done: bool) -> None:
    p = Pure(cfg=SupervisorConfig(takeoff_alt_tolerance_m=0.25))
    p.to_takeoff()
    p.tel.update(pos_ned_m=(0.0, 0.0, -z_up_m))
    acts = p.at(101.5)
    assert (p.sup.state is State.OFFBOARD_ENTRY) is done, acts
    if done:
        assert acts[0] == Notify(Severity.INFO, "TAKEOFF -> OFFBOARD_ENTRY: takeoff altitude "
                                 "reached")


def test_armed_without_a_position_takeoff_ends_on_loiter_after_auto_takeoff() -> None:
    """No ground altitude (no LOCAL_POSITION_NED when armed): the altitude is not judged,
    PX4's AUTO.TAKEOFF → AUTO.LOITER ends the takeoff."""
    p = Pure()
    p.to_takeoff(pos_ned_m=None)
    p.tel.update(pos_ned_m=(0.0, 0.0, -2.5))  # at 2.5 m, but no ground reference
    assert p.at(101.5) == []
    p.tel["mode"] = AUTO_TAKEOFF
    assert p.at(102.0) == []
    p.tel["mode"] = AUTO_LOITER
    acts = p.at(102.5)
    assert transcript(acts) == ["INFO TAKEOFF -> OFFBOARD_ENTRY: AUTO.LOITER after AUTO.TAKEOFF",
                                "stream hold_here"]


def test_a_disarmed_heartbeat_stamped_at_the_arm_command_counts() -> None:
    p = Pure()
    p.to_takeoff()
    p.tel.update(armed=False, heartbeat_t_s=100.5)  # the arm command went out at 100.5
    acts = p.at(101.5)
    assert p.sup.failsafe == "disarmed", acts


def test_link_lost_exit_after_the_exact_time() -> None:
    p = Pure()
    p.to_transit()
    p.at(103.0, obstacle_age_s=0.75)  # obstacles_stale: hold
    assert p.sup.failsafe == "obstacles_stale"
    stale = telemetry(103.0, **p.tel)
    assert _step(p.sup, obs(150.0, stale)) == [
        Notify(Severity.CRITICAL, "link lost: PX4's own failsafe flies")]
    assert _step(p.sup, obs(270.0, stale)) == []  # down since 150, link_lost_exit_s 120
    acts = _step(p.sup, obs(270.0 + EPS_S, stale))
    why = f"obstacles_stale: {PX4_HAS_IT}"
    assert transcript(acts) == [*_done("FAILSAFE", why, False),
                                f"finish False [{why}] obstacles_stale OFFBOARD False"]


def test_a_late_offboard_refusal_in_a_leg_is_ignored() -> None:
    p = Pure()
    p.to_transit()
    p.at(110.0, inside_start=True)
    assert p.sup.state is State.LEG
    assert p.sup.on_command_result("offboard", False, "DENIED", 110.0) == []
    assert p.sup.state is State.LEG


def test_preflight_timeout_names_every_check_still_failing() -> None:
    sup = Supervisor(make_mission(n_legs=1), SupervisorConfig(preflight_timeout_s=5.0))
    _step(sup, obs(T0_S))
    _step(sup, obs(T0_S + 1.0, kernels_warm=False, mission_valid=False))
    acts = _step(sup, obs(T0_S + 6.0, kernels_warm=False, mission_valid=False))
    why = "preflight timeout, still waiting for: mission, kernels"
    assert transcript(acts) == [*_done("PREFLIGHT", why, False),
                                f"finish False [{why}] None AUTO.LOITER True"]


# ------------------------------------------------------------------ landed / confirmed stamps


def _closing_obs(o: Observation, t: float, **tel: object) -> Observation:
    """``o`` at ``t``, fresh, in the air unless ``tel`` says otherwise."""
    o2 = fresh_at(o, t)
    tel = {"landed_state": LandedState.IN_AIR, **tel}
    return replace(o2, telemetry=replace(o2.telemetry, **tel))  # type: ignore[arg-type]


@pytest.mark.parametrize(("tel", "landed"), [
    ({"armed": False}, True),  # disarmed in the air: landed (PX4 stopped the motors)
    ({"armed": False, "heartbeat_t_s": "entered"}, True),  # HEARTBEAT at the entry counts
    ({"landed_state": LandedState.ON_GROUND, "landed_state_t_s": "entered"}, True),
    ({"landed_state": LandedState.ON_GROUND, "landed_state_t_s": "before"}, False),  # old news
])
def test_landed_by_telemetry_from_the_failsafe_on(tel: dict[str, object], landed: bool) -> None:
    sup, t, o = _in_failsafe(crashed="boom")
    at = {"entered": t, "before": t - DT_S}
    kw = {k: at.get(v, v) if isinstance(v, str) else v for k, v in tel.items()}
    acts = _step(sup, _closing_obs(o, t + DT_S, **kw))
    if landed:
        assert transcript(acts)[:2] == _done("FAILSAFE", "crashed: landed", False), acts
    else:
        assert acts == [] and sup.state is State.FAILSAFE


def test_an_action_is_confirmed_by_a_heartbeat_stamped_at_the_command() -> None:
    sup, t, o = _in_failsafe(crashed="boom")
    acts = _step(sup, _closing_obs(o, t + DT_S, mode=AUTO_LAND, heartbeat_t_s=t))
    assert acts == [Notify(Severity.INFO, "land confirmed (AUTO.LAND)")]


def test_a_pilot_mode_stamped_at_the_failsafe_entry_takes_control() -> None:
    sup, t, o = _in_failsafe(obstacle_age_s=0.75)
    acts = _step(sup, _closing_obs(o, t + DT_S, mode=POSCTL, heartbeat_t_s=t))
    assert acts == [Notify(Severity.CRITICAL, "pilot in control (POSCTL): no more commands")]


def test_link_lost_and_a_signal_on_the_same_tick_keep_both() -> None:
    sup, t, o = _in_failsafe(obstacle_age_s=0.75)
    acts = _step(sup, replace(o, now_s=t + 5.0, signal="SIGTERM"))
    why = "obstacles_stale: SIGTERM with the link down"
    assert transcript(acts) == ["CRITICAL link lost: PX4's own failsafe flies",
                                *_done("FAILSAFE", why, False),
                                f"finish False [{why}] obstacles_stale OFFBOARD False"]


def test_a_pilot_and_a_signal_on_the_same_tick_keep_both() -> None:
    sup, t, o = _in_failsafe(obstacle_age_s=0.75)
    acts = _step(sup, replace(_closing_obs(o, t + DT_S, mode=POSCTL), signal="SIGTERM"))
    why = "obstacles_stale: exit on SIGTERM"
    assert transcript(acts) == ["CRITICAL pilot in control (POSCTL): no more commands",
                                *_done("FAILSAFE", why, False),
                                f"finish False [{why}] obstacles_stale POSCTL False"]


def test_a_refused_hold_escalates_and_the_land_is_then_confirmed() -> None:
    sup, t, o = _stale_obstacles()
    sup.on_command_result("hold", False, "DENIED", t)
    acts = _step(sup, _closing_obs(o, t + DT_S, mode=AUTO_LAND))
    assert acts == [Notify(Severity.INFO, "land confirmed (AUTO.LAND)")]


# ------------------------------------------------------------------ triggers' wording, guards


def test_link_down_with_a_pilot_mode_last_seen_is_link_loss() -> None:
    """With the link down the mode is unknown: not a takeover, a link loss."""
    sup, o = in_leg(make_mission(n_legs=1))
    t = o.now_s + 2.0
    _step(sup, replace(o, now_s=t, telemetry=replace(o.telemetry, mode=POSCTL)))
    assert sup.failsafe == "link_loss"


def test_estimator_reset_notice() -> None:
    sup, o = in_leg(make_mission(n_legs=1))
    o2 = _closing_obs(o, o.now_s + DT_S, ekf_reset_count=o.telemetry.ekf_reset_count + 2)
    acts = _step(sup, o2)
    assert acts[1] == Notify(Severity.WARNING, "failsafe estimator_reset: 2 estimator reset(s) "
                             "since offboard entry: local frame moved -> hold")


@pytest.mark.parametrize(("since_s", "fires"), [(103.75, False), (103.75 - EPS_S, True)])
def test_pose_frozen_after_the_exact_threshold(since_s: float, fires: bool) -> None:
    m = _mission_with(pose_frozen=Trigger(action="land", threshold=0.25))
    p = Pure(m)
    p.to_transit()
    p.tel["position_changed_t_s"] = since_s
    acts = p.at(104.0)
    if fires:
        assert acts[1] == Notify(Severity.CRITICAL, "failsafe pose_frozen: LOCAL_POSITION_NED "
                                 "position and velocity unchanged for 0.266 s (> 0.25 s): "
                                 "estimator stuck -> land")
    else:
        assert acts == [] and p.sup.failsafe is None


def test_a_transition_missing_from_the_table_is_refused() -> None:
    sup = Supervisor(make_mission(n_legs=1))
    with pytest.raises(RuntimeError, match=r"^supervisor: no transition IDLE → LEG$"):
        sup._go(State.LEG, T0_S, "test")
    assert sup._go(State.IDLE, T0_S, "stays") == [Notify(Severity.INFO, "IDLE -> IDLE: stays")]


def test_contains_is_ball_in_ball_with_the_boundary_included() -> None:
    s = Ball(centre_m=(4.25, 0.0, 2.5), radius_m=0.75)
    assert _contains(s, Ball(centre_m=(4.0, 0.0, 2.5), radius_m=0.5))  # touches inside
    assert not _contains(s, Ball(centre_m=(4.0, 0.0, 2.5), radius_m=0.5 + EPS_S))
    assert not _contains(s, Ball(centre_m=(4.5, 0.5, 2.5), radius_m=0.25))  # centre inside only
    assert not _contains(s, Ball(centre_m=(4.25, 0.0), radius_m=0.1))  # 2D in 3D: never


def test_preflight_notices_list_every_problem() -> None:
    sup = Supervisor(make_mission(n_legs=1))
    _step(sup, obs(T0_S))
    o = obs(T0_S + DT_S, telemetry(T0_S + DT_S, position_t_s=None), param_problems=("A", "B"))
    assert _step(sup, o) == [
        Notify(Severity.WARNING, "parameters: A; B"),
        Notify(Severity.INFO, "preflight waiting for: pose (LOCAL_POSITION_NED fresh, estimator "
                              "flags)")]


def test_every_other_failsafe_that_fired_is_named() -> None:
    sup, o = in_leg(make_mission(n_legs=1))
    acts = _step(sup, replace(fresh_at(o, o.now_s + DT_S), crashed="boom", signal="SIGINT",
                              obstacle_age_s=0.75))
    assert acts[1] == Notify(Severity.CRITICAL, "failsafe crashed: runtime task failed: boom "
                             "(also: signal, obstacles_stale) -> land")


def test_no_stream_after_a_failsafe() -> None:
    sup, _t, _o = _in_failsafe(signal="SIGINT")
    with pytest.raises(RuntimeError, match=r"^supervisor: stream 'leg' after failsafe signal$"):
        sup._set_stream("leg")
