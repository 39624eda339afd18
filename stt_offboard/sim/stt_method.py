"""The real-time STT (tube of §3 + funnel controller of §4) as a simulator :class:`Method`.

Per tick: ``tube.step(t, obstacles)`` (at t = 0 this samples Γ(0) without advancing), then
``funnel.update(t, x, v, Γ(t))``. Funnel order 1 drives the first-order robot (velocity
command), order 2 the quad (gravity-excluded acceleration). On the first tick the mission
assumptions are checked against the obstacles reported at t = 0; a failing check raises
:class:`~stt_offboard.sim.runner.InfeasibleMission` (the runner reports ``"infeasible"``)
unless ``check_assumptions=False``.

Traces (for plots and tests), one row per tick: ``t_s``, ``centre_m`` (k, n),
``centre_velocity_mps`` (k, n), ``radius_m``, ``e1``, ``e2_max``, ``certificate_ok``,
``clearance_m`` (tube clearance from the certificate), ``substeps``, ``outside_tube``,
``velocity_funnel_violated``, ``command_saturated``, ``speed_limited``, ``fallback_step``,
``active_obstacles``, ``reference_mps`` (k, n) (the velocity reference r₂), ``guard_active``
(constraints over the collision guard's trigger, 0 = the funnel's command went out as is) and
``guard_min_gap_m`` (NaN without a guard), ``target_shift_m`` (‖δ‖ of the target approach, 0
without one), ``tracked_centre_m`` (k, n) and ``tracked_radius_m`` (the ball the funnel
tracked: Γ itself, or Γ' near t_c with a target approach; ``e1`` and the funnel flags are
relative to it). ``last_sample`` is the tube's own sample Γ(t).

The composition itself (look-ahead, tube, target approach C8, funnel, collision guard C7, the
t = 0 assumption check) is core/flight_stack.py's :class:`FlightStack`, the one the mission
runtime flies; this class adapts it to the simulator's Method protocol and records its ticks.
"""

from __future__ import annotations

import numpy as np

from stt_offboard.core.flight_stack import FlightStack, FlightStackParams, StackTick
from stt_offboard.core.lookahead import LookaheadParams, SideSelector
from stt_offboard.core.target_approach import TargetApproachParams
from stt_offboard.core.tube import SpatiotemporalTube
from stt_offboard.core.types import (
    FloatArray,
    FunnelOutput,
    FunnelParams,
    GuardParams,
    MissionAssumptions,
    ObstacleSet,
    ReachAvoidTask,
    TubeParams,
    TubeSample,
    VehicleLimits,
)
from stt_offboard.core.validation import validated_obstacles
from stt_offboard.sim.runner import InfeasibleMission

_SCALARS = ("t_s", "radius_m", "e1", "e2_max", "certificate_ok", "clearance_m", "substeps",
            "outside_tube", "velocity_funnel_violated", "command_saturated", "speed_limited",
            "fallback_step", "active_obstacles", "side_label", "detour_active",
            "guard_active", "guard_min_gap_m", "target_shift_m", "tracked_radius_m")
_VECTORS = ("centre_m", "centre_velocity_mps", "reference_mps", "tracked_centre_m")


