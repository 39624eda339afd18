"""Link and autopilot faults end to end (docs/faults.md, Link and Autopilot): the app against
the fake PX4 over real UDP on the virtual clock, tests/runtime/data/short.yaml.

Each test names the trigger that fired, the action commanded, the reaction time (fault → first
command event, from the flight log; printed and tabled at the end of the module), the final mode
and landed state (the app's view and the fake's ground truth) and a complete log. Phase times
(takeoff, offboard entry, leg, landing) come from the session's nominal short.yaml run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fault_helpers import Reactions, common, in_leg, landed_in

REACTIONS = Reactions("link / autopilot fault reactions (virtual clock; fault → first command):")
reaction = REACTIONS.measure
reaction_table = REACTIONS.fixture()

TICK_S = 0.02


@pytest.fixture(scope="module")
def phases(short_nominal: Any) -> dict[str, float]:
    """Seconds since the fake booted at which each supervisor state began in the nominal run."""
    return {e["state"]: e["t_s"] - short_nominal.boot_s for e in short_nominal.events("state")}


def no_offboard_after(f: Any, t_s: float) -> None:
    """Nothing we sent after ``t_s`` asked for OFFBOARD or arming, and the fake never entered
    OFFBOARD after it (no automatic re-entry)."""
    names = [n for _, n in f.commands(after_s=t_s)]
    assert "offboard" not in names and "arm" not in names, names
    assert all(m != "OFFBOARD" for t, m in f.tap.modes if t > t_s + 0.1), f.tap.modes


def takeoff_failsafe(f: Any, trigger: str) -> None:
    """A failsafe in TAKEOFF: named in the result and the log, no setpoint ever streamed (so
    none after it), no leg, the log complete (summary, DONE last)."""
    r = f.result
    assert r["failsafe"] == trigger and not r["success"]
    (fin,) = f.events("finish")
    assert fin["failsafe"] == trigger and fin["success"] is False
    assert [e["stream"] for e in f.events("stream")] in ([], ["none"])
    assert f.tap.setpoint_t_s == [] and f.events("leg_start") == []
    assert f.log.summary is not None and f.log.summary["failsafe"] == trigger
    assert f.events("state")[-1]["state"] == "DONE"


def mission_ok(f: Any) -> None:
    r = f.result
    assert r["success"] and r["failsafe"] is None and r["reached"], r["reason"]
    assert r["collisions"] == 0 and r["tube_exits"] == 0
    assert f.log.summary is not None and f.log.summary["success"] is True
    assert f.events("state")[-1]["state"] == "DONE"
    landed_in(f, "AUTO.LAND")


# ====================================================================== link loss by phase
@pytest.mark.slow
def test_link_cut_half_a_second_in_the_leg_lands(e2e: Any, phases: dict[str, float]) -> None:
    """0.5 s is beyond pose_stale's 0.2 s: the design lands (the mission does not go on),
    commanded into the dead link and delivered by the command's retries once it is back."""
    at = round(phases["LEG"] + 1.0, 3)
    spec = f"link-cut@{at}+0.5"
    f = e2e.fly(e2e.SHORT, faults=[spec])
    t_fault = f.at(at)
    in_leg(f, t_fault)
    common(f, "pose_stale")
    ms = reaction(f, "pose_stale", spec, t_fault, "land")
    assert 200 <= ms <= 260
    no_offboard_after(f, t_fault)
    assert f.tap.first_mode_after(t_fault, "AUTO.LAND") >= t_fault + 0.5  # after the cut
    landed_in(f, "AUTO.LAND")


@pytest.mark.slow
def test_link_cut_during_takeoff_lands_once_back(e2e: Any, phases: dict[str, float]) -> None:
    """1.5 s cut 1 s into PX4's takeoff (still on the ground in its thrust ramp): pose_stale →
    land, into the dead link; when the link is back the vehicle is ON_GROUND but in
    AUTO.TAKEOFF, about to climb: that is not landed (a bug this test found: the run ended
    there, with PX4 taking off on its own), so land is commanded again and confirmed."""
    at = round(phases["TAKEOFF"] + 1.0, 3)
    spec = f"link-cut@{at}+1.5"
    f = e2e.fly(e2e.SHORT, faults=[spec])
    t_fault = f.at(at)
    assert f.state_t("TAKEOFF") < t_fault < f.state_t("FAILSAFE")
    takeoff_failsafe(f, "pose_stale")
    ms = reaction(f, "pose_stale", spec, t_fault, "land", "(TAKEOFF, on the ground)")
    assert 200 <= ms <= 260
    lands = [t for t, n in f.commands(after_s=t_fault) if n == "land"]
    assert len(lands) == 2 and lands[1] >= t_fault + 1.5  # re-sent once the link is back
    no_offboard_after(f, t_fault)
    assert f.tap.first_mode_after(t_fault, "AUTO.LAND") is not None
    landed_in(f, "AUTO.LAND")
    assert f.result["reason"] == "pose_stale: landed"


