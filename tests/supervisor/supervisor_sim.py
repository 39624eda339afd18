"""A tiny PX4 stand-in and a harness that drives the supervisor in virtual time.

Only what the supervisor can see is modelled: HEARTBEAT at 1 Hz (armed, mode), position every
tick, landed state, commands that take effect and are acknowledged (optionally refused), the
offboard-loss failsafe after COM_OF_LOSS_T and PX4's habit of re-entering OFFBOARD by itself
when setpoints resume (docs facts, v1.16 SITL). Positions are kept in the mission's ENU frame
for the geometry; telemetry reports them in NED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from stt_offboard.link.events import EstimatorFlags, LandedState
from stt_offboard.link.px4_modes import (
    AUTO_LAND,
    AUTO_LOITER,
    AUTO_RTL,
    AUTO_TAKEOFF,
    OFFBOARD,
    Px4Mode,
)
from stt_offboard.link.state import TelemetryState
from stt_offboard.mission.schema import Ball, Leg, Mission
from stt_offboard.supervisor import (
    Action,
    Command,
    Finish,
    Observation,
    StartLeg,
    State,
    Stream,
    Supervisor,
    SupervisorConfig,
    TickHealth,
)

DT_S = 0.02
T0_S = 100.0  # virtual monotonic time at the first tick
NO_FLAGS = EstimatorFlags(0)
GOOD_FLAGS = (EstimatorFlags.ATTITUDE | EstimatorFlags.VELOCITY_HORIZ
              | EstimatorFlags.POS_HORIZ_REL | EstimatorFlags.POS_VERT_ABS)


def make_mission(n_legs: int = 2, stay_s: float = 1.0, start_x_m: float = 0.0,
                 **kw: object) -> Mission:
    """Legs along x at 2.5 m up (ENU): S0 at start_x, each T the next S (T_i ⊂ S_{i+1})."""
    legs = []
    x = start_x_m
    for i in range(n_legs):
        legs.append(Leg(name=f"L{i}", start=Ball(centre_m=(x, 0.0, 2.5), radius_m=0.6),
                        target=Ball(centre_m=(x + 4.0, 0.0, 2.5), radius_m=0.5),
                        t_c_s=5.0, stay_s=stay_s))
        x += 4.0
    return Mission(name="test", legs=legs, **kw)  # type: ignore[arg-type]


def telemetry(now_s: float, **kw: object) -> TelemetryState:
    """A healthy, disarmed, fresh TelemetryState at ``now_s`` (override any field)."""
    base = TelemetryState(
        link_up=True, heartbeat_t_s=now_s, armed=False, mode=AUTO_LOITER,
        landed_state=LandedState.ON_GROUND, landed_state_t_s=now_s,
        pos_ned_m=(0.0, 0.0, 0.0), vel_ned_mps=(0.0, 0.0, 0.0), position_t_s=now_s,
        battery_remaining_pct=90, battery_t_s=now_s, estimator_flags=GOOD_FLAGS,
        estimator_t_s=now_s)
    return replace(base, **kw)  # type: ignore[arg-type]


def obs(now_s: float, tel: TelemetryState | None = None, **kw: object) -> Observation:
    """A ready-to-arm observation at ``now_s`` (override any field)."""
    base = Observation(now_s=now_s, telemetry=tel or telemetry(now_s), kernels_warm=True,
                       mission_valid=True, params_ok=True)
    return replace(base, **kw)  # type: ignore[arg-type]


def _inside(ball: Ball, p: tuple[float, float, float]) -> bool:
    return math.dist(ball.centre_m, p) <= ball.radius_m


@dataclass
class FakePx4:
    """Vehicle truth plus the 1 Hz HEARTBEAT snapshot the supervisor sees."""

    mission: Mission
    now_s: float = T0_S
    armed: bool = False
    mode: Px4Mode = AUTO_LOITER
    intended_offboard: bool = False  # PX4 re-enters OFFBOARD when setpoints resume
    pos_enu_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    stream: str = "none"
    last_setpoint_s: float | None = None
    landed_t_s: float | None = None
    refuse: set[str] = field(default_factory=set)  # command names to refuse (once each)
    refuse_always: set[str] = field(default_factory=set)
    ignore: set[str] = field(default_factory=set)  # accepted but no effect
    heartbeat_period_s: float = 1.0
    heartbeat_phase_s: float = 0.37
    link_up: bool = True
    pose_up: bool = True
    ekf_resets: int = 0
    extra_flags: EstimatorFlags = NO_FLAGS  # e.g. CONST_POS_MODE, as EKF2 at rest
    battery_pct: int = 90
    leg_index: int = 0
    leg_t0_s: float | None = None
    tel: TelemetryState = field(default_factory=TelemetryState)
    results: list[tuple[str, bool, str]] = field(default_factory=list)
    reentered_offboard: bool = False

    def command(self, name: str) -> None:
        if name in self.refuse or name in self.refuse_always:
            self.refuse.discard(name)
            if name in ("offboard", "hold", "rtl"):  # DO_SET_MODE: two ACKs (v1.16 SITL)
                self.results.append((name, True, "ACCEPTED"))
            self.results.append((name, False, "TEMPORARILY_REJECTED"))
            return
        self.results.append((name, True, "ACCEPTED"))
        if name in self.ignore:
            return
        if name == "arm":
            self.armed = True
        elif name == "disarm":
            self.armed = False
        elif name == "takeoff":
            self.mode = AUTO_TAKEOFF
        elif name == "offboard":
            if self.stream != "none":
                self.mode, self.intended_offboard = OFFBOARD, True
            else:
                self.results[-1] = (name, False, "TEMPORARILY_REJECTED")
        elif name == "hold":
            self.mode, self.intended_offboard = AUTO_LOITER, False
        elif name == "land":
            self.mode, self.intended_offboard = AUTO_LAND, False
        elif name == "rtl":
            self.mode, self.intended_offboard = AUTO_RTL, False

    def advance(self, dt_s: float) -> None:
        """Move the truth by ``dt_s`` and refresh the telemetry the supervisor sees."""
        self.now_s += dt_s
        p = self.pos_enu_m
        alt = self.mission.takeoff.altitude_m
        if self.stream != "none":
            self.last_setpoint_s = self.now_s
            if self.intended_offboard and self.mode != OFFBOARD and self.armed:
                self.mode, self.reentered_offboard = OFFBOARD, True
        if self.mode == OFFBOARD and (self.last_setpoint_s is None
                                      or self.now_s - self.last_setpoint_s > 1.0):
            self.mode = AUTO_LOITER  # COM_OF_LOSS_T = 1, COM_OBL_RC_ACT = 5
        if self.armed and self.mode == AUTO_TAKEOFF:
            p[2] = min(alt, p[2] + 1.5 * dt_s)
            if p[2] >= alt:
                self.mode = AUTO_LOITER
        elif self.armed and self.mode in (AUTO_LAND, AUTO_RTL):
            p[2] = max(0.0, p[2] - 1.5 * dt_s)
        elif self.armed and self.mode == OFFBOARD and self.stream in ("transit", "leg"):
            legs = self.mission.legs
            leg = legs[min(self.leg_index, len(legs) - 1)]
            if self.stream == "transit" or self.leg_t0_s is None:
                goal = leg.start.centre_m
            else:
                goal = leg.target.centre_m
            for k in range(3):
                step = max(-2.0 * dt_s, min(2.0 * dt_s, goal[k] - p[k]))
                p[k] += step
        on_ground = p[2] <= 0.0
        if self.armed and on_ground and self.mode in (AUTO_LAND, AUTO_RTL):
            if self.landed_t_s is None:
                self.landed_t_s = self.now_s
            elif self.now_s - self.landed_t_s >= 2.0:
                self.armed = False  # auto-disarm
        tel = self.tel
        now = self.now_s
        hb_due = tel.heartbeat_t_s is None or now - tel.heartbeat_t_s >= self.heartbeat_period_s
        if self.link_up and hb_due:
            tel = replace(tel, link_up=True, heartbeat_t_s=now, armed=self.armed, mode=self.mode)
        if self.link_up:
            landed = LandedState.ON_GROUND if on_ground else LandedState.IN_AIR
            tel = replace(tel, landed_state=landed, landed_state_t_s=now,
                          battery_remaining_pct=self.battery_pct, battery_t_s=now,
                          estimator_flags=GOOD_FLAGS | self.extra_flags, estimator_t_s=now,
                          ekf_reset_count=self.ekf_resets)
            if self.pose_up:
                tel = replace(tel, pos_ned_m=(p[1], p[0], -p[2]), vel_ned_mps=(0.0, 0.0, 0.0),
                              position_t_s=now)
        self.tel = tel

    def geometry(self) -> tuple[bool, bool]:
        legs = self.mission.legs
        if not legs:
            return False, False
        leg = legs[min(self.leg_index, len(legs) - 1)]
        p = (self.pos_enu_m[0], self.pos_enu_m[1], self.pos_enu_m[2])
        return _inside(leg.start, p), _inside(leg.target, p)


@dataclass
class Harness:
    """Runs supervisor + fake PX4; records every action list with its time."""

    mission: Mission
    config: SupervisorConfig = field(default_factory=SupervisorConfig)
    sup: Supervisor = field(init=False)
    px4: FakePx4 = field(init=False)
    log: list[tuple[float, str, list[Action], Observation | None]] = field(default_factory=list)
    obs_overrides: dict[str, object] = field(default_factory=dict)
    tick_health: TickHealth | None = None

    def __post_init__(self) -> None:
        self.sup = Supervisor(self.mission, self.config)
        self.px4 = FakePx4(self.mission)
        self.px4.advance(0.0)

    @property
    def now_s(self) -> float:
        return self.px4.now_s

    def observation(self) -> Observation:
        inside_s, inside_t = self.px4.geometry()
        base = Observation(now_s=self.px4.now_s, telemetry=self.px4.tel, kernels_warm=True,
                           mission_valid=True, params_ok=True, inside_start=inside_s,
                           inside_target=inside_t, tick=self.tick_health)
        return replace(base, **self.obs_overrides)  # type: ignore[arg-type]

    def execute(self, actions: list[Action]) -> None:
        for a in actions:
            if isinstance(a, Stream):
                self.px4.stream = a.kind
            elif isinstance(a, StartLeg):
                self.px4.leg_index, self.px4.leg_t0_s = a.index, a.t0_s
            elif isinstance(a, Command) and self.px4.link_up:
                self.px4.command(a.name)
        if self.sup.state in (State.TRANSIT,):
            self.px4.leg_index = self.sup.leg_index

    def tick(self, dt_s: float = DT_S) -> list[Action]:
        o = self.observation()
        actions = self.sup.step(o)
        self.log.append((o.now_s, "step", actions, o))
        self.execute(actions)
        results, self.px4.results = self.px4.results, []
        for name, ok, detail in results:
            more = self.sup.on_command_result(name, ok, detail, self.px4.now_s)
            self.log.append((self.px4.now_s, f"result {name} {ok}", more, None))
            self.execute(more)
        self.px4.advance(dt_s)
        return actions

    def run_until(self, pred: object, max_s: float = 120.0) -> None:
        """Tick until ``pred(self)`` is true or the supervisor finished; fail after max_s."""
        end = self.px4.now_s + max_s
        while not pred(self):  # type: ignore[operator]
            if self.sup.state is State.DONE:
                return
            assert self.px4.now_s < end, f"stuck in {self.sup.state}"
            self.tick()

    def actions(self) -> list[Action]:
        return [a for _, _, acts, _ in self.log for a in acts]

    def commands(self) -> list[str]:
        return [a.name for a in self.actions() if isinstance(a, Command)]

    def streams(self) -> list[str]:
        return [a.kind for a in self.actions() if isinstance(a, Stream)]

    def finish(self) -> Finish:
        fins = [a for a in self.actions() if isinstance(a, Finish)]
        assert len(fins) == 1, fins
        return fins[0]


HEALTHY = TickHealth(certificate_ok=True, tube_exit_m=0.0, outside_geofence_m=0.0,
                     pose_age_s=0.01)


def in_leg(mission: Mission) -> tuple[Supervisor, Observation]:
    """A supervisor flying leg 0 and a healthy observation 1 s into it (all stamps fresh)."""
    h = Harness(mission)
    h.tick_health = HEALTHY
    h.run_until(lambda h: h.sup.state is State.LEG)
    assert h.sup.leg_t0_s is not None
    o = fresh_at(replace(h.observation(), obstacle_age_s=0.0), h.sup.leg_t0_s + 1.0)
    assert h.sup.step(o) == []
    return h.sup, o


def fresh_at(o: Observation, t_s: float) -> Observation:
    """``o`` moved to ``t_s`` with every telemetry stamp fresh (for boundary tests)."""
    tel = replace(o.telemetry, heartbeat_t_s=t_s, position_t_s=t_s, landed_state_t_s=t_s,
                  estimator_t_s=t_s, battery_t_s=t_s)
    return replace(o, now_s=t_s, telemetry=tel)
