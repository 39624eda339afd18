"""What enters the tube, checked once where it enters: the task and the tuning when a tube is
built (``SpatiotemporalTube.__init__``, the flight stack's parameter check), obstacles through
``ObstacleSet.validated`` (core/types.py). Each raises ValueError naming the field.

Split from tube.py (issue 20); tube.py re-exports ``validate_task`` and ``validate_params``.
"""

from __future__ import annotations

import math

from stt_offboard.core.types import ObstacleSet, ReachAvoidTask, TubeParams

__all__ = ["validate_params", "validate_task", "validated_obstacles"]


def _finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")


def validate_task(task: ReachAvoidTask) -> None:
    """Raise ValueError naming the field if ``task`` cannot define a tube."""
    n = len(task.start_m)
    if n < 2:
        raise ValueError(f"task.start_m must have at least 2 coordinates, got {task.start_m!r}")
    if len(task.target_m) != n:
        raise ValueError(
            f"task.target_m has {len(task.target_m)} coordinates but task.start_m has {n}"
        )
    for i, (s, e) in enumerate(zip(task.start_m, task.target_m, strict=True)):
        _finite(f"task.start_m[{i}]", s)
        _finite(f"task.target_m[{i}]", e)
    for name in ("start_radius_m", "target_radius_m", "t_c_s"):
        value = getattr(task, name)
        _finite(f"task.{name}", value)
        if value <= 0.0:
            raise ValueError(f"task.{name} must be > 0, got {value!r}")


def validate_params(params: TubeParams) -> None:
    """Raise ValueError naming the field if ``params`` are unusable."""
    for name in (
        "rho_max_m", "rho_min_m", "nu_per_m", "k1", "k2", "k3", "centre_speed_max_mps",
        "activation_distance_m", "vehicle_radius_m", "substep_gap_fraction",
        "stay_gain_per_s", "radius_cutoff_extra_m", "tangent_relative_weight",
        "wall_virtual_radius_m", "wall_activation_distance_m", "stiffness_step_factor",
    ):
        _finite(f"params.{name}", float(getattr(params, name)))
    positive = ("rho_min_m", "nu_per_m", "k1", "k2", "centre_speed_max_mps",
                "activation_distance_m", "stay_gain_per_s", "wall_virtual_radius_m",
                "wall_activation_distance_m")
    for name in positive:
        if getattr(params, name) <= 0.0:
            raise ValueError(f"params.{name} must be > 0, got {getattr(params, name)!r}")
    for name in ("k3", "vehicle_radius_m", "radius_cutoff_extra_m", "tangent_relative_weight",
                 "stiffness_step_factor"):
        if getattr(params, name) < 0.0:
            raise ValueError(f"params.{name} must be >= 0, got {getattr(params, name)!r}")
    if params.rho_min_m >= params.rho_max_m:
        raise ValueError(
            f"params.rho_min_m ({params.rho_min_m!r}) must be < params.rho_max_m "
            f"({params.rho_max_m!r})"
        )
    if params.mode not in ("paper", "vehicle"):
        raise ValueError(f"params.mode must be 'paper' or 'vehicle', got {params.mode!r}")
    if not isinstance(params.max_substeps, int) or params.max_substeps < 2:
        raise ValueError(f"params.max_substeps must be an int >= 2, got {params.max_substeps!r}")
    a_c = params.centre_accel_max_mps2
    if a_c is not None and not (isinstance(a_c, (int, float)) and math.isfinite(a_c)
                                and a_c > 0.0):
        raise ValueError(
            f"params.centre_accel_max_mps2 must be None or finite and > 0, got {a_c!r}"
        )
    if not 0.0 < params.substep_gap_fraction < 1.0:
        raise ValueError(
            f"params.substep_gap_fraction must be in (0, 1), got {params.substep_gap_fraction!r}"
        )


def validated_obstacles(obstacles: ObstacleSet, dim: int) -> ObstacleSet:
    """``obstacles`` through ObstacleSet.validated for a ``dim``-D tube: a set built without
    it gets the entry's conversion, checks and messages."""
    o = obstacles
    return ObstacleSet.validated(o.t_s, o.ids, o.centres_m, o.velocities_mps, o.radii_m,
                                 o.radius_rates_mps, dim)
