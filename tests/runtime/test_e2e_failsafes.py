"""Each failsafe trigger end to end: a fault injected in the fake PX4 during the leg, the app
over real UDP on the virtual clock, the trigger that fired, the action commanded, the reaction
time (fault → command event, from the flight log), the final mode and landed state (the app's
view and the fake's ground truth) and a complete log.

Faults are scheduled 1 s into the leg of tests/runtime/data/short.yaml (its leg start is read
from a nominal run's events.jsonl), and every test checks that the fault really fell in the
leg. Reaction times are printed (``pytest -s``) and tabled at the end of the module.
docs/supervisor.md is the reference for which trigger fires and what it commands.
"""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fault_helpers import Reactions, common, holding, in_leg, landed_in

from stt_offboard.runtime.controller import MissionController

REACTIONS = Reactions("failsafe reaction times (virtual clock; fault → first command event):")
reaction = REACTIONS.measure
reaction_table = REACTIONS.fixture()

DATA = Path(__file__).resolve().parent / "data"
DENSE = Path(__file__).resolve().parents[2] / "missions" / "dense_60.yaml"
INTO_LEG_S = 1.0


def fault_at(leg_start_boot_s: float) -> float:
    return round(leg_start_boot_s + INTO_LEG_S, 3)


def failsafe_t(flight: Any) -> float:
    t = flight.state_t("FAILSAFE")
    assert t is not None, flight.result["reason"]
    return t


def stop_on(kind: str, text: str | None = None, after_s: float = 1.0,
            name: str = "SIGINT") -> Any:
    """An ``on_event`` hook: ``after_s`` after the first event of ``kind`` (whose text contains
    ``text``), request a stop as a signal would. No polling task (see conftest.fly)."""
    armed = {"done": False}

    def hook(app: Any, t_s: float, k: str, fields: dict[str, Any]) -> None:
        if armed["done"] or k != kind or (text is not None and text not in str(fields)):
            return
        armed["done"] = True
        asyncio.get_running_loop().call_later(after_s, app.request_stop, name)

    return hook


# ====================================================================== link
@pytest.mark.slow
def test_link_cut_2s_lands_and_never_reenters_offboard(e2e: Any,
                                                        short_leg_start_boot_s: float) -> None:
    """A 2 s cut: docs/supervisor.md: a total link loss shows first as pose_stale (0.2 s),
    then as link loss (1.5 s); land is commanded into the dead link and again when the link is
    back. PX4 (the fake) meanwhile falls back to Hold (COM_OBL_RC_ACT = 5) ~1.08 s after our
    last setpoint, and nothing ever puts it back into OFFBOARD."""
    at = fault_at(short_leg_start_boot_s)
    spec = f"link-cut@{at}+2"
    f = e2e.fly(e2e.SHORT, faults=[spec])
    t_fault = f.at(at)
    in_leg(f, t_fault)
    common(f, "pose_stale")
    ms = reaction(f, "pose_stale", spec, t_fault, "land", "(into the dead link)")
    assert 200 <= ms <= 260  # threshold 0.2 s + a 20 ms tick + the 50 Hz pose period
    notes = [e["text"] for e in f.events("notify") if e["t_s"] > t_fault]
    assert any("link lost" in n for n in notes) and any(n == "link back" for n in notes)
    lands = [t for t, n in f.commands(after_s=t_fault) if n == "land"]
    assert len(lands) >= 2 and lands[1] >= t_fault + 2.0  # re-commanded once the link is back
    assert f.tap.first_mode_after(t_fault, "AUTO.LOITER") is not None  # PX4's own failsafe
    landed_in(f, "AUTO.LAND")


@pytest.mark.slow
def test_link_cut_for_good_exits_on_signal_while_px4_holds(
        e2e: Any, short_leg_start_boot_s: float) -> None:
    """The link never comes back: the app cannot command anything and waits; a signal ends
    it at once ("signal with the link down"). The vehicle is in PX4's own failsafe: Hold."""
    at = fault_at(short_leg_start_boot_s)
    spec = f"link-cut@{at}"
    f = e2e.fly(e2e.SHORT, faults=[spec], on_event=stop_on("notify", "link lost"))
    t_fault = f.at(at)
    in_leg(f, t_fault)
    common(f, "pose_stale")
    reaction(f, "pose_stale", spec, t_fault, "land", "(never arrives; exit on SIGINT)")
    assert f.tap.commands == [c for c in f.tap.commands if c[0] < t_fault]  # nothing arrived
    r = f.result
    assert "SIGINT with the link down" in r["reason"]
    assert [e["name"] for e in f.events("signal")] == ["SIGINT"]
    assert r["truth"]["mode"] == "AUTO.LOITER" and r["truth"]["armed"]
    assert r["truth"]["position_ned_m"][2] < -0.5


