"""core/flight_stack.py: the one composition of tube + look-ahead + target approach + funnel +
guard, checked against the composition SttMethod did before it moved into the core (written
out below as a reference, layer by layer), through the shared simulator."""

from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np
import pytest

from stt_offboard.core import flight_stack
from stt_offboard.core._jit import HAVE_NUMBA
from stt_offboard.core.assumptions import check_mission_assumptions
from stt_offboard.core.flight_stack import FlightStack, FlightStackParams, StackTick, warm_up
from stt_offboard.core.funnel import FunnelController
from stt_offboard.core.guard import CollisionGuard
from stt_offboard.core.lookahead import SideSelector
from stt_offboard.core.profiles import QUAD_2D, QUAD_3D
from stt_offboard.core.target_approach import TargetApproach
from stt_offboard.core.tube import SpatiotemporalTube
from stt_offboard.core.types import FloatArray, ObstacleSet, ReachAvoidTask
from stt_offboard.sim.runner import simulate
from stt_offboard.sim.scenarios import (
    LOOKAHEAD_QUAD_2D,
    Scenario,
    paper_case_2d,
    paper_case_3d,
    random_scenario,
)
from stt_offboard.sim.stt_method import SttMethod, stt_for


class _Reference:
    """SttMethod.step as it was before the stack moved into the core (a Method)."""

    name = "reference"

    def __init__(self, p: FlightStackParams) -> None:
        self.p = p
        self.commands: list[FloatArray] = []
        self.exits: list[float] = []

    def reset(self, task: ReachAvoidTask, position_m: FloatArray, velocity_mps: FloatArray) -> None:
        p = self.p
        self.task = task
        self.tube = SpatiotemporalTube(task, p.tube)
        self.selector = None if p.lookahead is None else SideSelector(p.lookahead)
        self.funnel = FunnelController(p.funnel, p.limits, task.dim)
        self.approach = None if p.target_approach is None else TargetApproach(
            p.target_approach, task)
        self.guard = None if p.guard is None else CollisionGuard(
            p.guard, p.limits, task.dim, p.funnel.order,
            vehicle_radius_m=p.tube.vehicle_radius_m, workspace=task.workspace)
        self.first = True

    def step(self, t_s: float, position_m: FloatArray, velocity_mps: FloatArray,
             obstacles: ObstacleSet) -> FloatArray:
        if self.first:
            self.first = False
            assert check_mission_assumptions(self.task, self.p.tube, obstacles).ok
        if self.selector is not None:
            self.selector.before_step(self.tube, obstacles)
        sample = self.tube.step(t_s, obstacles)
        tracked = sample if self.approach is None else self.approach.apply(
            t_s, position_m, sample)
        command = self.funnel.update(t_s, position_m, velocity_mps, tracked).command
        if self.guard is not None:
            command = self.guard.filter(command, position_m, velocity_mps, obstacles).command
        self.exits.append(max(0.0, float(np.linalg.norm(position_m - sample.centre_m))
                              - sample.radius_m))
        self.commands.append(command)
        return command


class _Direct:
    """The FlightStack itself as a Method (no adapter), keeping its ticks."""

    name = "stack"

    def __init__(self, p: FlightStackParams) -> None:
        self.stack = FlightStack(p)
        self.ticks: list[StackTick] = []

    def reset(self, task: ReachAvoidTask, position_m: FloatArray, velocity_mps: FloatArray) -> None:
        self.stack.reset(task)

    def step(self, t_s: float, position_m: FloatArray, velocity_mps: FloatArray,
             obstacles: ObstacleSet) -> FloatArray:
        tick = self.stack.step(t_s, position_m, velocity_mps, obstacles)
        self.ticks.append(tick)
        return tick.command


def _params_of(sc: Scenario) -> FlightStackParams:
    return FlightStackParams(sc.tube_params, sc.funnel_params, sc.limits, sc.lookahead,
                             sc.guard, sc.target_approach)


