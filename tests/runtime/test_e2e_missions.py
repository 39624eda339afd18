"""Every example mission flies end to end: the app against the fake PX4 over real UDP on
127.0.0.1, on the virtual clock. Nominal, and with the vehicle SIH-like (drag 1/s) and a
hover-thrust estimate 10 % off either way. Plus: the flight log is complete and a run is
deterministic.

The mission list is a glob of missions/*.yaml, so a new example is flown automatically (names
with "sitl" are for a real PX4 SITL and are skipped).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from stt_offboard.flightlog.writer import SUMMARY_FILE, TICKS_FILE
from stt_offboard.runtime.app import TICK_COLUMNS, result_line

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted(p for p in (ROOT / "missions").glob("*.yaml") if "sitl" not in p.name)
# (drag_per_s, hover_thrust_error): the fake's defaults (PX4 SIH's vehicle: drag 1/s, a small
# climbing hover-thrust error), then SIH's drag with the hover thrust estimated 10 % high
# (a = 0 climbs) and 10 % low (a = 0 sinks)
VARIANTS: dict[str, tuple[float | None, float | None]] = {
    "nominal": (None, None), "drag_hover_high": (1.0, 0.1), "drag_hover_low": (1.0, -0.1)}
WALL_DEPENDENT = ("log", "tick_us_mean", "tick_us_p99")  # the only fields a rerun may change
AFTER_LAST_LEG_MODE = {"land": "AUTO.LAND", "hold": "AUTO.LOITER", "rtl": "AUTO.RTL"}


def test_examples_found() -> None:
    assert len(EXAMPLES) >= 5, EXAMPLES


def assert_log_complete(flight: Any) -> None:
    """summary.json is the result; one ticks.csv row per 20 ms tick from start to finish;
    every supervisor transition is an event, in order, at its time."""
    result, log = flight.result, flight.log
    path = Path(result["log"])
    assert (path / SUMMARY_FILE).is_file() and (path / TICKS_FILE).is_file()
    assert log.summary is not None
    expected = {k: v for k, v in result.items() if k != "truth"}  # added by sim, after
    assert set(log.summary) == set(expected)
    assert log.summary == json.loads(result_line(expected))
    assert log.columns == TICK_COLUMNS
    t = log.ticks["t_s"]
    start = log.events_of("start")[0]["t_s"]
    finish = log.events_of("finish")[-1]["t_s"]
    assert t[0] == pytest.approx(start, abs=0.02) and t[-1] == pytest.approx(finish, abs=1e-6)
    assert len(t) == pytest.approx((finish - start) * 50.0 + 1, abs=2)
    assert np.max(np.diff(t)) < 1.5 * 0.02  # no missing tick on the virtual clock
    logged = [(e["t_s"], e["previous"], e["state"]) for e in log.events_of("state")]
    sup = flight.app.run_state.supervisor
    assert logged == [(t_s, a.name, b.name) for t_s, a, b in sup.transitions]
    assert logged[-1][2] == "DONE"


@pytest.mark.slow
@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_mission_flies(path: Path, variant: str, e2e: Any, nominal: Any) -> None:
    drag, hover_error = VARIANTS[variant]
    if variant == "nominal":
        flight = nominal.get(path)  # shared with the failsafe tests (leg start times)
    else:
        flight = e2e.fly(path, drag_per_s=drag, hover_thrust_error=hover_error)
    r, m = flight.result, flight.app.mission
    assert r["success"], r["reason"]
    assert r["reached"] and len(r["legs"]) == len(m.legs_ned)
    for leg, res in zip(m.legs_ned, r["legs"], strict=True):
        assert res["reached"], res
        assert res["distance_at_t_c_m"] <= leg.task.target_radius_m
        assert res["t_reach_s"] is not None and res["t_reach_s"] <= leg.task.t_c_s
    assert r["collisions"] == 0 and r["tube_exits"] == 0
    assert r["failsafe"] is None and r["reason"] == "mission: landed"
    assert r["landed"]
    assert r["final_mode"] == AFTER_LAST_LEG_MODE[m.mission.after_last_leg]
    has_obstacles = bool(m.mission.obstacles.virtual or m.mission.obstacles.simulated)
    if has_obstacles:
        assert r["min_clearance_m"] is not None and r["min_clearance_m"] > 0.0
    assert r["loop_hz"] == pytest.approx(50.0, abs=0.1) and r["overruns"] == 0
    # ground truth from the fake: on the ground, in the mode we commanded, in the last T
    truth = r["truth"]
    assert truth["mode"] == r["final_mode"]
    assert truth["position_ned_m"][2] == pytest.approx(0.0, abs=0.05)
    last = m.legs_ned[-1].task
    xy = np.asarray(truth["position_ned_m"][:2]) - np.asarray(last.target_m[:2])
    assert float(np.linalg.norm(xy)) <= last.target_radius_m
    # streaming stopped with the after-last-leg command: the fake got no setpoint after it
    (t_land, _), = [c for c in flight.commands() if c[1] == m.mission.after_last_leg]
    assert flight.tap.setpoint_t_s and flight.tap.setpoints_after(t_land) == []
    assert flight.tap.rx["SET_POSITION_TARGET_LOCAL_NED"] == r["setpoints_sent"]
    assert_log_complete(flight)


@pytest.mark.slow
def test_same_seed_same_flight(e2e: Any, short_nominal: Any) -> None:
    """Two runs with one seed: the same result JSON except the wall-clock fields, and the
    same ticks.csv except tick_us (the tick's wall duration) and the same events except the
    kernel load time and the fake's OS-chosen port."""
    again = e2e.fly(e2e.SHORT)
    a, b = short_nominal.result, again.result
    assert a["log"] != b["log"]
    strip = lambda r: {k: v for k, v in r.items() if k not in WALL_DEPENDENT}  # noqa: E731
    assert strip(a) == strip(b)
    ta, tb = short_nominal.log.ticks, again.log.ticks
    assert len(ta["t_s"]) == len(tb["t_s"]) > 100
    for c in TICK_COLUMNS:
        if c != "tick_us":
            np.testing.assert_array_equal(ta[c], tb[c], err_msg=c)
    assert not np.array_equal(ta["tick_us"], tb["tick_us"])  # it is wall time, really

    def events(f: Any) -> list[dict[str, Any]]:
        out = []
        for e in f.log.events:
            e = dict(e)
            if e["kind"] == "kernels":
                e.pop("seconds"), e.pop("compiled"), e.pop("loaded")
            if e["kind"] == "start":
                e.pop("connect")
            out.append(e)
        return out

    assert events(short_nominal) == events(again)


def test_short_mission_is_short(short_nominal: Any) -> None:
    """The failsafe tests schedule faults from this run's leg start: check it is what they
    assume (mid-flight, a 6 s leg, the whole flight under 30 s of virtual time: the fake's
    takeoff and landing follow PX4's ramp and slow-down, docs/fake_px4.md)."""
    r = short_nominal.result
    assert r["success"] and r["min_clearance_m"] is None  # no obstacles: no clearance
    leg_start = short_nominal.leg_start_boot_s()
    assert 3.0 < leg_start < 14.0  # PX4-like takeoff: ramp, then MPC_TKO_SPEED (fake docs)
    finish = short_nominal.events("finish")[0]["t_s"] - short_nominal.boot_s
    assert finish < 30.0
    assert math.isclose(short_nominal.app.mission.legs_ned[0].task.t_c_s, 6.0)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["first_flight", "sitl_hover_s"])