# ====================================================================== pose / estimator
@pytest.mark.slow
def test_pose_stream_stop_lands(e2e: Any, short_leg_start_boot_s: float) -> None:
    at = fault_at(short_leg_start_boot_s)
    spec = f"pose-stream-stop@{at}+1"
    f = e2e.fly(e2e.SHORT, faults=[spec])
    t_fault = f.at(at)
    in_leg(f, t_fault)
    common(f, "pose_stale")
    ms = reaction(f, "pose_stale", spec, t_fault, "land")
    assert 200 <= ms <= 260
    landed_in(f, "AUTO.LAND")


@pytest.mark.slow
def test_position_jump_is_an_estimator_reset_and_holds(e2e: Any,
                                                       short_leg_start_boot_s: float) -> None:
    """The jump is seen as ODOMETRY.reset_counter + 1: estimator_reset (trigger 7) comes
    before geofence / tube_exit in the fixed order, whatever the jump did to the position."""
    at = fault_at(short_leg_start_boot_s)
    spec = f"position-jump@{at}:offset_m=1/0/0"
    f = e2e.fly(e2e.SHORT, faults=[spec])
    t_fault = f.at(at)
    in_leg(f, t_fault)
    common(f, "estimator_reset")
    ms = reaction(f, "estimator_reset", spec, t_fault, "hold")
    assert ms <= 80  # ODOMETRY at 30 Hz, then the next tick
    holding(f)


@pytest.mark.slow
def test_estimator_invalid_is_pose_stale(e2e: Any, short_leg_start_boot_s: float) -> None:
    """docs/supervisor.md has no in-flight trigger on estimator flags (they gate arming):
    an invalid estimate stops LOCAL_POSITION_NED (PX4 sends it only while xy is valid), so
    pose_stale fires, and lands."""
    at = fault_at(short_leg_start_boot_s)
    spec = f"estimator-invalid@{at}+2"
    f = e2e.fly(e2e.SHORT, faults=[spec])
    t_fault = f.at(at)
    in_leg(f, t_fault)
    common(f, "pose_stale")
    ms = reaction(f, "pose_stale", spec, t_fault, "land")
    assert 200 <= ms <= 260
    landed_in(f, "AUTO.LAND")


# ====================================================================== battery
@pytest.mark.slow
def test_battery_low_returns_home(e2e: Any, short_leg_start_boot_s: float) -> None:
    """battery_low → rtl (the mission default); RTL_RETURN_ALT 2 m keeps the return short.
    The vehicle lands at home."""
    at = fault_at(short_leg_start_boot_s)
    spec = f"battery-low@{at}:remaining_percent=12"
    f = e2e.fly(e2e.SHORT, faults=[spec], extra_params=[("RTL_RETURN_ALT", 2.0)])
    t_fault = f.at(at)
    in_leg(f, t_fault)
    common(f, "battery_low")
    ms = reaction(f, "battery_low", spec, t_fault, "rtl")
    assert ms <= 220  # SYS_STATUS at 5 Hz, then the next tick
    landed_in(f, "AUTO.RTL")
    assert np.linalg.norm(f.result["truth"]["position_ned_m"][:2]) < 0.3  # home


