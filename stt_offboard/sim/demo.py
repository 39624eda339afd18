"""``stt-offboard lockstep``: the paper's case study in the lock-step simulator, plotted.

The real-time STT flies the case study without MAVLink (``stt-offboard demo`` flies a mission
file through the app against the fake PX4).

Default: the 3D quadrotor case (§5.2) with the point-mass quad behind PX4's acceleration
setpoint under a 0.3 m/s² vertical bias, a bounded 0.5 m/s² disturbance, 50 ms actuator lag
and sensor noise. Prints a short summary and saves a PNG; exit code 0 when the mission met
the T-RAS task (on time, no collision), 1 otherwise.

The run is split into "fly" (here: the lock-step simulator) and "summarise / plot" (any
:class:`SimResult`), so a fake-PX4-over-UDP backend can replace :func:`fly_in_simulator`
without touching the rest.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from stt_offboard.sim.types import SimResult


@dataclass(frozen=True, slots=True)
class MissionSummary:
    reached_on_time: bool
    collided: bool
    failure: str
    min_clearance_m: float
    max_e1: float
    outside_tube_ticks: int  # ticks with e1 ≥ 1 − boundary_eps (funnel violated)
    velocity_funnel_ticks: int  # ticks with max|e2| ≥ 1 − boundary_eps
    tube_certificate_failures: int
    max_centre_speed_mps: float
    max_command: float  # max ‖command‖ (m/s² for the quad, m/s for the robot)
    final_distance_m: float

    @property
    def ok(self) -> bool:
        return self.failure == ""


def summarise(result: SimResult, target_m: tuple[float, ...]) -> MissionSummary:
    tr = result.traces

    def trace(name: str) -> np.ndarray:
        return tr.get(name, np.zeros(0))

    e1 = trace("e1")
    cv = trace("centre_velocity_mps")
    return MissionSummary(
        reached_on_time=result.reached_on_time,
        collided=result.collided,
        failure=result.failure,
        min_clearance_m=result.min_clearance_m,
        max_e1=float(e1.max()) if e1.size else math.nan,
        outside_tube_ticks=int(trace("outside_tube").sum()),
        velocity_funnel_ticks=int(trace("velocity_funnel_violated").sum()),
        tube_certificate_failures=int((trace("certificate_ok") == 0).sum()),
        max_centre_speed_mps=float(np.linalg.norm(cv, axis=1).max()) if cv.size else 0.0,
        max_command=float(np.linalg.norm(result.command, axis=1).max()),
        final_distance_m=float(np.linalg.norm(result.position_m[-1] - np.asarray(target_m))),
    )


def format_summary(name: str, s: MissionSummary) -> str:
    lines = [
        f"mission {name}: {'SUCCESS' if s.ok else 'FAILED (' + s.failure + ')'}",
        f"  reached target on time : {s.reached_on_time}"
        f" (final distance {s.final_distance_m:.2f} m)",
        f"  collision              : {s.collided} (min clearance {s.min_clearance_m:.3f} m)",
        f"  max e1                 : {s.max_e1:.3f} (funnel violated on {s.outside_tube_ticks}"
        f" ticks; velocity funnel on {s.velocity_funnel_ticks})",
        f"  tube certificate fails : {s.tube_certificate_failures} ticks",
        f"  max |σ̇|                : {s.max_centre_speed_mps:.2f} m/s",
        f"  max |u|                : {s.max_command:.2f}",
    ]
    return "\n".join(lines)


def fly_in_simulator(case: str, seed: int, vehicle: str | None = None) -> tuple[Any, SimResult]:
    """The lock-step simulator backend: (scenario, result)."""
    from stt_offboard.sim.runner import simulate
    from stt_offboard.sim.scenarios import paper_case_2d, paper_case_3d
    from stt_offboard.sim.stt_method import stt_for

    if case == "3d":
        scenario = paper_case_3d("second_order" if vehicle is None else vehicle)  # type: ignore[arg-type]
    else:
        scenario = paper_case_2d("first_order" if vehicle is None else vehicle)  # type: ignore[arg-type]
    config = replace(scenario.sim_config, seed=seed)
    return scenario, simulate(scenario, stt_for(scenario), config)


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "lockstep", help="the paper's case study in the lock-step simulator (no MAVLink), plotted")
    p.add_argument("--case", choices=("3d", "2d"), default="3d",
                   help="paper case study: 3d quadrotor (default) or 2d mobile robot")
    p.add_argument("--vehicle", choices=("first_order", "second_order"), default=None,
                   help="override the vehicle model (default: robot for 2d, quad for 3d)")
    p.add_argument("--out", default="out/demo.png", help="PNG to write (default out/demo.png)")
    p.add_argument("--seed", type=int, default=0, help="seed of disturbance and noise")
    p.add_argument("--no-plot", action="store_true", help="skip the PNG")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    scenario, result = fly_in_simulator(args.case, args.seed, args.vehicle)
    summary = summarise(result, scenario.task.target_m)
    print(format_summary(scenario.name, summary))
    if not args.no_plot:
        from stt_offboard.sim.plot import plot_result

        path = plot_result(scenario, result, args.out)
        print(f"  plot                   : {path}")
    return 0 if summary.ok else 1
