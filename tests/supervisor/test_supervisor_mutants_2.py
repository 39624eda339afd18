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

from stt_offboard.link.px4_modes import AUTO_LAND, AUTO_LOITER, OFFBOARD, POSCTL
from stt_offboard.mission.schema import Failsafe, Mission, Trigger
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
    h = Harness(make_mission(n_legs=1, **kw))  # type: ignore[arg-type]
    setup(h)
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
        h = Harness(m)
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
    assert sup.step(_no_hb(T0_S)) == []
    assert sup.step(_no_hb(T0_S + 4.0)) == [] and sup.state is State.IDLE
    acts = sup.step(_no_hb(T0_S + 4.0 + 1e-6))
    assert transcript(acts) == [*_done("IDLE", "no HEARTBEAT within 4.0 s", False),
                                "finish False [no HEARTBEAT within 4.0 s] None AUTO.LOITER "
                                "True"]


@pytest.mark.parametrize(("key", "value"), [("signal", "SIGINT"), ("crashed", "boom")])
def test_idle_aborts_on_a_signal_or_a_crash(key: str, value: str) -> None:
    sup = Supervisor(make_mission(n_legs=1))
    assert sup.step(_no_hb(T0_S)) == []
    acts = sup.step(_no_hb(T0_S + DT_S, **{key: value}))
    why = f"aborted before arming: {value}"
    assert transcript(acts) == [*_done("IDLE", why, False),
                                f"finish False [{why}] None AUTO.LOITER True"]


def test_idle_names_an_unknown_mode() -> None:
    sup = Supervisor(make_mission(n_legs=1))
    (note,) = sup.step(obs(T0_S, telemetry(T0_S, mode=None)))
    assert note == Notify(Severity.INFO, "IDLE -> PREFLIGHT: HEARTBEAT seen (mode None)")


# ------------------------------------------------------------------ link loss: the detail


def _link_fs(o_at: Callable[[Observation], Observation]) -> Notify:
    sup, o = in_leg(make_mission(n_legs=1))
    acts = sup.step(o_at(o))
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
    acts = sup.step(fresh_at(o, t))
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
    assert sup.step(fresh_at(o, t + timeout)) == []
    acts = sup.step(fresh_at(o, t + timeout + DT_S))
    assert acts == [Notify(Severity.CRITICAL, "hold not in HEARTBEAT within 3.0 s: escalating "
                           "hold -> land"), Command("land")]
    # then AUTO.LAND in a HEARTBEAT confirms the land
    o2 = fresh_at(o, t + timeout + 2 * DT_S)
    acts = sup.step(replace(o2, telemetry=replace(o2.telemetry, mode=AUTO_LAND)))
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
    assert sup.step(down) == [
        Notify(Severity.CRITICAL, "link lost: PX4's own failsafe flies")]
    assert sup.step(replace(down, now_s=t + 5.02)) == []
    back = fresh_at(o, t + 6.0)
    back = replace(back, telemetry=replace(back.telemetry, mode=POSCTL))
    assert sup.step(back) == [
        Notify(Severity.WARNING, "link back"),
        Notify(Severity.CRITICAL, "pilot in control (POSCTL): no more commands")]
    assert sup.state is State.FAILSAFE and sup.failsafe == "crashed"  # not renamed in FAILSAFE
    assert sup.step(fresh_at(back, t + 6.02)) == []
    acts = sup.step(replace(fresh_at(back, t + 6.04), signal="SIGTERM"))
    assert transcript(acts) == [
        *_done("FAILSAFE", "crashed: exit on SIGTERM", False),
        "finish False [crashed: exit on SIGTERM] crashed POSCTL False"]


def test_link_back_then_the_action_is_commanded_again() -> None:
    sup, t, o = _stale_obstacles()
    sup.step(replace(o, now_s=t + 5.0))
    back = fresh_at(o, t + 6.0)
    assert sup.step(back) == [Notify(Severity.WARNING, "link back"),
                              Notify(Severity.WARNING, "commanding hold"), Command("hold")]
    o3 = fresh_at(o, t + 6.02)
    acts = sup.step(replace(o3, telemetry=replace(o3.telemetry, mode=AUTO_LOITER)))
    assert transcript(acts) == [
        "INFO hold confirmed (AUTO.LOITER)",
        *_done("FAILSAFE", "obstacles_stale: hold confirmed", False),
        "finish False [obstacles_stale: hold confirmed] obstacles_stale AUTO.LOITER False"]


def test_a_confirmed_land_exits_on_a_signal_with_both_named() -> None:
    sup, t, o = _in_failsafe(crashed="boom")
    o2 = fresh_at(o, t + DT_S)
    o2 = replace(o2, telemetry=replace(o2.telemetry, mode=AUTO_LAND))
    assert sup.step(o2) == [Notify(Severity.INFO, "land confirmed (AUTO.LAND)")]
    acts = sup.step(replace(fresh_at(o2, t + 2 * DT_S), signal="SIGINT"))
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
    assert h.sup.failsafe == "pilot_takeover" and h.px4.mode == POSCTL != OFFBOARD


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
    h = Harness(make_mission(n_legs=3, stay_s=0.0))
    h.run_until(lambda h: False, max_s=200.0)
    lines = transcript(h.actions())[len(TO_LEG):]
    assert lines == [
        "INFO LEG -> LEG: leg 1 'L1' starts: in T of leg 0, which lies in S", "leg 1",
        "INFO LEG -> LEG: leg 2 'L2' starts: in T of leg 1, which lies in S", "leg 2",
        "stream none", "INFO LEG -> LANDING: last leg done: land", "cmd land",
        "INFO land confirmed (AUTO.LAND)", *_done("LANDING", "mission: landed", True),
        "finish True [mission: landed] None AUTO.LAND True"]
