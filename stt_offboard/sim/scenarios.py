"""Scenarios: the paper's two case studies and ONE seeded random-scene generator.

A :class:`Scenario` bundles everything a run needs apart from the method: the T-RAS task, the
scripted obstacles, the project's tuned tube/funnel/vehicle parameters and the default
simulation conditions. The baselines (tools/) use the same :func:`random_scenario`, so every
method sees exactly the same scenes for a given seed. Distributions: ``docs/simulator.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from stt_offboard.core import profiles
from stt_offboard.core.lookahead import LookaheadParams
from stt_offboard.core.target_approach import TargetApproachParams
from stt_offboard.core.types import (
    FunnelParams,
    GuardParams,
    ReachAvoidTask,
    TubeParams,
    VehicleLimits,
    Workspace,
)
from stt_offboard.sim.obstacles import (
    Bouncing,
    Circular,
    ConstantVelocity,
    ObstacleField,
    ObstacleSpec,
    RandomWalk,
)
from stt_offboard.sim.types import SimConfig, VehicleKind

ARENA_LO_M = 0.0
ARENA_HI_M = 9.0


def arena(dim: int) -> Workspace:
    """The arena [0, 9]^n as the tube's workspace X (every scenario here flies in it)."""
    return Workspace(lo_m=(ARENA_LO_M,) * dim, hi_m=(ARENA_HI_M,) * dim)


# --- Project defaults: the quad's come from core/profiles.py (the one source of flight
# defaults, where their tuning is documented); the robot and wall-twin variants are
# simulator-only and stay here -----------------------------------------------------------
QUAD_LIMITS = profiles.QUAD_LIMITS
ROBOT_LIMITS = VehicleLimits(speed_max_xy_mps=2.0, speed_max_z_mps=1.5)
TUBE_DEFAULTS = profiles.TUBE_QUAD  # the tube of profiles.QUAD_3D and QUAD_2D
# The first-order robot (velocity commands) follows its tube closely, so its tube can pass
# obstacles closer: a weaker repulsion gain k_{2,j} (a gain of eq. (6), not a deviation).
# Chosen on Table-3 tuning seeds (300000+ / 400000+, not the benchmark's 100000+): 2D robot,
# 50 trials per cell, n_o = 50 / 100 successes k2 = 1.0: 45 / 7 and 45 / 11; 0.5: 50 / 23 and
# 49 / 28; 0.3: 49 / 42 and 50 / 36; 0.1: 49 / 47 and 50 / 45; 0.05: 47 / 47. Not for the
# quad: it lags its tube, and a tube hugging obstacles leaves it no room (Table-2 tuning seeds,
# k2 = 0.5: 747 of 800 vs 764).
# And without the stiffness cap (T15, docs/tube.md): the cap removes a tick-to-tick chatter of σ̇
# that costs the quad its acceleration budget; the robot follows σ̇ directly and does not suffer
# from it, but the look-ahead's predictions integrate without the cap, so with it the robot's tube
# drifts from what its look-ahead predicted exactly where it is squeezed (seed 300066, t = 3.98 s:
# every side predicted min ρ 0.18-0.22 m over 1.4 s, the tube itself crushed 0.6 s later; without
# the cap it stays above 0.2 m over those 1.4 s). Table-3 tuning seeds (2D robot, disturbed, n_o =
# 100; 2026-12-18 night): 300000-300199 / 400000-400199 / 500000-500199 / 700000-700199 with the
# cap 395 + 388 = 783 of 800, without 794; fresh blocks 800000-800199 / 900000-900199 (looked at
# only after that) 394 → 396 of 400; n_o = 50 (300000-300099 / 400000-400099) 200 → 199 of 200,
# n_o = 10 200 of 200 without.
TUBE_ROBOT = replace(TUBE_DEFAULTS, k2=0.1, stiffness_step_factor=0.0)
# The look-ahead side selection (T14), on in every simulator scenario: 3D and 2D presets of the
# profiles (their tuning: core/profiles.py)
LOOKAHEAD_3D = profiles.LOOKAHEAD_3D  # profiles.QUAD_3D's
LOOKAHEAD_DEFAULTS = profiles.LOOKAHEAD_2D  # profiles.QUAD_2D's (the robot's too)
# The 2D quad's look-ahead also predicts obstacles heading for an arena wall as bouncing off it
# (wall twins, T17, core/wall_images.py): the simulator's arena walls are physical and its
# obstacles reflect off them (on a real flight with a geofence only, keep it off: the flight
# profiles refuse it). Chosen on
# Table-2 tuning seeds, both conditions, 2026-12-18 night; successes (on time), of 1200 / 800:
# 1400-1999 1186 (1166) without, 1185 (1173) with; 1000-1399 796 (782) without, 794 (786)
# with: 34 late successes → 20, successes within the spread (collisions 5 → 8). Twins also
# in the tube's own step: 1188 (1174) / 794 (787), not taken (the tube's certificate stays
# against the obstacles as reported, and the twins every tick cost more). Not for the robot:
# Table-3 tuning seeds (n_o = 100, 300000-300199 / 400000-400199, 400 runs) 395 without, 393
# with, its look-ahead ~30 % dearer (twins only for faces met within 2 s, scratch: 395 too;
# the summation order of the twins alone moves single runs of these scenes).
LOOKAHEAD_QUAD_2D = replace(LOOKAHEAD_DEFAULTS, wall_images=True)
FUNNEL_ORDER2 = profiles.FUNNEL_ORDER2
# The collision guard (C7) and the target approach (C8): on in every simulator scenario
GUARD_DEFAULTS = profiles.GUARD_DEFAULTS
TARGET_APPROACH_DEFAULTS = profiles.TARGET_APPROACH_DEFAULTS
FUNNEL_ORDER1 = FunnelParams(order=1, kappa1=1.0, feedforward=True, feedforward_smoothing=0.5)
# The case-study conditions: 50 ms lag, z bias, bounded disturbance and sensor noise.
QUAD_CONDITIONS = SimConfig(
    vehicle="second_order", disturbed=True, disturbance_max_mps2=0.5,
    accel_bias_mps2=(0.0, 0.0, 0.3), position_noise_std_m=0.015, velocity_noise_std_mps=0.03,
    actuator_lag_s=0.05,
)