@pytest.mark.slow
def test_link_cut_during_offboard_entry_lands(e2e: Any, phases: dict[str, float]) -> None:
    """Cut while we stream hold_here before asking for OFFBOARD: no offboard command is ever
    sent, pose_stale → land (re-sent after the cut), the vehicle lands from PX4's Hold."""
    at = round(phases["OFFBOARD_ENTRY"] + 0.1, 3)
    spec = f"link-cut@{at}+1.5"
    f = e2e.fly(e2e.SHORT, faults=[spec])
    t_fault = f.at(at)
    assert f.state_t("OFFBOARD_ENTRY") < t_fault < f.state_t("FAILSAFE")
    common(f, "pose_stale")
    ms = reaction(f, "pose_stale", spec, t_fault, "land", "(OFFBOARD_ENTRY)")
    assert 200 <= ms <= 260
    assert "offboard" not in [n for _, n in f.commands()]
    assert all(m != "OFFBOARD" for _, m in f.tap.modes)
    no_offboard_after(f, t_fault)
    landed_in(f, "AUTO.LAND")


@pytest.mark.slow
def test_link_cut_during_landing_still_lands(e2e: Any, phases: dict[str, float]) -> None:
    """2 s cut 0.5 s into the final landing: no failsafe (LANDING checks none), PX4 goes on
    landing; land is re-sent when the link is back and the mission ends a success."""
    at = round(phases["LANDING"] + 0.5, 3)
    spec = f"link-cut@{at}+2"
    f = e2e.fly(e2e.SHORT, faults=[spec])
    t_fault = f.at(at)
    assert f.state_t("LANDING") < t_fault
    mission_ok(f)
    ms = reaction(f, "none (LANDING)", spec, t_fault, "land", "(re-sent after the cut)")
    assert 2000 <= ms <= 2000 + 1500 + 40  # back after 2 s, seen on the next HEARTBEAT (1 Hz)
    notes = [e["text"] for e in f.events("notify") if e["t_s"] > t_fault]
    assert any("link lost" in n for n in notes) and "link back" in notes
    no_offboard_after(f, t_fault)


# ====================================================================== degraded link
@pytest.mark.slow
def test_packet_loss_20_percent_in_the_leg_flies_the_mission(e2e: Any,
                                                            phases: dict[str, float]) -> None:
    """20 % loss both ways for the whole leg: the 50 Hz pose never goes 0.2 s stale, and the
    link stays up because link_loss counts any autopilot frame (1.5 s) and HEARTBEATs only over
    heartbeat_loss_s (3.5 s). With a HEARTBEAT-only 1.5 s age this seed's flight landed 5.0 s
    into the leg (two lost beats in a row: 4 % per beat). The mission succeeds."""
    at = round(phases["LEG"], 3)
    spec = f"packet-loss@{at}+6:percent=20"
    f = e2e.fly(e2e.SHORT, faults=[spec])
    mission_ok(f)
    sent, got = f.result["setpoints_sent"], f.fake.counters["rx_SET_POSITION_TARGET_LOCAL_NED"]
    assert got < 0.95 * sent  # the loss was real: about 20 % of the leg's setpoints lost
    assert f.result["pose_age_p99_ms"] < 200  # the pose itself stayed fresh
    REACTIONS.append(("none", "-", spec, 0.0, "(mission flown)"))


@pytest.mark.slow
def test_latency_100ms_both_ways_flies_the_mission(e2e: Any) -> None:
    """100 ms added each way for the whole flight (pose 100 ms old < pose_stale's 0.2 s;
    commands confirmed a round trip later): the mission succeeds."""
    spec = "latency@0:ms=100"
    f = e2e.fly(e2e.SHORT, faults=[spec])
    mission_ok(f)
    # (pose age is measured from receipt, so the 100 ms is invisible to pose_stale)
    (offboard,) = [t for t, n in f.commands() if n == "offboard"]
    t_ob = f.tap.first_mode_after(offboard, "OFFBOARD")
    assert t_ob is not None and t_ob - offboard >= 0.1  # the command took the 100 ms inbound
    REACTIONS.append(("none", "-", spec, 0.0, "(mission flown)"))


@pytest.mark.slow
def test_duplicated_and_reordered_datagrams_fly_the_mission(e2e: Any) -> None:
    """20 % of datagrams twice and 20 % held back 30 ms, both ways, whole flight: duplicate
    ACKs, HEARTBEATs and setpoints change nothing; the mission succeeds."""
    specs = ["duplicate@0:percent=20", "reorder@0:percent=20,ms=30"]
    f = e2e.fly(e2e.SHORT, faults=specs)
    mission_ok(f)
    sent = f.result["setpoints_sent"]
    got = f.fake.counters["rx_SET_POSITION_TARGET_LOCAL_NED"]
    assert 1.1 * sent < got < 1.3 * sent  # ~20 % of the setpoints reached PX4 twice
    REACTIONS.append(("none", "-", " + ".join(specs), 0.0, "(mission flown)"))