@pytest.mark.parametrize("case", ["3d", "2d_quad", "random_2d"])
def test_stack_flies_tick_by_tick_as_the_old_composition(case: str) -> None:
    """Paper cases (target approach acts near t_c) and a crowded 2D scene (Table-2 tuning seed
    1000, 40 obstacles: the guard, the look-ahead's detours and wall twins all act)."""
    sc = {"3d": paper_case_3d, "2d_quad": lambda: paper_case_2d("second_order"),
          "random_2d": lambda: random_scenario(1000, 2, 40)}[case]()
    p = _params_of(sc)
    ref, direct = _Reference(p), _Direct(p)
    r_ref = simulate(sc, ref)
    r_new = simulate(sc, direct)
    r_adapter = simulate(sc, stt_for(sc))
    assert r_ref.failure == "" and r_ref.reached_on_time
    assert len(direct.ticks) == len(ref.commands) == r_ref.t_s.size
    np.testing.assert_array_equal(r_new.command, r_ref.command)
    np.testing.assert_array_equal(r_new.position_m, r_ref.position_m)
    np.testing.assert_array_equal(r_adapter.command, r_ref.command)
    assert np.array_equal([t.tube_exit_m for t in direct.ticks], ref.exits)
    # the adapter's traces are the stack's ticks
    tr = r_adapter.traces
    np.testing.assert_array_equal(tr["radius_m"], [t.sample.radius_m for t in direct.ticks])
    np.testing.assert_array_equal(tr["guard_active"], [t.guard_active for t in direct.ticks])
    np.testing.assert_array_equal(tr["side_label"], [t.side_label for t in direct.ticks])
    np.testing.assert_array_equal(tr["reference_mps"],
                                  np.array([t.reference_mps for t in direct.ticks]))
    np.testing.assert_array_equal(tr["target_shift_m"],
                                  [t.target_shift_m for t in direct.ticks])
    assert max(t.target_shift_m for t in direct.ticks) > 0.0  # C8 did act near t_c
    assert all(t.tracked is t.sample for t in direct.ticks if t.t_s < sc.task.t_c_s - 2.0)
    if case == "random_2d":
        assert sum(t.guard_active > 0 for t in direct.ticks) > 5
        assert any(t.detour_active for t in direct.ticks)
        assert p.lookahead is not None and p.lookahead.wall_images


def test_first_tick_carries_the_assumptions_and_later_ticks_not() -> None:
    sc = paper_case_3d()
    d = _Direct(_params_of(sc))
    simulate(sc, d)
    first = d.ticks[0].assumptions
    assert first is not None and first.ok and first is d.stack.assumptions
    assert all(t.assumptions is None for t in d.ticks[1:])
    assert d.ticks[0].t_s == 0.0


def test_failing_assumptions_are_recorded_and_the_caller_decides() -> None:
    sc = paper_case_3d()
    fast = replace(sc.task, t_c_s=4.0)  # 12 m in 4 s: over 0.7 of the 1.5 m/s centre limit
    stack = FlightStack(_params_of(sc))
    stack.reset(fast)
    tick = stack.step(0.0, np.asarray(fast.start_m), np.zeros(3), ObstacleSet.empty(3))
    assert tick.assumptions is not None and not tick.assumptions.ok
    assert not tick.assumptions.speed_feasible
    assert np.all(np.isfinite(tick.command))  # the stack still computed a tick
    # the simulator's adapter refuses (InfeasibleMission → "infeasible")
    r = simulate(replace(sc, task=fast), stt_for(sc))
    assert r.failure == "infeasible" and "average speed" in r.detail
    r = simulate(replace(sc, task=fast), SttMethod.from_params(_params_of(sc),
                                                               check_assumptions=False))
    assert r.failure != "infeasible"


