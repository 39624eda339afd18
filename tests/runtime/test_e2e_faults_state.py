"""Issue 18 fault matrix, part A2, end to end: state faults (frozen and NaN/inf pose; pose loss
and NaN during takeoff, offboard entry and landing), obstacle faults (an obstacle appearing in
the tube, one faster than the profile's assumption, 1,000 at once), the app's own control loop
stalled for 500 ms, and the companion's wall clock stepping ±1 h.

Each flies tests/runtime/data/short.yaml against the fake PX4 over UDP on the virtual clock;
fault times come from the session's nominal flight (``short_nominal``), and every test checks
that its fault fell in the phase it targets. Reaction times (fault → first command event, from
the flight log) are printed and tabled at the end of the module (``pytest -s``); the table in
docs/faults.md quotes them. docs/supervisor.md says which trigger fires and what it commands.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import math
import time
from typing import Any

import numpy as np
import pytest
from fault_helpers import Reactions, common, holding, landed_in, state_at

from stt_offboard.fake_px4.autopilot import FakePx4

REACTIONS = Reactions("state / obstacle / app fault reactions (virtual clock; fault → command):")
reaction = REACTIONS.measure
reaction_table = REACTIONS.fixture()

INTO_LEG_S = 1.0
# ------------------------------------------------------------------ helpers
def state_boot_s(flight: Any, state: str) -> float:
    t = flight.state_t(state)
    assert t is not None, (state, flight.result["reason"])
    return float(t - flight.boot_s)


def streamed_commands_finite(flight: Any) -> None:
    """Every logged command is all finite or all NaN (no command that tick), and the fake
    never got a non-finite one."""
    t = flight.log.ticks
    acc = np.stack([t[c] for c in ("accel_n_mps2", "accel_e_mps2", "accel_d_mps2")], axis=1)
    fin = np.isfinite(acc)
    assert (fin.all(axis=1) | ~fin.any(axis=1)).all()
    assert fin.all(axis=1).sum() >= len(flight.tap.setpoint_t_s)
    assert flight.fake.counters["nonfinite_command"] == 0


@pytest.fixture(scope="module")
def at_leg(short_leg_start_boot_s: float) -> float:
    return round(short_leg_start_boot_s + INTO_LEG_S, 3)


# ====================================================================== state, in the leg
@pytest.mark.slow
def test_pose_freeze_in_leg_fires_pose_frozen_and_lands(e2e: Any, at_leg: float) -> None:
    """LOCAL_POSITION_NED keeps coming (fresh stamps, so pose_stale cannot see it) with the
    same position and velocity: pose_frozen after 0.3 s of bit-identical samples → land."""
    spec = f"pose-freeze@{at_leg}+2"
    f = e2e.fly(e2e.SHORT, faults=[spec])
    t_fault = f.at(at_leg)
    assert state_at(f, t_fault) == "LEG"
    assert f.fake.counters["fault_pose_freeze"] == 1
    common(f, "pose_frozen")
    ms = reaction(f, "pose_frozen", spec, t_fault, "land")
    thr = f.app.mission.mission.failsafe.pose_frozen.threshold
    assert thr * 1e3 <= ms <= thr * 1e3 + 2 * 20 + 20  # + the 50 Hz pose period, one tick
    # the stream itself stayed fresh all along: the frozen pose was not a stale one
    rows = f.log.ticks
    during = (rows["t_s"] >= t_fault) & (rows["t_s"] <= t_fault + ms / 1e3)
    assert during.sum() > 10 and (rows["pose_age_ms"][during] <= 40.0).all()
    landed_in(f, "AUTO.LAND")


@pytest.mark.slow
def test_pose_nan_in_leg_is_dropped_and_goes_stale(e2e: Any, at_leg: float) -> None:
    """NaN in every LOCAL_POSITION_NED field: each sample is dropped and counted at the link
    (never reaches the controller: the logged pose stays finite, every command finite), so the
    pose goes stale → pose_stale → land."""
    spec = f"pose-nan@{at_leg}+1:value=nan"
    f = e2e.fly(e2e.SHORT, faults=[spec])
    t_fault = f.at(at_leg)
    assert state_at(f, t_fault) == "LEG"
    common(f, "pose_stale")
    ms = reaction(f, "pose_stale", spec, t_fault, "land", "(samples dropped)")
    assert 200 <= ms <= 260
    assert f.result["drops"]["pose_rejected"] >= 40  # ~50 Hz for the second of the window
    rows = f.log.ticks
    pos = np.stack([rows[c] for c in ("pos_n_m", "pos_e_m", "pos_d_m")], axis=1)
    assert np.isfinite(pos[rows["t_s"] >= f.at(5.0)]).all()
    streamed_commands_finite(f)
    landed_in(f, "AUTO.LAND")


# ====================================================================== state, other phases
PHASES = {  # phase → (state the fault must fall in, seconds after that state's entry)
    "takeoff": ("TAKEOFF", 4.0),  # climbing (PX4's takeoff ramp idles ~3 s on the ground)
    "offboard_entry": ("OFFBOARD_ENTRY", 0.75),  # DO_SET_MODE OFFBOARD sent, not confirmed
}


@pytest.mark.slow
@pytest.mark.parametrize("fault", ["pose-stream-stop", "pose-nan:value=inf"])
@pytest.mark.parametrize("phase", list(PHASES))
def test_pose_loss_in_takeoff_and_offboard_entry_lands(e2e: Any, short_nominal: Any,
                                                        phase: str, fault: str) -> None:
    """Takeoff and offboard entry are flying states: pose_stale (0.2 s after the last good
    pose, which came up to one 50 Hz period before the fault) → land."""
    state, after_s = PHASES[phase]
    at = round(state_boot_s(short_nominal, state) + after_s, 3)
    kind, _, args = fault.partition(":")
    spec = f"{kind}@{at}+1" + (f":{args}" if args else "")
    f = e2e.fly(e2e.SHORT, faults=[spec])
    t_fault = f.at(at)
    assert state_at(f, t_fault) == state
    if kind == "pose-nan":
        assert f.result["drops"]["pose_rejected"] >= 10
    streamed_commands_finite(f)
    common(f, "pose_stale")
    ms = reaction(f, "pose_stale", f"{spec} [{phase}]", t_fault, "land")
    assert 200 - 20 <= ms <= 260
    landed_in(f, "AUTO.LAND")


@pytest.mark.slow
def test_pose_loss_and_nan_while_landing_px4_lands(e2e: Any, short_nominal: Any) -> None:
    """In LANDING PX4's own AUTO.LAND flies: no trigger is checked and nothing is streamed, so
    a pose stream stop (1 s) and then NaN poses (1 s) change nothing: no further command, the
    mission ends landed and successful."""
    t_land = state_boot_s(short_nominal, "LANDING")
    stop, nan = round(t_land + 1.0, 3), round(t_land + 2.5, 3)
    specs = [f"pose-stream-stop@{stop}+1", f"pose-nan@{nan}+1:value=nan"]
    f = e2e.fly(e2e.SHORT, faults=specs)
    assert state_at(f, f.at(stop)) == state_at(f, f.at(nan) + 1.0) == "LANDING"
    r = f.result
    assert r["success"] and r["failsafe"] is None, r["reason"]
    assert r["drops"]["pose_rejected"] >= 40
    t_fault = f.at(stop)
    assert f.commands(after_s=t_fault) == [] and f.tap.setpoints_after(t_fault) == []
    streamed_commands_finite(f)
    landed_in(f, "AUTO.LAND")
    for spec in specs:
        REACTIONS.append(("(none)", "—", f"{spec} [landing]", math.nan,
                          "PX4 lands on its own; mission succeeds"))


# ====================================================================== obstacles
def truth_clearance(flight: Any) -> float:
    c = flight.fake.truth_min_clearance_m
    assert math.isfinite(c)  # the fake measured it: obstacles were there while armed
    return float(c)


@pytest.mark.slow
def test_obstacle_appears_in_the_tube_and_the_tube_bends(e2e: Any, at_leg: float) -> None:
    """A 0.3 m ball appears 1 m ahead of the vehicle, inside its tube: the tube bends round it
    (vehicle mode, certified every tick) and the mission succeeds; the fake's truth clearance
    stays positive."""
    spec = f"obstacle-appear@{at_leg}:ahead_m=1.0,radius_m=0.3"
    f = e2e.fly(e2e.SHORT, faults=[spec])
    t_fault = f.at(at_leg)
    assert state_at(f, t_fault) == "LEG"
    assert f.fake.counters["obstacles_added"] == 1
    r = f.result
    assert r["success"] and r["failsafe"] is None and r["collisions"] == 0, r["reason"]
    assert r["certificate_violations"] == 0
    c = truth_clearance(f)
    assert c > 0.1
    rows = f.log.ticks
    seen = (rows["t_s"] > t_fault) & (rows["obstacles"] >= 1) & (rows["stream"] == 3)
    assert seen.sum() > 50  # the app tracked it for the rest of the leg
    REACTIONS.append(("(none)", "—", spec, math.nan,
                      f"tube bends, success; truth clearance {c:.3f} m"))


@pytest.mark.slow
def test_obstacle_faster_than_assumed_is_never_hit_without_a_failsafe(
        e2e: Any, at_leg: float) -> None:
    """A 0.3 m ball at 4 m/s (the quad profiles are tuned for ≤ 1 m/s obstacles, the tube's
    centre moves ≤ 1.5 m/s) aimed from the side at where the vehicle will be. What the design
    gives: the tube and funnel cannot outrun it, the vehicle leaves its tube → tube_exit → hold.
    The hold is commanded before any contact; PX4's Hold does not dodge, so the truth may
    still show contact afterwards (reported, not hidden)."""
    spec = f"obstacle-fast@{at_leg}:speed_mps=4,distance_m=5"
    f = e2e.fly(e2e.SHORT, faults=[spec])
    t_fault = f.at(at_leg)
    assert state_at(f, t_fault) == "LEG"
    trig = f.result["failsafe"]
    assert trig in ("tube_exit", "certificate"), f.result["reason"]
    common(f, trig)
    ms = reaction(f, trig, spec, t_fault, "hold")
    assert ms <= 1500  # the ball needs distance_m / speed_mps = 1.25 s to arrive
    t_cmd = t_fault + ms / 1e3
    hit = f.fake.truth_collision_t_s
    assert hit is None or hit > t_cmd, (hit, t_cmd)  # never a collision before a failsafe
    c = truth_clearance(f)
    note = (f"no contact (truth {c:.2f} m)" if hit is None
            else f"contact {(hit - t_cmd) * 1e3:.0f} ms after the hold (truth {c:.2f} m)")
    REACTIONS[-1] = (*REACTIONS[-1][:4], note)
    holding(f)


@pytest.mark.slow
def test_thousand_obstacles_at_once(e2e: Any, at_leg: float) -> None:
    """1,000 static 5 cm balls appear at once in a 40 × 40 × 10 m box round the leg (until
    0.5 s past t_c, to keep the landing cheap): the fake streams them in slices
    (obstacle_burst_max per step), the app tracks all 1,000 and its flight stack plans against
    the nearest K (T18); the mission succeeds clear of all of them."""
    spec = (f"obstacle-burst@{at_leg}+5.5:count=1000,radius_m=0.05,box_min_m=-20/-20/-10,"
            "box_max_m=20/20/0,seed=0")
    f = e2e.fly(e2e.SHORT, faults=[spec])
    t_fault = f.at(at_leg)
    assert state_at(f, t_fault) == "LEG" and state_at(f, t_fault + 5.5) == "LANDING"
    assert f.fake.counters["obstacles_added"] == 1000
    r = f.result
    assert r["success"] and r["failsafe"] is None and r["collisions"] == 0, r["reason"]
    rows = f.log.ticks
    leg = (rows["t_s"] > t_fault + 0.5) & (rows["stream"] == 3)
    assert leg.sum() > 100 and (rows["obstacles"][leg] == 1000).all()
    assert r["min_clearance_m"] is not None and r["min_clearance_m"] > 0.0
    c = truth_clearance(f)
    assert c > 0.0
    REACTIONS.append(("(none)", "—", "obstacle-burst count=1000", math.nan,
                      f"success; truth clearance {c:.3f} m"))


# ====================================================================== the app itself
def stall_control_once(monkeypatch: pytest.MonkeyPatch, at_s: float
                       ) -> tuple[dict[str, float], Any]:
    """Make the control task's first sleep at or after ``at_s`` (s since the app's start
    event) 0.5 s longer: a blocked loop on the virtual clock while the link and the fake run
    on. Returns (box, on_event hook); ``box["stall"]`` is the loop time the stall began."""
    real_sleep = asyncio.sleep
    box: dict[str, float] = {}

    async def stalling_sleep(delay: float, result: Any = None) -> Any:
        task = asyncio.current_task()
        now = asyncio.get_running_loop().time()
        if (task is not None and task.get_name() == "control" and "boot" in box
                and "stall" not in box and now >= box["boot"] + at_s):
            box["stall"] = now
            delay += 0.5
        return await real_sleep(delay, result)

    def hook(app: Any, t_s: float, kind: str, fields: dict[str, Any]) -> None:
        if kind == "start":
            box["boot"] = t_s

    monkeypatch.setattr(asyncio, "sleep", stalling_sleep)
    return box, hook


@pytest.mark.slow
def test_control_loop_stalled_500ms_holds(e2e: Any, at_leg: float,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    """The control task sleeps 0.5 s too long once (a blocked loop on the virtual clock; the
    link and the fake run on). Nothing resends our last setpoint during the stall (the fake's
    tap shows a 0.5 s gap). The stall counts as 25 missed ticks, so loop_overrun fires on the
    first tick after it, before any setpoint leaves: hold. (COM_OF_LOSS_T = 1 s is longer than
    the stall, so PX4's own offboard-loss failsafe does not fire: no AUTO.LOITER before ours.)"""
    box, hook = stall_control_once(monkeypatch, at_leg)
    f = e2e.fly(e2e.SHORT, on_event=hook)
    t_stall = box["stall"]
    assert state_at(f, t_stall) == "LEG"
    sp = np.asarray(f.tap.setpoint_t_s)
    before = sp[sp <= t_stall]
    assert before.size and not ((sp > t_stall) & (sp < t_stall + 0.5)).any()
    common(f, "loop_overrun")
    ms = reaction(f, "loop_overrun", "control task stalled 500 ms", t_stall, "hold",
                  f"(last setpoint {1e3 * (t_stall - before[-1]):.0f} ms before the stall)")
    assert 500 <= ms <= 500 + 2 * 20
    assert f.result["overruns"] >= 24  # 0.5 s / 20 ms, less the tick that ran late
    assert f.tap.first_mode_after(t_stall, "AUTO.LOITER") >= t_stall + ms / 1e3  # ours first
    holding(f)


@pytest.mark.slow
def test_control_loop_stalled_past_com_of_loss_t_px4_takes_over(
        e2e: Any, at_leg: float, tmp_path: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """The same 500 ms stall with COM_OF_LOSS_T = 0.3 s (a mission that expects it): nothing
    resends our last setpoint, so PX4's own offboard-loss failsafe (COM_OBL_RC_ACT 5: Hold)
    takes over within COM_OF_LOSS_T plus one tick of the last setpoint, before our loop wakes;
    when it does, it never streams again (no re-entry into OFFBOARD) and the vehicle holds."""
    mission = tmp_path / "short_of_loss_0p3.yaml"
    mission.write_text(e2e.SHORT.read_text().replace(
        "after_last_leg: land",
        "after_last_leg: land\nexpected_params:\n"
        "  values: {COM_OF_LOSS_T: 0.3, COM_OBL_RC_ACT: 5}"))
    box, hook = stall_control_once(monkeypatch, at_leg)
    f = e2e.fly(mission, on_event=hook)
    assert f.fake.params.get("COM_OF_LOSS_T") == pytest.approx(0.3)
    t_stall = box["stall"]
    assert state_at(f, t_stall) == "LEG"
    sp = np.asarray(f.tap.setpoint_t_s)
    last_sp = sp[sp <= t_stall][-1]
    t_px4 = f.tap.first_mode_after(last_sp, "AUTO.LOITER")
    assert t_px4 is not None
    took_over_ms = (t_px4 - last_sp) * 1e3
    assert 300 <= took_over_ms <= 300 + 60 + 20 + 20  # COM_OF_LOSS_T + PX4's 60+20 ms + a tick
    assert t_px4 < t_stall + 0.5  # PX4 had it before our loop woke up
    assert f.tap.setpoints_after(t_stall) == []  # never streamed again
    assert all(m != "OFFBOARD" for t, m in f.tap.modes if t > t_px4)
    assert f.result["failsafe"] in ("loop_overrun", "pilot_takeover"), f.result["reason"]
    REACTIONS.append(("PX4 offboard loss", "Hold", "control task stalled 500 ms, T=0.3 s",
                      took_over_ms, f"(after the last setpoint; ours: {f.result['failsafe']})"))
    holding(f)


@pytest.mark.slow
def test_wall_clock_jumps_change_nothing(e2e: Any, short_nominal: Any, at_leg: float,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """time.time, time.time_ns and datetime.now step +1 h 1 s into the leg and −1 h (to 1 h
    behind) 2 s later, as an NTP step would: every tick row (all loop-clock columns; tick_us
    is CPU time) and the outcome equal the nominal flight's with the same seed."""
    loop_box: dict[str, Any] = {}
    real_time, real_time_ns, real_dt = time.time, time.time_ns, dt.datetime

    def offset_s() -> float:
        loop, boot = loop_box.get("loop"), loop_box.get("boot")
        if loop is None or boot is None:
            return 0.0
        t = loop.time() - boot
        return 0.0 if t < at_leg else (3600.0 if t < at_leg + 2.0 else -3600.0)

    class SteppedDatetime(dt.datetime):
        @classmethod
        def now(cls, tz: Any = None) -> Any:  # type: ignore[override]
            return real_dt.now(tz) + dt.timedelta(seconds=offset_s())

    seen: set[float] = set()  # wall-clock offsets the fake's 250 Hz steps observed
    real_step = FakePx4.step

    def step(self: FakePx4, now_s: float) -> list[Any]:
        seen.add(round(time.time() - real_time()))
        return real_step(self, now_s)

    def hook(app: Any, t_s: float, kind: str, fields: dict[str, Any]) -> None:
        if kind == "start":
            loop_box["loop"], loop_box["boot"] = asyncio.get_running_loop(), t_s

    monkeypatch.setattr(FakePx4, "step", step)
    monkeypatch.setattr(time, "time", lambda: real_time() + offset_s())
    monkeypatch.setattr(time, "time_ns", lambda: real_time_ns() + int(offset_s() * 1e9))
    monkeypatch.setattr(dt, "datetime", SteppedDatetime)
    f = e2e.fly(e2e.SHORT, on_event=hook)
    assert seen == {0, 3600, -3600}  # the clock really stepped, both ways, mid-flight
    assert f.result["success"]
    n = short_nominal
    for key in ("success", "reason", "failsafe", "final_mode", "landed", "t_reach_s",
                "min_clearance_m", "setpoints_sent", "overruns", "truth"):
        assert f.result[key] == n.result[key], key
    a, b = f.log.ticks, n.log.ticks
    assert list(a) == list(b) and len(a["t_s"]) == len(b["t_s"]) > 500
    for col in a:
        if col == "tick_us":
            continue
        np.testing.assert_array_equal(a[col] - (f.boot_s if col == "t_s" else 0.0),
                                      b[col] - (n.boot_s if col == "t_s" else 0.0),
                                      err_msg=col)
    assert [(e["state"], round(e["t_s"] - f.boot_s, 9)) for e in f.events("state")] == [
        (e["state"], round(e["t_s"] - n.boot_s, 9)) for e in n.events("state")]