@dataclass(frozen=True)
class Scenario:
    """A task, its obstacles, the tuned parameters and the default simulation conditions."""

    name: str
    task: ReachAvoidTask
    obstacles: ObstacleField
    tube_params: TubeParams
    funnel_params: FunnelParams
    limits: VehicleLimits
    sim_config: SimConfig
    arena_lo_m: float = ARENA_LO_M
    arena_hi_m: float = ARENA_HI_M
    # The tube's look-ahead side selection (T14, core/lookahead.py); None = reactive only
    lookahead: LookaheadParams | None = LOOKAHEAD_DEFAULTS
    # The vehicle-level collision guard (C7, core/guard.py); None = the funnel alone
    guard: GuardParams | None = None
    # Near t_c the funnel tracks the sub-ball of Γ nearest η (C8, core/target_approach.py);
    # None = Γ itself
    target_approach: TargetApproachParams | None = None

    def with_vehicle(self, vehicle: VehicleKind) -> Scenario:
        """The same scene for the other vehicle kind (funnel order, limits, conditions; the
        tube and 2D look-ahead presets of that kind if the scene has one of the presets)."""
        dim = self.task.dim
        tube = self.tube_params
        if tube in (TUBE_DEFAULTS, TUBE_ROBOT):
            tube = TUBE_ROBOT if vehicle == "first_order" else TUBE_DEFAULTS
        lookahead = self.lookahead
        if lookahead in (LOOKAHEAD_DEFAULTS, LOOKAHEAD_QUAD_2D):
            lookahead = LOOKAHEAD_QUAD_2D if vehicle == "second_order" else LOOKAHEAD_DEFAULTS
        if vehicle == "second_order":
            bias = (0.0,) * (dim - 1) + (0.3,) if dim == 3 else None
            cfg = replace(QUAD_CONDITIONS, accel_bias_mps2=bias, seed=self.sim_config.seed)
            return replace(self, funnel_params=FUNNEL_ORDER2, limits=QUAD_LIMITS, sim_config=cfg,
                           tube_params=tube, lookahead=lookahead)
        cfg = replace(QUAD_CONDITIONS, vehicle="first_order", accel_bias_mps2=None,
                      disturbance_max_mps2=0.2, seed=self.sim_config.seed)
        return replace(self, funnel_params=FUNNEL_ORDER1, limits=ROBOT_LIMITS, sim_config=cfg,
                       tube_params=tube, lookahead=lookahead)

    def with_tube(self, **changes: object) -> Scenario:
        return replace(self, tube_params=replace(self.tube_params, **changes))  # type: ignore[arg-type]


