"""Tests that kill the mutants tools/mutation.py left surviving in the fake PX4's
``_resolve_nav_mode`` (docs/testing.md): the failsafe delay at its exact end, the mode held
during the delay, and OFFBOARD with position / velocity setpoints and no position.

The Commander ticks here on a dyadic grid (1/64 s, physics 1/128 s, delay 1/16 s,
COM_OF_LOSS_T 1/2 s): every time sum is exact in binary, so a tick lands exactly on the
delay's end and the test can tell ``>=`` from ``>``. PX4 v1.16 references:
failsafe/framework.cpp (``updateDelay`` counts ``_current_delay`` down by the elapsed time
and the action is taken once it is 0, i.e. at elapsed == delay; while it is > 0 the action is
held back) and failsafe.cpp ``checkModeFallback`` (OFFBOARD whose setpoints need a local
position cannot run without one: RTL → Land → Descend at once, a mode fallback, no delay)."""

from __future__ import annotations

import pytest

from stt_offboard.fake_px4.autopilot import FakePx4Config
from stt_offboard.fake_px4.faults import parse_scenario
from stt_offboard.link import px4_modes as pm

STEP_S = 1 / 128  # the harness step: dyadic, so k·STEP_S is exact
TICK_S = 1 / 64  # commander_period_s
DELAY_S = 1 / 16  # failsafe_delay_s: four ticks
LOSS_S = 0.5  # COM_OF_LOSS_T
ACCEL_ONLY = 3135  # ignore position, velocity, yaw, yaw rate
VELOCITY_ONLY = 3527  # ignore position, acceleration, yaw, yaw rate
POSITION_ONLY = 3576  # ignore velocity, acceleration, yaw, yaw rate
T_SP_S = 2.5  # the last setpoint is sent here (on the tick grid)


def _exact(make_harness, monkeypatch, faults: list[dict[str, object]] | None = None):
    """A lock-step harness whose every step, tick and deadline is a dyadic time."""
    # the harness module's step (its run() reads the global DT_S)
    monkeypatch.setitem(make_harness.run.__globals__, "DT_S", STEP_S)
    cfg = FakePx4Config(commander_period_s=TICK_S, physics_max_dt_s=STEP_S,
                        failsafe_delay_s=DELAY_S, params={"COM_OF_LOSS_T": LOSS_S})
    h = make_harness(cfg, parse_scenario({"faults": faults or []}, "test.yaml"))
    h.boot_until_ready()
    return h


def _offboard_then_silence(h, mask: int) -> None:
    """Arm in OFFBOARD on a setpoint stream that stops at T_SP_S (the last one sent then)."""
    h.stream(16.0, mask)  # 1/16 s period: exact
    h.run(T_SP_S - 0.25 - h.t)
    assert h.set_mode(pm.OFFBOARD) == [0, 0] and h.arm() == 0
    h.run(T_SP_S - h.t)
    assert h.t == T_SP_S
    h.send_setpoint(mask)  # the last one, at exactly T_SP_S
    h.stream(None)
    assert h.fake.nav_mode == pm.OFFBOARD


def _mode_at(h, t_s: float) -> pm.Px4Mode:
    h.run(t_s - h.t)
    assert h.t == t_s
    return h.fake.nav_mode


def test_the_fallback_comes_at_the_tick_where_the_delay_has_exactly_elapsed(
        make_harness, monkeypatch) -> None:
    """framework.cpp: the delay ends when elapsed == delay (``_current_delay`` reaches 0)."""
    h = _exact(make_harness, monkeypatch)
    _offboard_then_silence(h, ACCEL_ONLY)
    lost = T_SP_S + LOSS_S  # the first tick where the setpoint is stale (strict <)
    assert _mode_at(h, lost - TICK_S) == pm.OFFBOARD
    assert not h.fake.offboard_available(lost) and h.fake.offboard_available(lost - TICK_S)
    assert _mode_at(h, lost + DELAY_S - TICK_S) == pm.OFFBOARD  # held during the delay
    assert _mode_at(h, lost + DELAY_S) == pm.POSCTL  # COM_OBL_RC_ACT 0, position valid
    assert h.fake.user_mode == pm.OFFBOARD


@pytest.mark.parametrize("mask", [VELOCITY_ONLY, POSITION_ONLY])
def test_offboard_needing_a_position_descends_at_once_without_one(
        make_harness, monkeypatch, mask: int) -> None:
    """checkModeFallback: OFFBOARD with position or velocity setpoints cannot run without a
    local position: Descend (shown as AUTO.LAND) at the first tick, not after the delay,
    though the setpoints are still fresh. The estimate is back and the setpoints are stale
    on the next tick: the vehicle keeps descending through the delay (OFFBOARD cannot run
    without its signal either, so it does not go back), then takes the COM_OBL_RC_ACT
    fallback (Position, the estimate being valid again)."""
    invalid_s = T_SP_S + LOSS_S - TICK_S  # a tick while the last setpoint is still fresh
    h = _exact(make_harness, monkeypatch, [
        {"kind": "estimator_invalid", "at_s": invalid_s, "duration_s": TICK_S}])
    _offboard_then_silence(h, mask)
    assert _mode_at(h, invalid_s - TICK_S) == pm.OFFBOARD
    assert _mode_at(h, invalid_s) == pm.AUTO_LAND
    assert h.fake.offboard_available(invalid_s) is False and not h.fake.position_valid
    for k in range(1, 4):  # position valid again, setpoint stale: the delay runs on
        assert _mode_at(h, invalid_s + k * TICK_S) == pm.AUTO_LAND, k
        assert h.fake.position_valid
    assert _mode_at(h, invalid_s + DELAY_S) == pm.POSCTL


def test_offboard_with_acceleration_setpoints_flies_on_without_a_position(
        make_harness, monkeypatch) -> None:
    """Acceleration setpoints need only the attitude (offboardCheck.cpp): no descend."""
    invalid_s = T_SP_S + LOSS_S - 4 * TICK_S
    h = _exact(make_harness, monkeypatch, [
        {"kind": "estimator_invalid", "at_s": invalid_s, "duration_s": 2 * TICK_S}])
    _offboard_then_silence(h, ACCEL_ONLY)
    assert _mode_at(h, invalid_s) == pm.OFFBOARD and not h.fake.position_valid
    assert _mode_at(h, invalid_s + TICK_S) == pm.OFFBOARD
