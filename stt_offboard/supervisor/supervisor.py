"""The safety supervisor: a pure state machine, observations and command results in, actions out.

No clock reads, I/O or asyncio: the runtime calls ``step`` every control tick with an
``Observation`` (time is ``obs.now_s``) and ``on_command_result`` when a COMMAND_ACK (or its
timeout) resolves, and executes the returned actions in order. The state/transition table
and the failsafe trigger table are printed in docs/supervisor.md.

Rules it never breaks (property-tested in tests/supervisor):
- ``Command("arm")`` only on a tick whose observation had a fresh HEARTBEAT, a valid mission,
  warm kernels, parameters read and not refused, a valid pose and a disarmed vehicle.
- Once a failsafe fired (or the pilot took over) every later ``Stream`` is ``none``: PX4
  re-enters OFFBOARD by itself when setpoints resume (docs facts, PX4 v1.16 SITL).
- HEARTBEAT is the truth: an ACCEPTED ack confirms nothing, a failed one refuses.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

from stt_offboard.link.events import EstimatorFlags, LandedState
from stt_offboard.link.px4_modes import (
    AUTO_LAND,
    AUTO_LOITER,
    AUTO_MISSION,
    AUTO_RTL,
    AUTO_TAKEOFF,
    OFFBOARD,
    MainMode,
    Px4Mode,
)
from stt_offboard.link.state import TelemetryState, is_stale
from stt_offboard.mission.schema import Ball, Mission
from stt_offboard.supervisor.actions import (
    Action,
    Command,
    CommandName,
    Finish,
    Notify,
    Outcome,
    Severity,
    StartLeg,
    Stream,
    StreamKind,
)
from stt_offboard.supervisor.states import (
    FLYING,
    STREAMING,
    TRANSITIONS,
    Observation,
    State,
    SupervisorConfig,
)

__all__ = ["ACTION_MODES", "ESCALATION", "TRIGGER_ORDER", "Supervisor"]

# Estimator flags a local-position mission needs, and flags that make the estimate unusable.
POSE_REQUIRED_FLAGS = (
    EstimatorFlags.ATTITUDE
    | EstimatorFlags.VELOCITY_HORIZ
    | EstimatorFlags.POS_HORIZ_REL
    | EstimatorFlags.POS_VERT_ABS
)
# Not CONST_POS_MODE: PX4 v1.16's EKF2 sets it whenever the vehicle is at rest
# (ekf_helper.cpp, get_estimator_soln_status: fake_pos || valid_fake_pos || vehicle_at_rest),
# so on the ground it says nothing about the estimate; a fake-position EKF fails POS_HORIZ_REL
# (isLocalHorizontalPositionValid) instead. Seen on v1.16.0 SITL: preflight never passed.
POSE_BAD_FLAGS = EstimatorFlags.GPS_GLITCH | EstimatorFlags.ACCEL_ERROR

# HEARTBEAT modes that confirm a commanded action (RTL's descent may show as AUTO.LAND).
ACTION_MODES: dict[str, frozenset[Px4Mode]] = {
    "hold": frozenset({AUTO_LOITER}),
    "land": frozenset({AUTO_LAND}),
    "rtl": frozenset({AUTO_RTL, AUTO_LAND}),
}
# An action not confirmed within escalation_timeout_s (or refused) is replaced by this one.
ESCALATION: dict[str, str] = {"hold": "land", "rtl": "land", "land": "land"}
# Modes only a pilot (RC sticks / GCS user) selects: seeing one means someone else flies.
MANUAL_MAIN_MODES = frozenset({
    MainMode.MANUAL, MainMode.ALTCTL, MainMode.POSCTL, MainMode.ACRO, MainMode.STABILIZED,
    MainMode.RATTITUDE,
})


def _mode_name(mode: Px4Mode | None) -> str | None:
    return None if mode is None else mode.name


def _is_manual(mode: Px4Mode | None) -> bool:
    return mode is not None and mode.main in MANUAL_MAIN_MODES


def _contains(outer: Ball, inner: Ball) -> bool:
    """inner ⊂ outer (frame-free: both balls are in the mission file's frame)."""
    if len(outer.centre_m) != len(inner.centre_m):
        return False
    d = math.dist(outer.centre_m, inner.centre_m)
    return d + inner.radius_m <= outer.radius_m


@dataclass(slots=True)
class _Closing:
    """The action being carried out in LANDING / FAILSAFE (None: we command nothing)."""

    action: str | None
    success: bool  # the run's outcome if this closes normally (after_last_leg: True)
    entered_t_s: float
    commanded_t_s: float | None = None  # None: not sent yet (link down)
    confirmed: bool = False
    attempts: int = 0
    pilot: bool = False  # someone else is in control: never command again
    link_down_noted: bool = False
    link_down_since_s: float | None = None


Check = Callable[["Supervisor", Observation], str | None]


class Supervisor:
    """One flight: IDLE → PREFLIGHT → ARMING → TAKEOFF → OFFBOARD_ENTRY → [TRANSIT] → LEG
    (→ STAY) … → LANDING → DONE, or FAILSAFE → DONE. See docs/supervisor.md."""

    def __init__(self, mission: Mission, config: SupervisorConfig | None = None) -> None:
        self.mission = mission
        self.config = config or SupervisorConfig()
        self.state = State.IDLE
        self.failsafe: str | None = None
        self.leg_index = 0
        self.leg_t0_s: float | None = None
        self.outcome: Outcome | None = None
        self.stream: StreamKind = "none"
        self.transitions: list[tuple[float, State, State]] = []  # (now_s, from, to)
        self._t_state_s: float | None = None  # when the current state was entered
        self._last_tel = TelemetryState()
        self._waiting: tuple[str, ...] | None = None  # preflight checks last reported
        self._battery_warned = False
        self._params_warned = False
        self._arm_sent_t_s = 0.0
        self._z_ground_m: float | None = None
        self._ekf_baseline = 0
        self._mode_at_arm: Px4Mode | None = None
        self._takeoff_seen = False
        self._stream_t_s = 0.0
        self._offboard_t_s: float | None = None  # last DO_SET_MODE OFFBOARD sent
        self._offboard_attempts = 0
        self._offboard_failed = False  # the current attempt already got its refusal
        self._scheduled_start_s = 0.0  # of the leg we are flying to / flying
        self._cert_false_since_s: float | None = None
        self._closing: _Closing | None = None
        self._chain_ok = [
            _contains(mission.legs[i + 1].start, mission.legs[i].target)
            for i in range(len(mission.legs) - 1)
        ]

    # ----------------------------------------------------------------- public entry points

    def step(self, obs: Observation) -> list[Action]:
        """One control tick: the actions to execute now, in order."""
        self._last_tel = obs.telemetry
        if self.state is State.DONE:
            return []
        if self._t_state_s is None:
            self._t_state_s = obs.now_s
        self._track(obs)
        if self.state in FLYING:
            fired = self._fired_triggers(obs)
            if fired:
                return self._trigger(fired, obs)
        handler = _HANDLERS[self.state]
        return handler(self, obs)

    def on_command_result(self, name: str, ok: bool, detail: str, now_s: float) -> list[Action]:
        """A command resolved (final COMMAND_ACK, or no ACK after the retries: ok=False).

        ACCEPTED confirms nothing (HEARTBEAT does); a refusal may abort, retry or escalate.
        Results for commands this state is not waiting for are ignored.
        """
        if self.state is State.DONE or ok:
            return []
        if name == "params":
            return [Notify(Severity.WARNING, f"parameter read failed: {detail}")]
        if self.state is State.ARMING and name == "arm":
            return [Notify(Severity.CRITICAL, f"arming denied: {detail}"),
                    *self._finish(False, f"arming denied: {detail}", now_s)]
        if self.state is State.TAKEOFF and name == "takeoff":
            return self._enter_failsafe(
                "takeoff_refused", self.config.takeoff_failure_action, detail, now_s, link_up=True)
        if self.state is State.OFFBOARD_ENTRY and name == "offboard":
            if self._offboard_t_s is None or self._offboard_failed:
                return []
            self._offboard_failed = True
            return self._offboard_refused(f"refused: {detail}", now_s, link_up=True)
        c = self._closing
        if (self.state in (State.LANDING, State.FAILSAFE) and c is not None and not c.pilot
                and not c.confirmed and c.action == name and c.commanded_t_s is not None):
            if name == "land":  # retried by the escalation timer, not on every refusal
                return [Notify(Severity.CRITICAL, f"land refused ({detail}); retrying")]
            return self._escalate(f"{name} refused: {detail}", now_s)
        return []

    # ----------------------------------------------------------------- helpers

    def _go(self, new: State, now_s: float, why: str) -> list[Action]:
        if new not in TRANSITIONS[self.state] and new is not self.state:
            raise RuntimeError(f"supervisor: no transition {self.state.name} → {new.name}")
        if new is State.OFFBOARD_ENTRY and self.state is not State.OFFBOARD_ENTRY:
            self._ekf_baseline = self._last_tel.ekf_reset_count  # resets count from here
        old, self.state, self._t_state_s = self.state, new, now_s
        self.transitions.append((now_s, old, new))
        return [Notify(Severity.INFO, f"{old.name} -> {new.name}: {why}")]

    def _set_stream(self, kind: StreamKind) -> list[Action]:
        if self.failsafe is not None and kind != "none":
            raise RuntimeError(f"supervisor: stream {kind!r} after failsafe {self.failsafe}")
        self.stream = kind
        return [Stream(kind)]

    def _hb_fresh(self, obs: Observation) -> bool:
        return obs.telemetry.heartbeat_fresh(obs.now_s, self.config.heartbeat_max_age_s)

    def _link_up(self, obs: Observation) -> bool:
        """Frames arrive (any kind, ``link_loss.threshold``) and so do HEARTBEATs, within the
        longer ``heartbeat_loss_s``: without them the mode (a pilot takeover) is unknown."""
        tel = obs.telemetry
        return (tel.link_fresh(obs.now_s, self.mission.failsafe.link_loss.threshold)
                and tel.heartbeat_fresh(obs.now_s, self.config.heartbeat_loss_s))

    @staticmethod
    def _landed(tel: TelemetryState, since_s: float) -> bool:
        """Disarmed, or on the ground, by telemetry received at or after ``since_s``. On the
        ground in AUTO.TAKEOFF / AUTO.MISSION is not landed: armed on the ground in its takeoff
        ramp, PX4 is about to climb by itself (a failsafe in TAKEOFF before lift-off, with the
        land not yet confirmed or sent into a dead link, once ended the run there)."""
        hb_new = tel.heartbeat_t_s is not None and tel.heartbeat_t_s >= since_s
        ls_new = tel.landed_state_t_s is not None and tel.landed_state_t_s >= since_s
        on_ground = (ls_new and tel.landed_state == LandedState.ON_GROUND
                     and tel.mode not in _CLIMBS_BY_ITSELF)
        return (hb_new and not tel.armed) or on_ground

    def _finish(self, success: bool, reason: str, now_s: float) -> list[Action]:
        tel = self._last_tel
        landed = not tel.armed or tel.landed_state == LandedState.ON_GROUND
        self.outcome = Outcome(success, reason, self.failsafe, _mode_name(tel.mode), landed)
        out = self._go(State.DONE, now_s, reason)
        sev = Severity.INFO if success else Severity.ERROR
        return [*out, Notify(sev, f"finished: {'success' if success else 'failure'}: {reason}"),
                Finish(self.outcome)]

    def _track(self, obs: Observation) -> None:
        """Per-tick memory the triggers need (updated before any check)."""
        tick = obs.tick
        if tick is None or tick.certificate_ok:
            self._cert_false_since_s = None
        elif self._cert_false_since_s is None:
            self._cert_false_since_s = obs.now_s
        if self.state is State.TAKEOFF and obs.telemetry.mode == AUTO_TAKEOFF:
            self._takeoff_seen = True

    # ----------------------------------------------------------------- failsafe triggers

    def _allowed_modes(self) -> frozenset[Px4Mode]:
        if self.state is State.TAKEOFF:
            if self._takeoff_seen or self._mode_at_arm is None:
                return frozenset({AUTO_TAKEOFF, AUTO_LOITER})
            return frozenset({AUTO_TAKEOFF, AUTO_LOITER, self._mode_at_arm})
        if self.state is State.OFFBOARD_ENTRY:
            return frozenset({AUTO_TAKEOFF, AUTO_LOITER, OFFBOARD})
        return frozenset({OFFBOARD})

    def _check_disarmed(self, obs: Observation) -> str | None:
        tel = obs.telemetry
        new_hb = (tel.heartbeat_t_s or 0.0) >= self._arm_sent_t_s
        if self._link_up(obs) and not tel.armed and new_hb:
            return "HEARTBEAT shows the vehicle disarmed"
        return None

    def _check_takeover(self, obs: Observation) -> str | None:
        mode = obs.telemetry.mode
        if not self._link_up(obs) or mode is None or mode in self._allowed_modes():
            return None
        return f"mode changed to {mode.name} by someone else (pilot, GCS or PX4 failsafe)"

    def _check_link(self, obs: Observation) -> str | None:
        if self._link_up(obs):
            return None
        tel, now = obs.telemetry, obs.now_s
        rx, hb = tel.last_frame_t_s, tel.heartbeat_t_s
        age = "never" if rx is None else f"{now - rx:.2f} s ago"
        if tel.link_fresh(now, self.mission.failsafe.link_loss.threshold):
            hb_age = "never" if hb is None else f"{now - hb:.2f} s ago"
            return (f"no HEARTBEAT for > {self.config.heartbeat_loss_s} s (last {hb_age}; other "
                    f"frames {age}): the vehicle's mode is unknown")
        return (f"no frame from the autopilot for > {self.mission.failsafe.link_loss.threshold} s"
                f" (last {age})")

    def _check_crashed(self, obs: Observation) -> str | None:
        return None if obs.crashed is None else f"runtime task failed: {obs.crashed}"

    def _check_signal(self, obs: Observation) -> str | None:
        return None if obs.signal is None else f"{obs.signal} received"

    def _check_pose(self, obs: Observation) -> str | None:
        thr = self.mission.failsafe.pose_stale.threshold
        tel = obs.telemetry
        if not tel.position_fresh(obs.now_s, thr):
            return f"no LOCAL_POSITION_NED for > {thr} s"
        if obs.tick is not None and obs.tick.pose_age_s > thr:
            return f"control tick used a pose {obs.tick.pose_age_s:.3f} s old (> {thr} s)"
        return None

    def _check_frozen(self, obs: Observation) -> str | None:
        # A live EKF never repeats its position and velocity bit for bit; a stuck one keeps
        # sending them with fresh stamps, which pose_stale cannot see.
        thr = self.mission.failsafe.pose_frozen.threshold
        since = obs.telemetry.position_changed_t_s
        if since is not None and obs.now_s - since > thr:
            return (f"LOCAL_POSITION_NED position and velocity unchanged for "
                    f"{obs.now_s - since:.3f} s (> {thr} s): estimator stuck")
        return None

    def _check_ekf(self, obs: Observation) -> str | None:
        # The jump size (threshold, m) is not observable from TelemetryState: any reset counts.
        n = obs.telemetry.ekf_reset_count - self._ekf_baseline
        return None if n == 0 else (f"{n} estimator reset(s) since offboard entry: local frame "
                                    "moved")

    def _check_geofence(self, obs: Observation) -> str | None:
        thr = self.mission.failsafe.geofence.threshold
        if obs.tick is not None and obs.tick.outside_geofence_m > thr:
            return f"{obs.tick.outside_geofence_m:.3f} m outside the geofence (> {thr} m)"
        return None

    def _check_tube(self, obs: Observation) -> str | None:
        thr = self.mission.failsafe.tube_exit.threshold
        if obs.tick is not None and obs.tick.tube_exit_m > thr:
            return f"{obs.tick.tube_exit_m:.3f} m outside the tube (> {thr} m)"
        return None

    def _check_certificate(self, obs: Observation) -> str | None:
        thr = self.mission.failsafe.certificate.threshold
        since = self._cert_false_since_s
        if since is not None and obs.now_s - since > thr:
            return f"tube certificate failed for {obs.now_s - since:.3f} s (> {thr} s)"
        return None

    def _check_obstacles(self, obs: Observation) -> str | None:
        thr = self.mission.failsafe.obstacles_stale.threshold
        if obs.obstacle_age_s is not None and obs.obstacle_age_s > thr:
            return f"obstacle report {obs.obstacle_age_s:.3f} s old (> {thr} s)"
        return None

    def _check_overrun(self, obs: Observation) -> str | None:
        thr = self.mission.failsafe.loop_overrun.threshold
        if obs.loop_overruns_in_row >= thr:
            return f"{obs.loop_overruns_in_row} control loop overruns in a row (≥ {thr:g})"
        return None

    def _check_battery(self, obs: Observation) -> str | None:
        thr = self.mission.failsafe.battery_low.threshold
        pct = obs.telemetry.battery_remaining_pct
        if pct is not None and pct < thr:
            return f"battery {pct} % (< {thr:g} %)"
        return None

    def _action_for(self, name: str) -> str | None:
        fs, cfg = self.mission.failsafe, self.config
        if name in ("disarmed", "pilot_takeover"):
            return None
        if name == "crashed":
            return cfg.crash_action
        if name == "signal":
            return cfg.signal_action
        if name == "geofence":
            gf = self.mission.geofence
            if gf is not None and "action" in gf.model_fields_set:
                return gf.action
            return fs.geofence.action
        if name == "deadline_missed":
            return fs.deadline_missed
        trigger = getattr(fs, name)
        action: str = trigger.action
        return action

    def _fired_triggers(self, obs: Observation) -> list[tuple[str, str]]:
        fired = []
        for name, states, check in _TRIGGERS:
            if self.state in states:
                detail = check(self, obs)
                if detail is not None:
                    fired.append((name, detail))
        return fired

    def _trigger(self, fired: list[tuple[str, str]], obs: Observation) -> list[Action]:
        name, detail = fired[0]
        if len(fired) > 1:
            detail += " (also: " + ", ".join(n for n, _ in fired[1:]) + ")"
        if name == "disarmed":
            self.failsafe = name
            out = [*self._set_stream("none"),
                   Notify(Severity.CRITICAL, f"failsafe disarmed: {detail}")]
            return out + self._finish(False, f"vehicle disarmed in {self.state.name}", obs.now_s)
        link_up = name != "link_loss" and self._link_up(obs)
        return self._enter_failsafe(name, self._action_for(name), detail, obs.now_s, link_up)

    def _enter_failsafe(self, name: str, action: str | None, detail: str, now_s: float,
                        link_up: bool) -> list[Action]:
        """Stop streaming this very call, then command the action (if we can and may)."""
        self.failsafe = name
        out: list[Action] = [*self._set_stream("none")]
        severe = action in (None, "land") or name in ("link_loss", "crashed")
        sev = Severity.CRITICAL if severe else Severity.WARNING
        what = "no command (yield)" if action is None else action
        if action is not None and (name == "link_loss" or not link_up):
            what = f"{action} once the link is back"
        out.append(Notify(sev, f"failsafe {name}: {detail} -> {what}"))
        self._closing = _Closing(action=action, success=False, entered_t_s=now_s,
                                 pilot=name == "pilot_takeover")
        out += self._go(State.FAILSAFE, now_s, f"failsafe {name}")
        if action is not None and link_up:
            out += self._command_closing(action, now_s)
        return out

    def _command_closing(self, action: str, now_s: float) -> list[Action]:
        c = self._closing
        assert c is not None
        c.action, c.commanded_t_s, c.attempts = action, now_s, c.attempts + 1
        return [Command(cast(CommandName, action))]

    def _escalate(self, why: str, now_s: float) -> list[Action]:
        c = self._closing
        assert c is not None and c.action is not None
        nxt = ESCALATION[c.action]
        out: list[Action] = [Notify(Severity.CRITICAL, f"{why}: escalating {c.action} -> {nxt}")]
        return out + self._command_closing(nxt, now_s)

    # ----------------------------------------------------------------- state handlers

    def _idle(self, obs: Observation) -> list[Action]:
        if self._hb_fresh(obs):
            mode = _mode_name(obs.telemetry.mode)
            return self._go(State.PREFLIGHT, obs.now_s, f"HEARTBEAT seen (mode {mode})")
        if obs.signal or obs.crashed:
            return self._finish(False, f"aborted before arming: {obs.signal or obs.crashed}",
                                obs.now_s)
        timeout = self.mission.connection.connect_timeout_s
        assert self._t_state_s is not None
        if obs.now_s - self._t_state_s > timeout:
            return self._finish(False, f"no HEARTBEAT within {timeout} s", obs.now_s)
        return []

    def _pose_valid(self, obs: Observation) -> bool:
        tel, cfg = obs.telemetry, self.config
        flags = tel.estimator_flags
        return (tel.position_fresh(obs.now_s, cfg.preflight_pose_max_age_s)
                and not is_stale(tel.estimator_t_s, obs.now_s, cfg.estimator_max_age_s)
                and (flags & POSE_REQUIRED_FLAGS) == POSE_REQUIRED_FLAGS
                and not (flags & POSE_BAD_FLAGS))

    def preflight_failures(self, obs: Observation) -> tuple[str, ...]:
        """The arm gate: names of the checks that fail now (empty: arming allowed)."""
        cfg, tel = self.config, obs.telemetry
        failing = []
        if not self._hb_fresh(obs):
            failing.append(f"heartbeat (> {cfg.heartbeat_max_age_s} s old)")
        if tel.armed:
            failing.append("disarmed")
        if not self._pose_valid(obs):
            failing.append("pose (LOCAL_POSITION_NED fresh, estimator flags)")
        pct = tel.battery_remaining_pct
        need = self.mission.failsafe.battery_low.threshold + cfg.preflight_battery_margin_pct
        if (pct is None and cfg.require_battery_pct) or (pct is not None and pct < need):
            failing.append(f"battery (≥ {need:g} %)")
        if obs.params_ok is not True:
            failing.append("params")
        if not obs.mission_valid or not self.mission.legs:
            failing.append("mission")
        if not obs.kernels_warm:
            failing.append("kernels")
        return tuple(failing)

    def _preflight(self, obs: Observation) -> list[Action]:
        out: list[Action] = []
        now = obs.now_s
        if obs.signal or obs.crashed:
            return self._finish(False, f"aborted before arming: {obs.signal or obs.crashed}", now)
        if obs.params_ok is False:
            probs = "; ".join(obs.param_problems) or "mismatch"
            return [Notify(Severity.CRITICAL, f"parameters refused: {probs}"),
                    *self._finish(False, f"parameters refused: {probs}", now)]
        if obs.telemetry.armed and self._hb_fresh(obs):
            return self._finish(False, "vehicle already armed: not taking over an armed vehicle",
                                now)
        if obs.params_ok and obs.param_problems and not self._params_warned:
            self._params_warned = True
            out.append(Notify(Severity.WARNING, "parameters: " + "; ".join(obs.param_problems)))
        if obs.telemetry.battery_remaining_pct is None and not self._battery_warned:
            self._battery_warned = True
            out.append(Notify(Severity.WARNING, "battery level unknown"))
        failing = self.preflight_failures(obs)
        if not failing:
            out.append(Notify(Severity.INFO, "preflight ok"))
            out += self._go(State.ARMING, now, "preflight checks passed")
            self._arm_sent_t_s = now
            out.append(Command("arm"))
            return out
        if failing != self._waiting:
            self._waiting = failing
            out.append(Notify(Severity.INFO, "preflight waiting for: " + ", ".join(failing)))
        assert self._t_state_s is not None
        if now - self._t_state_s > self.config.preflight_timeout_s:
            return out + self._finish(
                False, "preflight timeout, still waiting for: " + ", ".join(failing), now)
        return out

    def _arming(self, obs: Observation) -> list[Action]:
        tel, now = obs.telemetry, obs.now_s
        if obs.signal or obs.crashed:
            why = f"aborted while arming: {obs.signal or obs.crashed}"
            return [Command("disarm"), *self._finish(False, why, now)]
        if tel.armed and tel.heartbeat_t_s is not None and tel.heartbeat_t_s >= self._arm_sent_t_s:
            self._z_ground_m = tel.pos_ned_m[2] if tel.pos_ned_m is not None else None
            self._ekf_baseline = tel.ekf_reset_count
            self._mode_at_arm = tel.mode
            self._takeoff_seen = False
            out = self._go(State.TAKEOFF, now, "armed (HEARTBEAT)")
            return [*out, Command("takeoff")]
        if now - self._arm_sent_t_s > self.config.arm_confirm_timeout_s:
            why = f"not armed within {self.config.arm_confirm_timeout_s} s"
            return [Notify(Severity.CRITICAL, why), *self._finish(False, why, now)]
        return []

    def _takeoff(self, obs: Observation) -> list[Action]:
        tel, now = obs.telemetry, obs.now_s
        assert self._t_state_s is not None
        alt = self.mission.takeoff.altitude_m
        at_alt = False
        if self._z_ground_m is not None and tel.position_fresh(
                now, self.config.preflight_pose_max_age_s):
            assert tel.pos_ned_m is not None
            climbed_m = self._z_ground_m - tel.pos_ned_m[2]
            at_alt = abs(climbed_m - alt) <= self.config.takeoff_alt_tolerance_m
        loiter_after = self._takeoff_seen and tel.mode == AUTO_LOITER
        if at_alt or loiter_after:
            why = "takeoff altitude reached" if at_alt else "AUTO.LOITER after AUTO.TAKEOFF"
            return self._enter_offboard_entry(now, why)
        timeout = self.mission.takeoff.timeout_s
        if now - self._t_state_s > timeout:
            return self._enter_failsafe("takeoff_timeout", self.config.takeoff_failure_action,
                                        f"not at {alt} m within {timeout} s", now,
                                        link_up=self._link_up(obs))
        return []

    def _enter_offboard_entry(self, now: float, why: str) -> list[Action]:
        out = self._go(State.OFFBOARD_ENTRY, now, why)
        self._stream_t_s = now
        self._offboard_t_s, self._offboard_attempts, self._offboard_failed = None, 0, False
        return out + self._set_stream("hold_here")

    def _offboard_refused(self, why: str, now: float, link_up: bool) -> list[Action]:
        if self._offboard_attempts <= self.config.offboard_retries:
            self._offboard_attempts += 1
            self._offboard_t_s, self._offboard_failed = now, False
            return [Notify(Severity.WARNING, f"OFFBOARD {why}; retry {self._offboard_attempts}"),
                    Command("offboard")]
        return self._enter_failsafe("offboard_refused", self.config.offboard_refused_action,
                                    f"OFFBOARD {why}", now, link_up=link_up)

    def _offboard_entry(self, obs: Observation) -> list[Action]:
        tel, now, cfg = obs.telemetry, obs.now_s, self.config
        sent = self._offboard_t_s
        if (sent is not None and tel.mode == OFFBOARD and tel.heartbeat_t_s is not None
                and tel.heartbeat_t_s >= sent):
            self._scheduled_start_s = now + cfg.transit_budget_s
            self.leg_index = 0
            if not self.mission.legs:
                return self._after_last_leg(obs)
            if obs.inside_start:
                return self._start_leg(obs, "OFFBOARD confirmed inside S")
            out = self._go(State.TRANSIT, now, "OFFBOARD confirmed, flying to S of leg 0")
            return out + self._set_stream("transit")
        if sent is None:
            if now - self._stream_t_s >= cfg.stream_before_offboard_s:
                self._offboard_t_s, self._offboard_attempts = now, 1
                return [Command("offboard")]
            return []
        if now - sent > cfg.offboard_confirm_timeout_s:
            return self._offboard_refused(
                f"not in HEARTBEAT within {cfg.offboard_confirm_timeout_s} s", now,
                link_up=self._link_up(obs))
        return []

    def _late_by(self, now: float) -> float:
        return now - self._scheduled_start_s

    def _start_leg(self, obs: Observation, why: str) -> list[Action]:
        now, i = obs.now_s, self.leg_index
        leg = self.mission.legs[i]
        late = self._late_by(now)
        if late > leg.start_late_margin_s:
            return self._deadline(obs, f"leg {i} would start {late:.2f} s late "
                                       f"(> {leg.start_late_margin_s} s)")
        out = self._go(State.LEG, now, f"leg {i} {leg.name!r} starts: {why}")
        self.leg_t0_s = now
        out.append(StartLeg(i, now))
        if self.stream != "leg":
            out += self._set_stream("leg")
        return out

    def _deadline(self, obs: Observation, detail: str) -> list[Action]:
        return self._enter_failsafe("deadline_missed", self._action_for("deadline_missed"),
                                    detail, obs.now_s, link_up=self._link_up(obs))

    def _transit(self, obs: Observation) -> list[Action]:
        i, now = self.leg_index, obs.now_s
        if obs.inside_start or obs.transit_done:
            return self._start_leg(obs, "reached S")
        margin = self.mission.legs[i].start_late_margin_s
        late = self._late_by(now)
        if late > margin:
            return self._deadline(obs, f"leg {i} not started {late:.2f} s after schedule "
                                       f"(> {margin} s)")
        return []

    def _leg(self, obs: Observation) -> list[Action]:
        i, now = self.leg_index, obs.now_s
        leg = self.mission.legs[i]
        assert self.leg_t0_s is not None
        t = now - self.leg_t0_s
        if t < leg.t_c_s:
            return []
        if not obs.inside_target:
            return self._deadline(obs, f"leg {i} at t_c = {leg.t_c_s} s outside T")
        if leg.stay_s > 0:
            return self._go(State.STAY, now, f"leg {i} in T at t_c, staying {leg.stay_s} s")
        return self._leg_done(obs)

    def _stay(self, obs: Observation) -> list[Action]:
        leg = self.mission.legs[self.leg_index]
        assert self.leg_t0_s is not None
        if obs.now_s - self.leg_t0_s >= leg.t_c_s + leg.stay_s:
            return self._leg_done(obs)
        return []

    def _leg_done(self, obs: Observation) -> list[Action]:
        i, now = self.leg_index, obs.now_s
        leg = self.mission.legs[i]
        assert self.leg_t0_s is not None
        if i + 1 >= len(self.mission.legs):
            return self._after_last_leg(obs)
        self._scheduled_start_s = self.leg_t0_s + leg.t_c_s + leg.stay_s
        self.leg_index = i + 1
        if obs.inside_target and self._chain_ok[i]:
            return self._start_leg(obs, f"in T of leg {i}, which lies in S")
        out = self._go(State.TRANSIT, now, f"leg {i} done, flying to S of leg {i + 1}")
        return out + self._set_stream("transit")

    def _after_last_leg(self, obs: Observation) -> list[Action]:
        action = self.mission.after_last_leg
        now = obs.now_s
        out = self._set_stream("none")
        out += self._go(State.LANDING, now, f"last leg done: {action}")
        self._closing = _Closing(action=action, success=True, entered_t_s=now)
        if self._link_up(obs):
            out += self._command_closing(action, now)
        return out

    def _close(self, obs: Observation) -> list[Action]:
        """LANDING and FAILSAFE: carry out the action, escalate, finish when settled."""
        c = self._closing
        assert c is not None
        tel, now = obs.telemetry, obs.now_s
        what = f"signal {obs.signal}" if self.failsafe == "signal" else self.failsafe or "mission"
        if self._landed(tel, c.entered_t_s):
            ok = c.success and not c.pilot
            return self._finish(ok, f"{what}: landed", now)
        if not self._link_up(obs):
            out: list[Action] = []
            if not c.link_down_noted:
                c.link_down_noted = True
                c.link_down_since_s = now
                out.append(Notify(Severity.CRITICAL, "link lost: PX4's own failsafe flies"))
            if not c.confirmed:
                c.commanded_t_s = None  # re-command when the link is back
            if obs.signal:
                out += self._finish(False, f"{what}: {obs.signal} with the link down", now)
            elif (c.link_down_since_s is not None
                  and now - c.link_down_since_s > self.config.link_lost_exit_s):
                out += self._finish(False, f"{what}: link down for more than "
                                           f"{self.config.link_lost_exit_s:g} s: PX4's own "
                                           "failsafe has the vehicle", now)
            return out
        out = []
        if c.link_down_noted:
            c.link_down_noted = False
            c.link_down_since_s = None
            out.append(Notify(Severity.WARNING, "link back"))
        hb_t = tel.heartbeat_t_s or 0.0
        if not c.pilot and _is_manual(tel.mode) and hb_t >= c.entered_t_s:
            c.pilot = True
            out.append(Notify(Severity.CRITICAL,
                              f"pilot in control ({_mode_name(tel.mode)}): no more commands"))
            if self.state is State.LANDING:
                self.failsafe = "pilot_takeover"
                out += self._go(State.FAILSAFE, now, "pilot took over during landing")
        if c.pilot or c.action is None:
            if obs.signal:
                out += self._finish(False, f"{what}: exit on {obs.signal}", now)
            return out
        if c.commanded_t_s is None:
            out.append(Notify(Severity.WARNING, f"commanding {c.action}"))
            return out + self._command_closing(c.action, now)
        if (not c.confirmed and tel.mode in ACTION_MODES[c.action]
                and hb_t >= c.commanded_t_s):
            c.confirmed = True
            out.append(Notify(Severity.INFO, f"{c.action} confirmed ({_mode_name(tel.mode)})"))
        if c.confirmed:
            if c.action == "hold":
                return out + self._finish(c.success, f"{what}: hold confirmed", now)
            if obs.signal:
                return out + self._finish(c.success, f"{what}: {c.action} confirmed, exit on "
                                                     f"{obs.signal}", now)
            return out
        timeout = self.mission.failsafe.escalation_timeout_s
        if now - c.commanded_t_s > timeout:
            out += self._escalate(f"{c.action} not in HEARTBEAT within {timeout} s", now)
        return out


# Modes in which PX4, armed on the ground, takes off by itself (so ON_GROUND is not landed)
_CLIMBS_BY_ITSELF = frozenset({AUTO_TAKEOFF, AUTO_MISSION})

_TRIGGERS: tuple[tuple[str, frozenset[State], Check], ...] = (
    # Fixed order: first what forbids commanding (disarmed, someone else flies, no link), then
    # our own failure, the operator, the validity of the pose, safety margins, resources.
    ("disarmed", FLYING, Supervisor._check_disarmed),
    ("pilot_takeover", FLYING, Supervisor._check_takeover),
    ("link_loss", FLYING, Supervisor._check_link),
    ("crashed", FLYING, Supervisor._check_crashed),
    ("signal", FLYING, Supervisor._check_signal),
    ("pose_stale", FLYING, Supervisor._check_pose),
    # STREAMING: on the ground (TAKEOFF's idle ramp) a noise-free estimate may repeat itself
    ("pose_frozen", STREAMING, Supervisor._check_frozen),
    # STREAMING, not FLYING: during PX4's own takeoff the EKF may reset (v1.16.0 SITL: once,
    # ~5 s into the climb) and PX4 flies on it; what matters is a jump under our tube
    ("estimator_reset", STREAMING, Supervisor._check_ekf),
    ("geofence", STREAMING, Supervisor._check_geofence),
    ("tube_exit", STREAMING, Supervisor._check_tube),
    ("certificate", STREAMING, Supervisor._check_certificate),
    ("obstacles_stale", STREAMING, Supervisor._check_obstacles),
    ("loop_overrun", STREAMING, Supervisor._check_overrun),
    ("battery_low", FLYING, Supervisor._check_battery),
)
TRIGGER_ORDER: tuple[str, ...] = tuple(name for name, _, _ in _TRIGGERS)

_HANDLERS: dict[State, Callable[[Supervisor, Observation], list[Action]]] = {
    State.IDLE: Supervisor._idle,
    State.PREFLIGHT: Supervisor._preflight,
    State.ARMING: Supervisor._arming,
    State.TAKEOFF: Supervisor._takeoff,
    State.OFFBOARD_ENTRY: Supervisor._offboard_entry,
    State.TRANSIT: Supervisor._transit,
    State.LEG: Supervisor._leg,
    State.STAY: Supervisor._stay,
    State.LANDING: Supervisor._close,
    State.FAILSAFE: Supervisor._close,
    State.DONE: lambda _s, _o: [],
}