def test_check_assumptions_before_the_first_step_is_reused() -> None:
    sc = paper_case_3d()
    stack = FlightStack(_params_of(sc))
    with pytest.raises(RuntimeError, match="before reset"):
        stack.check_assumptions(ObstacleSet.empty(3))
    stack.reset(sc.task)
    verdict = stack.check_assumptions(sc.obstacles.at(0.0))
    tick = stack.step(0.0, np.asarray(sc.task.start_m), np.zeros(3), sc.obstacles.at(0.0))
    assert tick.assumptions is verdict


def test_step_before_reset_and_bad_params_are_refused() -> None:
    with pytest.raises(RuntimeError, match="before reset"):
        FlightStack(QUAD_3D).step(0.0, np.zeros(3), np.zeros(3), ObstacleSet.empty(3))
    bad = replace(QUAD_3D, funnel=replace(QUAD_3D.funnel, gamma_p_mps=1.0))
    with pytest.raises(ValueError, match="gamma_p_mps"):
        FlightStack(bad)
    with pytest.raises(ValueError, match="centre_speed_max_mps"):
        FlightStack(replace(QUAD_3D, tube=replace(QUAD_3D.tube, centre_speed_max_mps=-1.0)))
    with pytest.raises(ValueError, match="trigger_fraction"):
        FlightStack(replace(QUAD_3D, guard=replace(QUAD_3D.guard, trigger_fraction=2.0)))


def test_tube_exit_is_the_distance_outside_the_tube() -> None:
    task = paper_case_3d().task
    stack = FlightStack(QUAD_3D)
    stack.reset(task)
    s = np.asarray(task.start_m)
    inside = stack.step(0.0, s + 0.1, np.zeros(3), ObstacleSet.empty(3))
    assert inside.tube_exit_m == 0.0
    away = np.array([0.0, 0.0, 2.0])
    out = stack.step(0.02, s + away, np.zeros(3), ObstacleSet.empty(3))
    expected = float(np.linalg.norm(s + away - out.sample.centre_m)) - out.sample.radius_m
    assert expected > 0.5 and out.tube_exit_m == pytest.approx(expected, abs=1e-12)
    assert out.funnel.outside_tube and stack.last_tick is out
    # the slot-built tick is the dataclass's own object
    assert out == StackTick(*(getattr(out, f.name) for f in fields(StackTick)))


def test_layers_off_give_the_paper_tube_and_funnel() -> None:
    p = replace(QUAD_2D, lookahead=None, guard=None, target_approach=None)
    stack = FlightStack(p)
    task = paper_case_2d("second_order").task
    stack.reset(task)
    tick = stack.step(0.0, np.asarray(task.start_m), np.zeros(2), ObstacleSet.empty(2))
    assert stack.selector is None and stack.guard is None and stack.approach is None
    assert tick.guard_active == 0 and math.isnan(tick.guard_min_gap_m)
    assert tick.tracked is tick.sample and tick.target_shift_m == 0.0
    np.testing.assert_array_equal(tick.command, tick.funnel.command)


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not available")
def test_warm_up_compiles_every_kernel_and_is_idempotent() -> None:
    from stt_offboard.core import funnel_kernel, tube_kernel, wall_images

    sim_2d = replace(QUAD_2D, lookahead=LOOKAHEAD_QUAD_2D)
    clock = iter([10.0, 12.5]).__next__
    first = warm_up(sim_2d, clock=clock)
    assert first.seconds == 2.5 and first.compiled >= 0 and first.loaded >= 0
    kernels = [tube_kernel.tube_step, tube_kernel.tube_sample, tube_kernel.tube_rollouts,
               funnel_kernel.funnel_update, flight_stack._entry_dispatchers(True)[4],
               wall_images._images_kernel]
    counts = [len(k.signatures) for k in kernels]
    assert all(n >= 1 for n in counts), counts
    again = warm_up(sim_2d)
    assert (again.compiled, again.loaded, again.seconds) == (0, 0, None)
    assert [len(k.signatures) for k in kernels] == counts
    # flying after the warm-up compiles nothing more
    simulate(paper_case_3d(), stt_for(paper_case_3d()))
    assert [len(k.signatures) for k in kernels] == counts