# ====================================================================== autopilot
@pytest.mark.slow
def test_px4_reboot_mid_leg_lands_and_never_rearms(e2e: Any, phases: dict[str, float]) -> None:
    """PX4 reboots 1 s into the leg (down 3 s; the vehicle falls to the ground there): pose_stale
    → land, into the dead link; it comes back disarmed in AUTO.LOITER with a new boot time. Its
    first frames (any kind: the link counts every autopilot frame) bring the land re-sent, which
    the disarmed PX4 takes (AUTO.LAND on the ground); the run ends 'landed' (disarmed), never
    arming or asking for OFFBOARD again."""
    at = round(phases["LEG"] + 1.0, 3)
    spec = f"reboot@{at}:down_s=3"
    f = e2e.fly(e2e.SHORT, faults=[spec])
    t_fault = f.at(at)
    in_leg(f, t_fault)
    common(f, "pose_stale")
    ms = reaction(f, "pose_stale", spec, t_fault, "land", "(into the silent PX4)")
    assert 200 <= ms <= 260
    assert f.fake.counters["reboots"] == 1 and f.fake.t_wire_s() < f.fake.t_boot_s() - at
    no_offboard_after(f, t_fault)
    assert f.state_t("DONE") >= t_fault + 3.0  # ended on what the rebooted PX4 said
    r = f.result
    assert r["reason"] == "pose_stale: landed" and r["landed"]
    # the run ends on the rebooted PX4's disarmed HEARTBEAT (AUTO.LOITER); the land re-sent on
    # its first frames takes effect after that (the fake's truth: AUTO.LAND, disarmed)
    assert r["final_mode"] == "AUTO.LOITER" and r["truth"]["mode"] == "AUTO.LAND"
    assert [n for _, n in f.commands(after_s=t_fault)] == ["land"] * len(f.commands(t_fault))
    assert r["truth"]["armed"] is False
    assert r["truth"]["position_ned_m"][2] == pytest.approx(0.0, abs=1e-6)


def _short_with_takeoff_timeout(tmp_path: Path, timeout_s: float) -> Path:
    """short.yaml with ``takeoff.timeout_s`` (default 30 s) shortened, to keep CI time down."""
    text = (Path(__file__).parent / "data" / "short.yaml").read_text()
    old = "takeoff:\n  altitude_m: 1.5\n"
    assert old in text
    out = tmp_path / "short_takeoff_timeout.yaml"
    out.write_text(text.replace(old, f"{old}  timeout_s: {timeout_s}\n"))
    return out


@pytest.mark.slow
def test_takeoff_never_completes_times_out_and_lands(e2e: Any, tmp_path: Path) -> None:
    """Takeoff accepted, the vehicle hangs ~0.3 m up: takeoff_timeout → land at the timeout."""
    path = _short_with_takeoff_timeout(tmp_path, 6.0)
    spec = "takeoff-stall@0"
    f = e2e.fly(path, faults=[spec])
    takeoff_failsafe(f, "takeoff_timeout")
    t_tko = f.state_t("TAKEOFF")
    (takeoff_cmd,) = [t for t, n in f.commands() if n == "takeoff"]
    ms = reaction(f, "takeoff_timeout", spec + " (timeout 6 s)", takeoff_cmd + 1e-9, "land",
                  "(from the takeoff command)")
    assert 6000 <= ms <= 6000 + 2 * TICK_S * 1e3 and t_tko <= takeoff_cmd
    assert f.events("leg_start") == [] and "offboard" not in [n for _, n in f.commands()]
    heights = -f.log.ticks["pos_d_m"]
    top = np.nanmax(heights[(f.log.ticks["t_s"] < f.state_t("FAILSAFE"))])
    assert 0.1 < top < 0.35, top  # it did climb, a little
    landed_in(f, "AUTO.LAND")


@pytest.mark.slow
def test_hold_refused_escalates_to_land(e2e: Any, phases: dict[str, float]) -> None:
    """An estimator reset (trigger estimator_reset, action hold) while PX4 refuses Hold
    (COMMAND_ACK DENIED): the failed result escalates hold → land at once, and it lands."""
    at = round(phases["LEG"] + 1.0, 3)
    specs = ["command-refused@0:command=hold", f"position-jump@{at}:offset_m=1/0/0"]
    f = e2e.fly(e2e.SHORT, faults=specs)
    t_fault = f.at(at)
    in_leg(f, t_fault)
    common(f, "estimator_reset")
    ms = reaction(f, "estimator_reset", " + ".join(specs), t_fault, "hold", "(refused)")
    assert ms <= 80
    cmds = f.commands(after_s=t_fault)
    assert [n for _, n in cmds] == ["hold", "land"]
    (hold_result,) = [e for e in f.events("command_result") if e["name"] == "hold"]
    assert hold_result["outcome"] != "accepted" and hold_result["result"] == 2  # DENIED
    esc_ms = (cmds[1][0] - hold_result["t_s"]) * 1e3
    assert 0 <= esc_ms <= TICK_S * 1e3 + 1e-6  # at once (the next tick at most)
    REACTIONS.append(("escalation", "land", "hold DENIED", esc_ms, "(refusal → land)"))
    assert f.fake.counters["cmd_refused"] == 1
    assert "AUTO.LOITER" not in [m for t, m in f.tap.modes if t > t_fault]
    no_offboard_after(f, t_fault)
    landed_in(f, "AUTO.LAND")
