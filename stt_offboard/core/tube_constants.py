"""What tube.py shares with the modules below it: the tube's constants, two mode-dependent
parameter reads, and the vehicle-mode preset.

The compiled kernel copies the constants and parameter reads into its parameter vector
(tube_layout.param_vector), and the tube's warm-up flies VEHICLE_TUBE (profiles.py builds
``first_flight`` on it). Living here, under all of them, lets the core's imports go one way:
types → tube_constants → tube_layout → ... → tube_kernel → tube → flight stack → profiles
(tests/core/test_layers.py). Obstacle shapes and values are checked once, where the set
enters the core (``ObstacleSet.validated``).
"""

from __future__ import annotations

from stt_offboard.core.types import TubeParams

__all__ = ["VEHICLE_TUBE"]

_GAP_FLOOR_M = 1e-9  # denominator floor of m_j and θ_j when the centre is at/inside a margin
_DIST_FLOOR_M = 1e-12  # ‖σ − o_j‖ floor for the unit normal
_GOAL_FLOOR_M = 1e-9  # below this ‖η − σ‖ the goal direction is undefined
# v_j memory: while the goal's share orthogonal to m_j is below this (|sin| of the angle
# between the goal direction and m_j; in 2D |cos(R90 m̂_j, ĝ)|), keep the previous v_j
# (re-projected) instead of following the goal. Hysteresis against side flips when the
# goal is straight behind the obstacle.
_KEEP_SIDE_SIN = 0.2
_DEGENERATE_SIN = 1e-6
# Relative-velocity side choice of v_j (TubeParams.tangent_relative_weight): the relative
# direction counts fully from this relative speed on, proportionally below it; and the blended
# preference must keep at least this norm after projection ⊥ m_j, else the goal/hysteresis
# tangent of _tangents is used (the preference points straight at or away from the obstacle).
_REL_SPEED_FULL_MPS = 0.5
_REL_MIN_NORM = 0.2  # below this the projection has no usable direction at all
_MAX_HALVINGS = 6  # a rejected sub-step is retried at most this many times at half length
_PAPER_FALLBACK_SPEED_MPS = 1.0  # last-resort repulsion speed floor in paper mode
_T_EPS_S = 1e-12
_PRUNE_MIN = 128  # radius (15): prune far obstacles only in sets larger than this
# Skip the fast-path attempt next tick when this one ended within d_act + this of an obstacle
# (pure performance heuristic: the general path is correct everywhere).
_FAST_PATH_SKIP_M = 0.3


def _inflation(params: TubeParams) -> float:
    """The vehicle radius every obstacle is inflated by (vehicle mode only)."""
    return params.vehicle_radius_m if params.mode == "vehicle" else 0.0


def _activation(params: TubeParams) -> float:
    """The distance within which an obstacle repels the centre (θ_j > 0, eq. 7): ρ_max in
    paper mode."""
    return params.activation_distance_m if params.mode == "vehicle" else params.rho_max_m


# The tube author's vehicle-mode preset (docs/tube.md, "Recommended vehicle-mode parameters",
# formerly core.tube.VEHICLE_PARAMS): k1·t_c ≈ 2 for t_c = 16-18 s (the goal term starts at
# k1·‖η − s‖ ≈ 1.2-1.5 m/s and decays to 0 at t_c), repulsion dominating within ~0.7 m of an
# obstacle, tangential steering from the 1.5 m activation distance on, ν = 16 (ρ > 0 with up
# to 4 obstacles at the margin), and the centre acceleration limit (T11) a_c = 2 m/s² (about
# 0.4 of the reference quad's 5 m/s²). The base of ``first_flight``; the tube tests fly it.
VEHICLE_TUBE = TubeParams(
    rho_max_m=0.9, rho_min_m=0.1, nu_per_m=16.0, k1=0.125, k2=1.0, k3=1.5, mode="vehicle",
    centre_speed_max_mps=2.0, activation_distance_m=1.5, vehicle_radius_m=0.0,
    centre_accel_max_mps2=2.0, tangent_relative_weight=1.0, stiffness_step_factor=1.0,
)
