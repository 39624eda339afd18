"""What the fault-matrix modules (tests/runtime/test_e2e_failsafes.py, test_e2e_faults_*.py)
assert about a flight after a fault, written once: the reaction time (fault → first command
event, tabled per module and printed with ``pytest -s``; docs/faults.md quotes it), a failsafe
that stopped streaming for good, and the final state (the app's view and the fake's truth).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest


class Reactions(list[tuple[str, str, str, float, str]]):
    """(trigger, action, fault, ms, note) rows of one module; ``fixture()`` prints them at the
    end of the module."""

    def __init__(self, title: str) -> None:
        super().__init__()
        self.title = title

    def measure(self, flight: Any, trigger: str, fault: str, t_fault_s: float, action: str,
                note: str = "") -> float:
        """Fault → the first command event after it, which must be ``action``; tabled."""
        cmds = flight.commands(after_s=t_fault_s)
        assert cmds and cmds[0][1] == action, cmds
        ms = (cmds[0][0] - t_fault_s) * 1e3
        self.append((trigger, action, fault, ms, note))
        print(f"\n{trigger}: {fault}: {action} commanded {ms:.0f} ms after the fault {note}")
        return ms

    def fixture(self) -> Callable[[], Iterator[None]]:
        def reaction_table() -> Iterator[None]:
            yield
            if self:
                print(f"\n\n{self.title}")
                print(f"{'trigger':<18}{'action':<8}{'fault':<44}{'ms':>8}  note")
                for trig, act, fault, ms, note in self:
                    print(f"{trig:<18}{act:<8}{fault:<44}{ms:8.0f}  {note}")

        return pytest.fixture(scope="module", autouse=True)(reaction_table)


def in_leg(flight: Any, t_s: float) -> None:
    """``t_s`` (loop time) fell inside the leg: after its start, before its t_c."""
    (leg,) = flight.events("leg_start")
    t_c = flight.app.mission.legs_ned[leg["index"]].task.t_c_s
    assert leg["t_s"] <= t_s < leg["t_s"] + t_c, (t_s, leg)


def state_at(flight: Any, t_s: float) -> str:
    """The supervisor state at loop time ``t_s`` (from the log's state events)."""
    current = "IDLE"
    for e in flight.events("state"):
        if e["t_s"] > t_s:
            break
        current = e["state"]
    return current


def common(flight: Any, trigger: str) -> float:
    """The trigger in the result and the log; streaming stopped for good on the failsafe tick
    (no setpoint reached the fake after it); no OFFBOARD afterwards; the log complete (summary
    present, DONE last). Returns the failsafe's loop time."""
    r = flight.result
    assert r["failsafe"] == trigger and not r["success"], r["reason"]
    t_fs = flight.state_t("FAILSAFE")
    assert t_fs is not None, r["reason"]
    (fin,) = flight.events("finish")
    assert fin["failsafe"] == trigger and fin["success"] is False
    streamed = any(e["stream"] != "none" for e in flight.events("stream") if e["t_s"] < t_fs)
    after = [e["stream"] for e in flight.events("stream") if e["t_s"] >= t_fs]
    assert after == (["none"] if streamed else [])  # (in TAKEOFF nothing streamed yet)
    assert flight.tap.setpoints_after(t_fs + 1e-9) == []
    assert "offboard" not in [n for _, n in flight.commands(after_s=t_fs)]
    assert all(m != "OFFBOARD" for t, m in flight.tap.modes if t > t_fs + 0.1)
    assert flight.log.summary is not None and flight.log.summary["failsafe"] == trigger
    assert flight.events("state")[-1]["state"] == "DONE"
    return float(t_fs)


def landed_in(flight: Any, mode: str, *, armed: bool | None = None) -> None:
    """Landed in ``mode`` by the app's view and the fake's truth (on the ground; ``armed``, if
    given, the fake's armed state)."""
    r = flight.result
    assert r["final_mode"] == mode and r["landed"], r
    assert r["truth"]["mode"] == mode
    assert r["truth"]["position_ned_m"][2] == pytest.approx(0.0, abs=0.05)
    if armed is not None:
        assert r["truth"]["armed"] is armed


def holding(flight: Any) -> None:
    r = flight.result
    assert r["final_mode"] == "AUTO.LOITER" and not r["landed"], r
    assert r["truth"]["mode"] == "AUTO.LOITER" and r["truth"]["armed"]
    assert r["truth"]["position_ned_m"][2] < -0.5  # still in the air, holding
