"""Property tests (derandomized hypothesis) over random fault sequences and random inputs.

(a) ``Command("arm")`` only on a tick whose observation had a fresh HEARTBEAT, a valid mission,
    warm kernels and parameters read and not refused; never from a command result.
(b) once a failsafe fired (takeover included) no ``Stream`` other than ``none`` is emitted.
(c) the supervisor never raises; (d) at most one ``Finish``, and nothing after it.
"""

from __future__ import annotations

from dataclasses import replace

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from supervisor_sim import DT_S, T0_S, Harness, make_mission, obs

from stt_offboard.link.events import EstimatorFlags, LandedState
from stt_offboard.link.px4_modes import (
    AUTO_LAND,
    AUTO_LOITER,
    AUTO_RTL,
    AUTO_TAKEOFF,
    MANUAL,
    OFFBOARD,
    POSCTL,
    Px4Mode,
)
from stt_offboard.link.state import TelemetryState
from stt_offboard.supervisor import (
    Action,
    Command,
    Finish,
    Observation,
    Stream,
    Supervisor,
    TickHealth,
)

SETTINGS = settings(derandomize=True, deadline=None, max_examples=120,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
MODES: list[Px4Mode | None] = [AUTO_LOITER, AUTO_TAKEOFF, OFFBOARD, AUTO_LAND, AUTO_RTL, POSCTL,
                               MANUAL, None]
COMMANDS = ["arm", "takeoff", "offboard", "hold", "land", "rtl", "disarm", "params"]


class Checker:
    """Wraps a supervisor and checks the invariants on every call."""

    def __init__(self, sup: Supervisor) -> None:
        self.sup = sup
        self.failsafe_seen = False
        self.finished = False
        self.n_arm = 0

    def _check(self, acts: list[Action], o: Observation | None) -> None:
        if self.finished:
            assert acts == [], acts
        if self.failsafe_seen:
            assert all(a.kind == "none" for a in acts if isinstance(a, Stream)), acts
        for a in acts:
            if a == Command("arm"):
                self.n_arm += 1
                assert o is not None, "arm from a command result"
                assert o.telemetry.heartbeat_fresh(o.now_s, 1.5), o
                assert o.mission_valid and o.kernels_warm and o.params_ok is True, o
        if self.sup.failsafe is not None:
            streams = [a for a in acts if isinstance(a, Stream)]
            if not self.failsafe_seen and streams:
                assert streams[-1].kind == "none", acts
            self.failsafe_seen = True
        fins = [a for a in acts if isinstance(a, Finish)]
        assert len(fins) <= 1
        if fins:
            assert acts[-1] is fins[0]
            self.finished = True

    def step(self, o: Observation) -> list[Action]:
        acts = self.sup.step(o)
        self._check(acts, o)
        return acts

    def result(self, name: str, ok: bool, detail: str, now_s: float) -> list[Action]:
        acts = self.sup.on_command_result(name, ok, detail, now_s)
        self._check(acts, None)
        return acts


FAULTS = st.sampled_from([
    "hb_stop", "link_down", "pose_down", "ekf_reset", "mode", "battery", "signal", "crash",
    "tick", "obstacle_age", "overruns", "refuse", "ignore", "flags", "disarm", "inside", "stall",
])
FAULT_LIST = st.lists(st.tuples(st.floats(0.0, 25.0), FAULTS, st.integers(0, 2**31 - 1),
                                st.floats(0.0, 3.0)), min_size=1, max_size=8)


@SETTINGS
@given(faults=FAULT_LIST, n_legs=st.integers(1, 3), start_x=st.sampled_from([0.0, 3.0]),
       after=st.sampled_from(["land", "hold", "rtl"]))
def test_invariants_over_random_fault_sequences(
        faults: list[tuple[float, str, int, float]], n_legs: int, start_x: float,
        after: str) -> None:
    h = Harness(make_mission(n_legs=n_legs, start_x_m=start_x, after_last_leg=after))
    chk = Checker(h.sup)
    pending = sorted(faults)
    restores: list[tuple[float, str]] = []
    t_end = T0_S + 45.0
    marked = False
    while h.px4.now_s < t_end and not chk.finished:
        if chk.failsafe_seen and not marked:  # from here on PX4 must never re-enter OFFBOARD
            h.px4.reentered_offboard, marked = False, True
        now = h.px4.now_s - T0_S
        while pending and pending[0][0] <= now:
            _, kind, seed, dur = pending.pop(0)
            _apply(h, kind, seed, dur, restores)
        for t_r, kind in [r for r in restores if r[0] <= now]:
            restores.remove((t_r, kind))
            _restore(h, kind)
        o = h.observation()
        acts = chk.step(o)
        h.execute(acts)
        results, h.px4.results = h.px4.results, []
        for name, ok, detail in results:
            h.execute(chk.result(name, ok, detail, h.px4.now_s))
        h.px4.advance(DT_S)
    if chk.failsafe_seen:
        assert not h.px4.reentered_offboard


def _apply(h: Harness, kind: str, seed: int, dur: float,
           restores: list[tuple[float, str]]) -> None:
    px4, ov = h.px4, h.obs_overrides
    now = px4.now_s - T0_S
    if kind == "hb_stop":
        px4.heartbeat_period_s = 1e9
    elif kind == "link_down":
        px4.link_up = False
    elif kind == "pose_down":
        px4.pose_up = False
    elif kind == "ekf_reset":
        px4.ekf_resets += 1
    elif kind == "mode":
        mode = MODES[seed % (len(MODES) - 1)]
        assert mode is not None
        px4.mode, px4.intended_offboard = mode, bool(seed & 256)
    elif kind == "battery":
        px4.battery_pct = seed % 100
    elif kind == "signal":
        ov["signal"] = "SIGINT"
    elif kind == "crash":
        ov["crashed"] = "boom"
    elif kind == "tick":
        h.tick_health = TickHealth(bool(seed & 1), (seed % 7) * 0.1, (seed % 3) * 0.05,
                                   (seed % 5) * 0.1)
    elif kind == "obstacle_age":
        ov["obstacle_age_s"] = (seed % 10) * 0.1
    elif kind == "overruns":
        ov["loop_overruns_in_row"] = seed % 8
    elif kind == "refuse":
        px4.refuse.add(COMMANDS[seed % 7])
    elif kind == "ignore":
        px4.ignore.add(COMMANDS[seed % 7])
    elif kind == "flags":
        ov.update(kernels_warm=bool(seed & 1), mission_valid=bool(seed & 2),
                  params_ok=[None, False, True][seed % 3])
    elif kind == "disarm":
        px4.armed = False
    elif kind == "inside":
        ov.update(inside_start=bool(seed & 1), inside_target=bool(seed & 2),
                  transit_done=bool(seed & 4))
    elif kind == "stall":
        px4.advance(dur)  # the runtime did not tick for dur seconds
        return
    restores.append((now + dur, kind))


def _restore(h: Harness, kind: str) -> None:
    px4, ov = h.px4, h.obs_overrides
    if kind == "hb_stop":
        px4.heartbeat_period_s = 1.0
    elif kind == "link_down":
        px4.link_up = True
    elif kind == "pose_down":
        px4.pose_up = True
    elif kind == "tick":
        h.tick_health = None
    elif kind == "ignore":
        px4.ignore.clear()
    elif kind in ("obstacle_age", "overruns", "flags", "inside"):
        for key in ("obstacle_age_s", "loop_overruns_in_row", "kernels_warm", "mission_valid",
                    "params_ok", "inside_start", "inside_target", "transit_done"):
            ov.pop(key, None)


OPT_T = st.one_of(st.none(), st.floats(-3.0, 0.5))  # stamp offset from now (None: never)


@st.composite
def observations(draw: st.DrawFn, now_s: float) -> Observation:
    def stamp() -> float | None:
        off = draw(OPT_T)
        return None if off is None else now_s + off

    pos = draw(st.one_of(st.none(), st.tuples(*[st.floats(-10, 10)] * 3)))
    tel = TelemetryState(
        link_up=draw(st.booleans()), heartbeat_t_s=stamp(), armed=draw(st.booleans()),
        mode=draw(st.sampled_from(MODES)),
        landed_state=draw(st.sampled_from(list(LandedState))), landed_state_t_s=stamp(),
        pos_ned_m=pos, position_t_s=stamp(),
        battery_remaining_pct=draw(st.one_of(st.none(), st.integers(0, 100))),
        estimator_flags=EstimatorFlags(draw(st.integers(0, 4095))), estimator_t_s=stamp(),
        ekf_reset_count=draw(st.integers(0, 2)))
    tick = draw(st.one_of(st.none(), st.builds(
        TickHealth, st.booleans(), st.floats(0, 1), st.floats(0, 1), st.floats(0, 1))))
    return Observation(
        now_s=now_s, telemetry=tel, kernels_warm=draw(st.booleans()),
        mission_valid=draw(st.booleans()), params_ok=draw(st.sampled_from([None, False, True])),
        param_problems=draw(st.sampled_from([(), ("X=1",)])), inside_start=draw(st.booleans()),
        inside_target=draw(st.booleans()), transit_done=draw(st.booleans()), tick=tick,
        obstacle_age_s=draw(st.one_of(st.none(), st.floats(0, 1))),
        loop_overruns_in_row=draw(st.integers(0, 6)),
        signal=draw(st.sampled_from([None, None, None, "SIGINT"])),
        crashed=draw(st.sampled_from([None, None, None, "boom"])))


@settings(SETTINGS, max_examples=60)
@given(data=st.data(), n_legs=st.integers(0, 2))
def test_invariants_over_arbitrary_inputs(data: st.DataObject, n_legs: int) -> None:
    mission = make_mission(n_legs=n_legs) if n_legs else make_mission(n_legs=1).model_copy(
        update={"legs": []})
    chk = Checker(Supervisor(mission))
    now = T0_S
    for _ in range(data.draw(st.integers(1, 40))):
        now += data.draw(st.sampled_from([0.0, 0.02, 0.02, 0.5, 1.0, 4.0]))
        if data.draw(st.integers(0, 3)) == 0:
            chk.result(data.draw(st.sampled_from(COMMANDS)), data.draw(st.booleans()), "x", now)
        else:
            o = data.draw(observations(now))
            # half the time keep the gate open so deep states are reached
            if data.draw(st.booleans()):
                o = replace(o, kernels_warm=True, mission_valid=True, params_ok=True,
                            signal=None, crashed=None, telemetry=replace(
                                o.telemetry, link_up=True, heartbeat_t_s=now))
            chk.step(o)


def test_checker_can_fail() -> None:
    """The invariant checker itself catches each violation it exists for."""
    chk = Checker(Supervisor(make_mission()))
    with pytest.raises(AssertionError):
        chk._check([Command("arm")], None)
    with pytest.raises(AssertionError):
        chk._check([Command("arm")], obs(T0_S, kernels_warm=False))
    chk.sup.failsafe = "x"
    with pytest.raises(AssertionError):
        chk._check([Stream("none"), Stream("leg")], None)
    chk.failsafe_seen = True
    with pytest.raises(AssertionError):
        chk._check([Stream("hold_here")], None)