def _base(name: str, task: ReachAvoidTask, specs: list[ObstacleSpec], vehicle: VehicleKind,
          seed: int = 0) -> Scenario:
    sc = Scenario(
        name=name, task=task, obstacles=ObstacleField(specs, task.dim),
        tube_params=TUBE_DEFAULTS, funnel_params=FUNNEL_ORDER2, limits=QUAD_LIMITS,
        sim_config=replace(QUAD_CONDITIONS, seed=seed),
        lookahead=LOOKAHEAD_DEFAULTS if task.dim == 2 else LOOKAHEAD_3D,
        guard=GUARD_DEFAULTS, target_approach=TARGET_APPROACH_DEFAULTS,
    )
    return sc.with_vehicle(vehicle)


def paper_case_2d(vehicle: VehicleKind = "first_order") -> Scenario:
    """§5.1: S = B([1,1],1), T = B([8,8],1), t_c = 18 s, obstacles crossing the diagonal.

    Five obstacles, each of a different law, timed so that they cross the straight start→target
    line while the tube is there: one comes head-on along the diagonal, one crosses it at right
    angles, one orbits a point on it, one pulsates next to it, one random-walks across it.
    """
    task = ReachAvoidTask(start_m=(1.0, 1.0), start_radius_m=1.0, target_m=(8.0, 8.0),
                          target_radius_m=1.0, t_c_s=18.0, workspace=arena(2))
    box_lo, box_hi = (ARENA_LO_M,) * 2, (ARENA_HI_M,) * 2
    specs = [
        # Head-on along the diagonal, slightly off it: meets the nominal centre at t ≈ 5 s.
        ObstacleSpec(ConstantVelocity((6.23, 5.93), (-0.30, -0.28)), radius_m=0.5),
        # Crosses the diagonal at right angles at (3.4, 3.4), t ≈ 3 s.
        ObstacleSpec(Bouncing((2.31, 4.41), (0.35, -0.35), box_lo, box_hi), radius_m=0.5),
        # Orbits a point 1 m off the diagonal; its orbit crosses the diagonal at t ≈ 8 s.
        ObstacleSpec(Circular((6.83, 5.43), 1.0, 0.4, phase_rad=3 * math.pi / 4 - 3.2),
                     radius_m=0.4),
        # Sits on the diagonal at (5.8, 5.6) and breathes between 0.2 and 0.6 m.
        ObstacleSpec(ConstantVelocity((5.84, 5.59), (0.0, 0.0)), radius_m=0.4,
                     radius_amplitude_m=0.2, radius_rate_rad_s=0.6,
                     radius_phase_rad=math.pi / 2 - 4.2),
        ObstacleSpec(RandomWalk((5.0, 2.5), 0.45, box_lo, box_hi, accel_std_mps2=0.3, seed=7,
                                horizon_s=40.0), radius_m=0.45),
    ]
    return _base("paper_2d", task, specs, vehicle)


def paper_case_3d(vehicle: VehicleKind = "second_order") -> Scenario:
    """§5.2: S = B([1,1,1],1), T = B([8,8,8],1), t_c = 16 s, four to five 3D movers.

    Radii 0.5-1.2 m and speeds up to ~1 m/s as in the authors' scene; each obstacle's path
    crosses the start→target diagonal. The frame is the task frame (NED when flown on PX4:
    z grows downward, so this mission descends; the simulator has no ground).
    """
    task = ReachAvoidTask(start_m=(1.0, 1.0, 1.0), start_radius_m=1.0,
                          target_m=(8.0, 8.0, 8.0), target_radius_m=1.0, t_c_s=16.0,
                          workspace=arena(3))
    box_lo, box_hi = (ARENA_LO_M,) * 3, (ARENA_HI_M,) * 3
    s2 = 1.0 / math.sqrt(2.0)
    s6 = 1.0 / math.sqrt(6.0)
    specs = [
        # Head-on along the diagonal, slightly off it: meets the nominal centre at t ≈ 5 s.
        ObstacleSpec(ConstantVelocity((7.04, 6.84, 6.69), (-0.45, -0.45, -0.40)), radius_m=0.6),
        # Crosses the diagonal at right angles at (3.4, 3.4, 3.4), t ≈ 3 s.
        ObstacleSpec(Bouncing((1.88, 4.88, 3.38), (0.5, -0.5, 0.0), box_lo, box_hi),
                     radius_m=0.8),
        # Orbits (0.45 m/s) in a plane normal to the diagonal; crosses it at t ≈ 9 s.
        ObstacleSpec(Circular((6.66 + 0.9 * s2, 6.66 - 0.9 * s2, 6.66), 0.9, 0.5,
                              phase_rad=math.pi - 4.5, axis1=(s2, -s2, 0.0),
                              axis2=(s6, s6, -2.0 * s6)), radius_m=0.6),
        # Breathes (0.25-0.75 m) on the diagonal 2.5 m from the start.
        ObstacleSpec(ConstantVelocity((2.6, 2.4, 2.5), (0.0, 0.0, 0.0)), radius_m=0.5,
                     radius_amplitude_m=0.25, radius_rate_rad_s=0.8),
        ObstacleSpec(RandomWalk((6.8, 4.8, 6.0), 1.0, box_lo, box_hi, accel_std_mps2=0.6,
                                seed=11, horizon_s=40.0), radius_m=0.5),
    ]
    return _base("paper_3d", task, specs, vehicle)


