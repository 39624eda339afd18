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

With a ``target_approach`` (deviation C8, core/target_approach.py) the funnel tracks, from
shortly before t_c, the sub-ball of Γ(t) nearest the target. With a ``guard`` (deviation C7,
core/guard.py) the command returned is the funnel's command through the vehicle-level
collision guard.
"""

from __future__ import annotations

import numpy as np

from stt_offboard.core.assumptions import check_mission_assumptions
from stt_offboard.core.funnel import FunnelController
from stt_offboard.core.guard import CollisionGuard
from stt_offboard.core.lookahead import LookaheadParams, SideSelector
from stt_offboard.core.target_approach import TargetApproach, TargetApproachParams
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
from stt_offboard.sim.runner import InfeasibleMission

_SCALARS = ("t_s", "radius_m", "e1", "e2_max", "certificate_ok", "clearance_m", "substeps",
            "outside_tube", "velocity_funnel_violated", "command_saturated", "speed_limited",
            "fallback_step", "active_obstacles", "side_label", "detour_active",
            "guard_active", "guard_min_gap_m", "target_shift_m", "tracked_radius_m")
_VECTORS = ("centre_m", "centre_velocity_mps", "reference_mps", "tracked_centre_m")


class SttMethod:
    """Real-time STT + funnel controller behind the simulator's Method protocol."""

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
    ) -> None:
        """``lookahead``: the tube's look-ahead side selection (deviation T14,
        core/lookahead.py); None = the reactive tube alone. ``guard``: the vehicle-level
        collision guard on the funnel's command (deviation C7, core/guard.py); None = the
        funnel's command as it is (the paper). ``target_approach``: near t_c the funnel tracks
        the sub-ball of Γ nearest the target (deviation C8, core/target_approach.py); None =
        Γ itself (the paper)."""
        self.name = name
        self.lookahead = lookahead
        self.guard_params = guard
        self.target_approach_params = target_approach
        self._approach: TargetApproach | None = None
        self._guard: CollisionGuard | None = None
        self.selector: SideSelector | None = None
        self.tube_params = tube_params
        self.funnel_params = funnel_params
        self.limits = limits
        self.check_assumptions = check_assumptions
        self.assumptions: MissionAssumptions | None = None
        self.last_sample: TubeSample | None = None
        self.last_output: FunnelOutput | None = None
        self._task: ReachAvoidTask | None = None
        self._tube: SpatiotemporalTube | None = None
        self._funnel: FunnelController | None = None
        self._first = True
        self._rows: dict[str, list[float]] = {}
        self._vec_rows: dict[str, list[FloatArray]] = {}

    def reset(self, task: ReachAvoidTask, position_m: FloatArray, velocity_mps: FloatArray) -> None:
        self._task = task
        self._tube = SpatiotemporalTube(task, self.tube_params)
        self.selector = None if self.lookahead is None else SideSelector(self.lookahead)
        self._funnel = FunnelController(self.funnel_params, self.limits, task.dim)
        self._approach = None if self.target_approach_params is None else TargetApproach(
            self.target_approach_params, task)
        self._guard = None if self.guard_params is None else CollisionGuard(
            self.guard_params, self.limits, task.dim, self.funnel_params.order,
            vehicle_radius_m=self.tube_params.vehicle_radius_m, workspace=task.workspace)
        self._first = True
        self.assumptions = None
        self._rows = {k: [] for k in _SCALARS}
        self._vec_rows = {k: [] for k in _VECTORS}

    def step(
        self,
        t_s: float,
        position_m: FloatArray,
        velocity_mps: FloatArray,
        obstacles: ObstacleSet,
    ) -> FloatArray:
        if self._tube is None or self._funnel is None or self._task is None:
            raise RuntimeError("SttMethod.step called before reset")
        if self._first:
            self._first = False
            self.assumptions = check_mission_assumptions(self._task, self.tube_params, obstacles)
            if self.check_assumptions and not self.assumptions.ok:
                raise InfeasibleMission("; ".join(self.assumptions.messages) or "assumptions")
        if self.selector is not None:
            self.selector.before_step(self._tube, obstacles)
        sample = self._tube.step(t_s, obstacles)
        tracked = sample if self._approach is None else self._approach.apply(
            t_s, position_m, sample)
        out = self._funnel.update(t_s, position_m, velocity_mps, tracked)
        self.last_sample, self.last_output = sample, out
        command = out.command
        if self._guard is not None:
            guarded = self._guard.filter(command, position_m, velocity_mps, obstacles)
            command = guarded.command
            guard_active, guard_gap = float(guarded.active_constraints), guarded.min_gap_m
        else:
            guard_active, guard_gap = 0.0, float("nan")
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
        r["side_label"].append(float(self._tube.side_label))
        r["detour_active"].append(float(
            self.selector is not None and self.selector.detour_m is not None))
        r["guard_active"].append(guard_active)
        r["guard_min_gap_m"].append(guard_gap)
        r["target_shift_m"].append(0.0 if self._approach is None else self._approach.shift_m)
        r["tracked_radius_m"].append(tracked.radius_m)
        vr = self._vec_rows
        vr["centre_m"].append(sample.centre_m)
        vr["centre_velocity_mps"].append(sample.centre_velocity_mps)
        vr["reference_mps"].append(self._funnel.last_reference_mps)
        vr["tracked_centre_m"].append(tracked.centre_m)
        return command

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
