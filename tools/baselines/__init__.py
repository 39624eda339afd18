"""Baseline navigation methods for the benchmark (tools/benchmark.py): APF, DWA, CBF, NMPC.

Every one implements ``stt_offboard.sim.types.Method`` and runs through the shared runner
with the same vehicle, rate, disturbance and obstacle information as the STT.
"""

from __future__ import annotations

from stt_offboard.core.types import VehicleLimits
from stt_offboard.sim.types import Method

BASELINES = ("apf", "dwa", "cbf", "nmpc")


def make_baseline(
    name: str, vehicle: str, limits: VehicleLimits | None, vehicle_radius_m: float = 0.0
) -> Method:
    """A fresh baseline by name; imports lazily so osqp/casadi are needed only when used."""
    if name == "apf":
        from tools.baselines.apf import ApfMethod

        return ApfMethod(vehicle, limits, vehicle_radius_m=vehicle_radius_m)
    if name == "dwa":
        from tools.baselines.dwa import DwaMethod

        return DwaMethod(vehicle, limits, vehicle_radius_m=vehicle_radius_m)
    if name == "cbf":
        from tools.baselines.cbf import CbfMethod

        return CbfMethod(vehicle, limits, vehicle_radius_m=vehicle_radius_m)
    if name == "nmpc":
        from tools.baselines.nmpc import NmpcMethod

        return NmpcMethod(vehicle, limits, vehicle_radius_m=vehicle_radius_m)
    raise ValueError(f"unknown baseline {name!r}; choose one of {', '.join(BASELINES)}")
