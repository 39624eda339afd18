"""Contracts of the lock-step simulator, shared by the STT stack and the baselines (tools/).

A *method* is anything that turns (time, measured state, reported obstacles) into a command for
the vehicle: the real-time STT (tube + funnel) or a baseline (APF, DWA, CBF, NMPC). Every method
runs through the same runner, vehicle model, 50 Hz zero-order hold, disturbance and sensing, so
comparisons are fair by construction.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Protocol

from stt_offboard.core.types import FloatArray, ObstacleSet, ReachAvoidTask

VehicleKind = Literal["first_order", "second_order"]


class Method(Protocol):
    """A navigation method under test. Pure: no clock reads, no I/O."""

    name: str

    def reset(self, task: ReachAvoidTask, position_m: FloatArray, velocity_mps: FloatArray) -> None:
        """Start a new run at t = 0 from the given (measured) state."""
        ...

    def step(
        self,
        t_s: float,
        position_m: FloatArray,
        velocity_mps: FloatArray,
        obstacles: ObstacleSet,
    ) -> FloatArray:
        """Command for the next 20 ms: velocity (first-order vehicle) or gravity-excluded
        acceleration (second-order vehicle), in the task's frame."""
        ...


@dataclass(frozen=True, slots=True)
class SimConfig:
    """How a run is simulated (the same for every method)."""

    vehicle: VehicleKind = "second_order"
    control_dt_s: float = 0.02  # 50 Hz zero-order hold
    physics_dt_s: float = 0.002  # integration step inside one control period
    duration_s: float | None = None  # default: t_c + 2 s
    disturbed: bool = False
    # bound on the unknown disturbance (acceleration; velocity for the first-order robot)
    disturbance_max_mps2: float = 0.5
    accel_bias_mps2: tuple[float, ...] | None = None  # constant unknown bias (None: none)
    position_noise_std_m: float = 0.0
    velocity_noise_std_mps: float = 0.0
    actuator_lag_s: float = 0.05
    vehicle_radius_m: float = 0.0  # body radius used for collision checks
    seed: int = 0


@dataclass(frozen=True, slots=True)
class SimResult:
    """What one closed-loop run produced. Arrays are sampled at the control rate."""

    method: str
    t_s: FloatArray  # (k,)
    position_m: FloatArray  # (k, n) true position
    velocity_mps: FloatArray  # (k, n) true velocity
    command: FloatArray  # (k, n)
    step_compute_s: FloatArray  # (k,) wall time of method.step (measured by the runner)
    min_clearance_m: float  # min over time and obstacles of ‖x − o‖ − ρ_o − vehicle radius
    collided: bool
    reached_on_time: bool  # ‖x(t_c) − η‖ ≤ d_T
    reached: bool  # inside T at the end of the run
    failure: Literal["", "collision", "timeout", "infeasible", "error"]
    # method-specific per-tick traces (e.g. tube centre/radius, e1) keyed by name
    traces: dict[str, FloatArray] = field(default_factory=dict)
    # why the run ended early: exception text for "error", the refusal for "infeasible"
    # (added by the simulator helper; "" otherwise)
    detail: str = ""