def random_scenario(
    seed: int,
    dim: int,
    n_obstacles: int,
    max_speed_mps: float = 1.0,
    radius_range_m: tuple[float, float] = (0.1, 0.4),
    t_c_s: float | None = None,
    vehicle: VehicleKind = "second_order",
    clear_margin_m: float = 0.1,
    max_tries: int = 10_000,
) -> Scenario:
    """A seeded random scene (the one generator shared with the baselines).

    Arena [0, 9]^n; start s = (1, …, 1), target η = (8, …, 8), d_S = d_T = 1 (as the case
    studies), t_c 18 s (2D) / 16 s (3D) by default. Each obstacle: centre ~ U(arena), radius ~
    U(radius_range), velocity = speed · direction with direction uniform on the sphere and speed
    ~ U[0, max_speed]; it bounces in the arena. Rejection sampling (per obstacle) keeps B(s, ρ_max)
    clear at t = 0 and B(η, ρ_max) clear at t_c (Assumption 3.1), each with ``clear_margin_m``.
    """
    if dim not in (2, 3):
        raise ValueError(f"random_scenario dim must be 2 or 3, got {dim}")
    if n_obstacles < 0:
        raise ValueError(f"n_obstacles must be ≥ 0, got {n_obstacles}")
    if not (max_speed_mps >= 0.0 and math.isfinite(max_speed_mps)):
        raise ValueError(f"max_speed_mps must be finite and ≥ 0, got {max_speed_mps}")
    lo_r, hi_r = radius_range_m
    if not (0.0 < lo_r <= hi_r):
        raise ValueError(f"radius_range_m must satisfy 0 < lo ≤ hi, got {radius_range_m}")
    tc = (18.0 if dim == 2 else 16.0) if t_c_s is None else t_c_s
    task = ReachAvoidTask(start_m=(1.0,) * dim, start_radius_m=1.0, target_m=(8.0,) * dim,
                          target_radius_m=1.0, t_c_s=tc, workspace=arena(dim))
    rho_max = TUBE_DEFAULTS.rho_max_m
    rng = np.random.default_rng(seed)
    s = np.asarray(task.start_m)
    eta = np.asarray(task.target_m)
    lo = np.full(dim, ARENA_LO_M)
    hi = np.full(dim, ARENA_HI_M)
    specs: list[ObstacleSpec] = []
    tries = 0
    while len(specs) < n_obstacles:
        tries += 1
        if tries > max_tries:
            raise RuntimeError(f"random_scenario(seed={seed}): could not place "
                               f"{n_obstacles} obstacles in {max_tries} tries")
        p0 = rng.uniform(ARENA_LO_M, ARENA_HI_M, dim)
        r = float(rng.uniform(lo_r, hi_r))
        direction = rng.normal(size=dim)
        direction /= max(float(np.linalg.norm(direction)), 1e-12)
        v = direction * rng.uniform(0.0, max_speed_mps)
        spec = ObstacleSpec(Bouncing(tuple(p0), tuple(v), tuple(lo), tuple(hi)), radius_m=r)
        probe = ObstacleField([spec], dim)
        o0 = probe.at(0.0).centres_m[0]
        oc = probe.at(tc).centres_m[0]
        if np.linalg.norm(o0 - s) - r <= rho_max + clear_margin_m:
            continue
        if np.linalg.norm(oc - eta) - r <= rho_max + clear_margin_m:
            continue
        specs.append(spec)
    return _base(f"random_{dim}d_seed{seed}_n{n_obstacles}", task, specs, vehicle, seed=seed)