def test_first_flight_missions_fly_through_sitls_dead_time(name: str, e2e: Any) -> None:
    """The missions meant for a first real or SITL flight, against the fake with the dead
    time PX4 SITL's closed loop fits (0.15 s, docs/fake_px4.md "Response delay") on top of
    SIH's drag and a hover thrust 10 % high. The command then oscillates as on SITL (its
    spread, 1.3 m/s², is 3.5x the delay-free flight's; SITL's 1.1): the missions must still
    succeed inside the tube."""
    path = ROOT / "missions" / f"{name}.yaml"
    flights = {d: e2e.fly(path, drag_per_s=1.0, hover_thrust_error=0.1, response_delay_s=d)
               for d in (0.0, 0.15)}
    spread = {}
    for d, flight in flights.items():
        r = flight.result
        assert r["success"], (d, r["reason"])
        assert r["tube_exits"] == 0 and r["collisions"] == 0 and r["failsafe"] is None
        ticks = flight.log.ticks
        leg = ticks["stream"] == 3.0
        assert np.nanmax(ticks["e1"][leg]) < 1.0
        accel = np.stack([ticks[f"accel_{a}_mps2"][leg] for a in "ne"])
        spread[d] = float(np.nanstd(accel, axis=1).max())
    assert spread[0.15] > 2.0 * spread[0.0], spread  # the dead time is felt