# ====================================================================== pilot
@pytest.mark.slow
def test_pilot_takeover_yields(e2e: Any, short_leg_start_boot_s: float) -> None:
    """The pilot flips to Position: never fight the pilot. No command after it, streaming
    stops on the tick that sees it (the fake receives no setpoint after that), the vehicle
    stays in POSCTL; the app exits on a signal (the pilot has RC here: no landing)."""
    at = fault_at(short_leg_start_boot_s)
    spec = f"pilot-mode-change@{at}"
    f = e2e.fly(e2e.SHORT, faults=[spec], on_event=stop_on("state", "FAILSAFE"))
    t_fault = f.at(at)
    in_leg(f, t_fault)
    common(f, "pilot_takeover")
    t_fs = failsafe_t(f)
    assert f.commands(after_s=t_fault) == []  # yield: nothing at all
    t_posctl = f.tap.first_mode_after(t_fault, "POSCTL")
    assert t_posctl is not None and t_posctl - t_fault < 0.03
    # seen on the next HEARTBEAT (1 Hz): the detection latency is PX4's HEARTBEAT period
    assert t_fs - t_posctl <= 1.0 + 0.04
    assert max(f.tap.setpoint_t_s) <= t_fs
    ms = (t_fs - t_fault) * 1e3
    REACTIONS.append(("pilot_takeover", "none", spec, ms, "(fault → streaming stopped; "
                                                         "no command by design)"))
    print(f"\npilot_takeover: {spec}: streaming stopped {ms:.0f} ms after the fault")
    r = f.result
    assert r["final_mode"] == "POSCTL" and r["truth"]["mode"] == "POSCTL"
    assert not r["landed"] and r["truth"]["armed"]
    assert r["reason"] == "pilot_takeover: exit on SIGINT"


# ====================================================================== refusals
@pytest.mark.slow
def test_arming_denied_aborts_on_the_ground(e2e: Any) -> None:
    spec = "arming-denied@0+100"
    f = e2e.fly(e2e.SHORT, faults=[spec])
    r = f.result
    assert not r["success"] and r["failsafe"] is None
    assert r["reason"].startswith("arming denied")
    assert [n for _, n in f.commands()] == ["arm"]
    assert not f.fake.armed and f.tap.modes == [(f.boot_s, "AUTO.LOITER")]
    assert f.tap.setpoint_t_s == [] and 22 not in [c for _, c in f.tap.commands]  # no takeoff
    assert r["truth"]["position_ned_m"][2] == pytest.approx(0.0, abs=1e-6)
    assert r["landed"] and f.log.summary is not None
    assert [e["state"] for e in f.events("state")] == ["PREFLIGHT", "ARMING", "DONE"]


@pytest.mark.slow
def test_offboard_denied_retries_once_then_holds(e2e: Any) -> None:
    spec = "offboard-denied@0+100"
    f = e2e.fly(e2e.SHORT, faults=[spec])
    common(f, "offboard_refused")
    assert [n for _, n in f.commands()] == ["arm", "takeoff", "offboard", "offboard", "hold"]
    t_refused = [e for e in f.events("command_result") if e["name"] == "offboard"][-1]["t_s"]
    ms = reaction(f, "offboard_refused", spec, t_refused, "hold", "(from the 2nd refusal)")
    assert ms <= 20
    assert f.events("leg_start") == []
    holding(f)


# ====================================================================== obstacles
@pytest.mark.slow
def test_obstacle_stream_stop_holds(e2e: Any, nominal: Any) -> None:
    """dense_60's 60 obstacles come from the fake as STT_OBSTACLE at 20 Hz; the stream stops
    (the new ``obstacle_stream_stop`` fault): obstacles_stale (0.5 s) → hold."""
    at = fault_at(nominal.get(DENSE).leg_start_boot_s())
    spec = f"obstacle-stream-stop@{at}"
    f = e2e.fly(DENSE, faults=[spec])
    t_fault = f.at(at)
    in_leg(f, t_fault)
    common(f, "obstacles_stale")
    ms = reaction(f, "obstacles_stale", spec, t_fault, "hold")
    assert 450 <= ms <= 560  # threshold 0.5 s after the last report (20 Hz), next tick
    assert f.fake.counters["obstacle_reports_suppressed"] > 0
    holding(f)


# ====================================================================== tube / geofence
def first_tick_where(flight: Any, mask: np.ndarray) -> float:
    t = flight.log.ticks["t_s"]
    assert mask.any()
    return float(t[np.argmax(mask)])


@pytest.mark.slow
def test_tube_exit_holds(e2e: Any) -> None:
    """fence.yaml on a fake whose hover-thrust estimate is 15 % high, with an airframe that
    can push down only 1 m/s²: the vehicle climbs out of the tube during the leg."""
    f = e2e.fly(DATA / "fence.yaml", hover_thrust_error=0.15)
    ticks = f.log.ticks
    thr = f.app.mission.mission.failsafe.tube_exit.threshold
    t_out = first_tick_where(f, np.nan_to_num(ticks["tube_exit_m"]) > thr)
    in_leg(f, t_out)
    common(f, "tube_exit")
    ms = reaction(f, "tube_exit", "hover_thrust_error=+0.15", t_out, "hold",
                  "(from the first tick > 0.3 m out)")
    assert ms <= 1e-6  # the same tick
    holding(f)