class SttMethod:
    """Real-time STT + funnel controller (a :class:`FlightStack`) behind the simulator's
    Method protocol."""

    def __init__(
        self,
        tube_params: TubeParams,
        funnel_params: FunnelParams,
        limits: VehicleLimits,
        *,
        check_assumptions: bool = True,
        name: str = "stt",
        lookahead: LookaheadParams | None = None,
        guard: GuardParams | None = None,
        target_approach: TargetApproachParams | None = None,
        max_obstacles: int = 0,
    ) -> None:
        """``lookahead``: the tube's look-ahead side selection (deviation T14,
        core/lookahead.py); None = the reactive tube alone. ``guard``: the vehicle-level
        collision guard on the funnel's command (deviation C7, core/guard.py); None = the
        funnel's command as it is (the paper). ``target_approach``: near t_c the funnel tracks
        the sub-ball of Γ nearest the target (deviation C8, core/target_approach.py); None =
        Γ itself (the paper). ``max_obstacles``: the nearest-K obstacle cap (T18; 0 = off).
        The stack is built at ``reset`` from these attributes."""
        self.max_obstacles = max_obstacles
        self.name = name
        self.lookahead = lookahead
        self.guard_params = guard
        self.target_approach_params = target_approach
        self.tube_params = tube_params
        self.funnel_params = funnel_params
        self.limits = limits
        self.check_assumptions = check_assumptions
        self.assumptions: MissionAssumptions | None = None
        self.last_sample: TubeSample | None = None
        self.last_output: FunnelOutput | None = None
        self.last_tick: StackTick | None = None
        self.stack: FlightStack | None = None
        self._task: ReachAvoidTask | None = None
        self._first = True
        self._rows: dict[str, list[float]] = {}
        self._vec_rows: dict[str, list[FloatArray]] = {}

    @classmethod
    def from_params(cls, params: FlightStackParams, *, check_assumptions: bool = True,
                    name: str = "stt") -> SttMethod:
        """The method flying a :class:`FlightStackParams` (e.g. a core/profiles.py profile)."""
        return cls(params.tube, params.funnel, params.limits,
                   check_assumptions=check_assumptions, name=name, lookahead=params.lookahead,
                   guard=params.guard, target_approach=params.target_approach,
                   max_obstacles=params.max_obstacles)

    @property
    def params(self) -> FlightStackParams:
        return FlightStackParams(self.tube_params, self.funnel_params, self.limits,
                                 self.lookahead, self.guard_params, self.target_approach_params,
                                 self.max_obstacles)

    @property
    def selector(self) -> SideSelector | None:
        return None if self.stack is None else self.stack.selector

    @property
    def _tube(self) -> SpatiotemporalTube | None:  # for prototypes in tools/
        return None if self.stack is None else self.stack.tube

    def reset(self, task: ReachAvoidTask, position_m: FloatArray, velocity_mps: FloatArray) -> None:
        self._task = task
        self.stack = FlightStack(self.params)
        self.stack.reset(task)
        self._first = True
        self.assumptions = None
        self.last_sample = self.last_output = self.last_tick = None
        self._rows = {k: [] for k in _SCALARS}
        self._vec_rows = {k: [] for k in _VECTORS}

    def step(
        self,
        t_s: float,
        position_m: FloatArray,
        velocity_mps: FloatArray,
        obstacles: ObstacleSet,
    ) -> FloatArray:
        stack, task = self.stack, self._task
        if stack is None or task is None:
            raise RuntimeError("SttMethod.step called before reset")
        # where the simulator's obstacles enter the core: the one validation
        obstacles = validated_obstacles(obstacles, task.dim)
        if self._first:
            self._first = False
            self.assumptions = stack.check_assumptions(obstacles)
            if self.check_assumptions and not self.assumptions.ok:
                raise InfeasibleMission("; ".join(self.assumptions.messages) or "assumptions")
        tick = stack.step(t_s, position_m, velocity_mps, obstacles)
        sample, out, tracked = tick.sample, tick.funnel, tick.tracked
        self.last_sample, self.last_output, self.last_tick = sample, out, tick
        cert = sample.certificate
        r = self._rows
        r["t_s"].append(t_s)
        r["radius_m"].append(sample.radius_m)
        r["e1"].append(out.e1)
        r["e2_max"].append(out.e2_max)
        r["certificate_ok"].append(float(cert.ok))
        r["clearance_m"].append(cert.clearance_m)
        r["substeps"].append(float(cert.substeps))
        r["outside_tube"].append(float(out.outside_tube))
        r["velocity_funnel_violated"].append(float(out.velocity_funnel_violated))
        r["command_saturated"].append(float(out.command_saturated))
        r["speed_limited"].append(float(cert.speed_limited))
        r["fallback_step"].append(float(cert.fallback_step))
        r["active_obstacles"].append(float(sample.active_obstacles))
        r["side_label"].append(float(tick.side_label))
        r["detour_active"].append(float(tick.detour_active))
        r["guard_active"].append(float(tick.guard_active))
        r["guard_min_gap_m"].append(tick.guard_min_gap_m)
        r["target_shift_m"].append(tick.target_shift_m)
        r["tracked_radius_m"].append(tracked.radius_m)
        vr = self._vec_rows
        vr["centre_m"].append(sample.centre_m)
        vr["centre_velocity_mps"].append(sample.centre_velocity_mps)
        vr["reference_mps"].append(tick.reference_mps)
        vr["tracked_centre_m"].append(tracked.centre_m)
        return tick.command

    def traces(self) -> dict[str, FloatArray]:
        """Per-tick traces of the last run as arrays (see the module docstring)."""
        out: dict[str, FloatArray] = {k: np.asarray(v, dtype=np.float64)
                                      for k, v in self._rows.items()}
        dim = 0 if self._task is None else self._task.dim
        for k, rows in self._vec_rows.items():
            out[k] = np.asarray(rows, dtype=np.float64).reshape(-1, dim)
        return out


def stt_for(scenario: object) -> SttMethod:
    """The STT method with a scenario's tuned parameters (``scenario``: a sim Scenario)."""
    from stt_offboard.sim.scenarios import Scenario

    if not isinstance(scenario, Scenario):
        raise TypeError(f"stt_for needs a Scenario, got {type(scenario).__name__}")
    return SttMethod(scenario.tube_params, scenario.funnel_params, scenario.limits,
                     lookahead=scenario.lookahead, guard=scenario.guard,
                     target_approach=scenario.target_approach)
