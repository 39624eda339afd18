"""Baseline navigation methods for the benchmark (tools/benchmark.py): APF, DWA, CBF, NMPC.

Every one implements ``stt_offboard.sim.types.Method`` and runs through the shared runner
with the same vehicle, rate, disturbance and obstacle information as the STT, and the same
workspace (the arena box) when ``make_baseline`` is given one.
"""

from __future__ import annotations

from stt_offboard.core.types import VehicleLimits
from stt_offboard.sim.types import Method

BASELINES = ("apf", "dwa", "cbf", "nmpc")


def make_baseline(
    name: str,
    vehicle: str,
    limits: VehicleLimits | None,
    vehicle_radius_m: float = 0.0,
    arena: tuple[float, float] | None = None,
) -> Method:
    """A fresh baseline by name; imports lazily so osqp/casadi are needed only when used.

    ``arena`` = (lo_m, hi_m): the workspace box [lo, hi]^n the vehicle's body must stay in
    (each baseline enforces it its own way, see its module); None: unbounded (old behaviour).
    """
    if name == "apf":
        from tools.baselines.apf import ApfMethod

        return ApfMethod(vehicle, limits, vehicle_radius_m=vehicle_radius_m, arena=arena)
    if name == "dwa":
        from tools.baselines.dwa import DwaMethod

        return DwaMethod(vehicle, limits, vehicle_radius_m=vehicle_radius_m, arena=arena)
    if name == "cbf":
        from tools.baselines.cbf import CbfMethod

        return CbfMethod(vehicle, limits, vehicle_radius_m=vehicle_radius_m, arena=arena)
    if name == "nmpc":
        from tools.baselines.nmpc import NmpcMethod

        return NmpcMethod(vehicle, limits, vehicle_radius_m=vehicle_radius_m, arena=arena)
    raise ValueError(f"unknown baseline {name!r}; choose one of {', '.join(BASELINES)}")