@pytest.mark.slow
def test_geofence_lands(e2e: Any) -> None:
    """fence_only.yaml: the same climb with tube_exit's threshold out of the way: the
    geofence's ceiling is crossed and its action (land, from the file's geofence block) runs."""
    f = e2e.fly(DATA / "fence_only.yaml", hover_thrust_error=0.15)
    fence = f.app.mission.geofence_ned
    pos = np.stack([f.log.ticks[c] for c in ("pos_n_m", "pos_e_m", "pos_d_m")], axis=1)
    flying_leg = f.log.ticks["leg"] >= 0  # (on the ground the vehicle is below the floor)
    outside = flying_leg & (np.any(pos < np.asarray(fence.lo_m), axis=1) | np.any(
        pos > np.asarray(fence.hi_m), axis=1))
    t_out = first_tick_where(f, outside)
    in_leg(f, t_out)
    common(f, "geofence")
    ms = reaction(f, "geofence", "hover_thrust_error=+0.15", t_out, "land",
                  "(from the first tick outside)")
    assert ms <= 1e-6
    landed_in(f, "AUTO.LAND")


# ====================================================================== our own failures
@pytest.mark.slow
def test_loop_overrun_holds(e2e: Any, short_leg_start_boot_s: float,
                            monkeypatch: pytest.MonkeyPatch) -> None:
    """The control task oversleeps by 30 ms per tick from 1 s into the leg (a starved CPU on
    the virtual clock: nothing else is slowed). The app's own deadline bookkeeping counts the
    late ticks; 5 in a row → loop_overrun → hold."""
    real_sleep = asyncio.sleep
    at = fault_at(short_leg_start_boot_s)
    box: dict[str, float] = {}

    async def stalling_sleep(delay: float, result: Any = None) -> Any:
        task = asyncio.current_task()
        now = asyncio.get_running_loop().time()
        if task is not None and task.get_name() == "control" and "boot" in box and (
                now >= box["boot"] + at):
            delay += 0.03
        return await real_sleep(delay, result)

    def hook(app: Any, t_s: float, kind: str, fields: dict[str, Any]) -> None:
        if kind == "start":
            box["boot"] = t_s  # the fake booted on this same tick (sim_mission)

    monkeypatch.setattr(asyncio, "sleep", stalling_sleep)
    f = e2e.fly(e2e.SHORT, on_event=hook)
    assert box["boot"] == f.boot_s
    t_fault = f.at(at)
    in_leg(f, t_fault)
    common(f, "loop_overrun")
    ms = reaction(f, "loop_overrun", "control task +30 ms per tick", t_fault, "hold")
    assert ms <= 5 * 50 + 20  # five 50 ms ticks
    assert f.result["overruns"] >= 5
    holding(f)


@pytest.mark.slow
def test_crashed_control_task_commands_land(e2e: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """MissionController.step raises once, 1 s into the leg: the TaskGroup ends, the app
    commands the supervisor's crash action (land), waits for AUTO.LAND, the result says crash
    and the log is complete."""
    original = MissionController.step
    box: dict[str, float] = {}

    def step(self: MissionController, *a: Any, **kw: Any) -> Any:
        out = original(self, *a, **kw)
        if "t" not in box and out.kind == "leg" and out.mission_t_s >= INTO_LEG_S:
            box["t"] = a[0]
            raise RuntimeError("injected controller fault")
        return out

    monkeypatch.setattr(MissionController, "step", step)
    f = e2e.fly(e2e.SHORT)
    t_fault = box["t"]
    in_leg(f, t_fault)
    r = f.result
    assert not r["success"]
    assert r["reason"] == "crash: RuntimeError: injected controller fault"
    crash_action = f.app.run_state.supervisor.config.crash_action
    assert crash_action == "land"
    ms = reaction(f, "crash (task)", "MissionController.step raises", t_fault, crash_action)
    assert ms <= 1e-6  # commanded from the failing tick's own exit path
    (crash,) = f.events("crash")
    (done,) = f.events("crash_action")
    assert crash["t_s"] == t_fault and done["action"] == "land" and done["confirmed"] is True
    assert f.tap.setpoints_after(t_fault) == []
    assert f.result["truth"]["mode"] == "AUTO.LAND" and r["final_mode"] == "AUTO.LAND"
    assert f.log.summary is not None and f.log.summary["reason"] == r["reason"]
