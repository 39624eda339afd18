"""Typed values shared by the tube, the funnel controller, the simulator and the runtime.

Every array is a float64 numpy array. Coordinates are whatever frame the caller uses, with the
same frame for vehicle, tube and obstacles; on a PX4 vehicle that is local NED (metres, z down)
and names carrying ``_ned`` say so. The core never reads a clock: time is an argument
(``t_s``, seconds of mission time, t = 0 at tube start).

Paper: R. Das, S. Upadhyay, P. Jagtap, "Real-Time Spatiotemporal Tubes for Dynamic Unsafe Sets"
(``shared/paper/real_time_stt.tex``); equation numbers below refer to it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

TubeMode = Literal["paper", "vehicle"]


@dataclass(frozen=True, slots=True)
class ReachAvoidTask:
    """The T-RAS task of Definition 2.1 reduced to the balls of eqs. (4)-(5).

    ``start_m`` is s (centre of Ŝ = B(s, d_S)), ``target_m`` is η (centre of T̂ = B(η, d_T)).
    """

    start_m: tuple[float, ...]
    start_radius_m: float
    target_m: tuple[float, ...]
    target_radius_m: float
    t_c_s: float
    # The workspace X the tube must stay inside (a geofence box, same frame as s and η);
    # None = unbounded output space (the paper). Vehicle mode only: paper mode ignores it
    # (docs/tube.md, T13).
    workspace: Workspace | None = None

    @property
    def dim(self) -> int:
        return len(self.start_m)


@dataclass(frozen=True, slots=True)
class Workspace:
    """Axis-aligned box X = [lo_m, hi_m] the whole tube Γ(t) must stay inside (a geofence).

    Not in the paper, whose output space is unbounded: a deviation (docs/deviations.md, T13).
    The tube keeps Γ(t) ⊂ X shrunk by the vehicle radius, certified exactly every tick
    (``TubeCertificate.in_workspace``).
    """

    lo_m: tuple[float, ...]
    hi_m: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class TubeParams:
    """Tuning of the online tube (paper §3), plus the vehicle-feasibility extensions.

    ``mode="paper"`` follows eqs. (6)-(9) literally: no centre speed limit, activation at
    ρ_max, no vehicle inflation. ``mode="vehicle"`` (the default for flight) adds a centre
    speed limit, an activation distance separate from ρ_max and inflation of every obstacle
    by the vehicle radius. The deviations are documented in ``docs/deviations.md``.
    """

    rho_max_m: float = 0.9
    rho_min_m: float = 0.1
    nu_per_m: float = 8.0  # smooth-minimum sharpness ν, eqs. (8)-(9)
    k1: float = 1.0  # goal gain, eq. (6); needs k1·t_c > 1
    k2: float = 1.0  # repulsive gain k_{2,j} (same for every obstacle)
    k3: float = 1.0  # tangential gain k_{3,j}
    mode: TubeMode = "vehicle"
    # --- vehicle mode only (ignored in paper mode) ---
    centre_speed_max_mps: float = 2.0
    activation_distance_m: float = 1.5  # θ_j switches on when d̂_j ≤ this (paper: ρ_max)
    vehicle_radius_m: float = 0.0  # every obstacle radius is inflated by this
    # --- discrete-time integration ---
    max_substeps: int = 64  # per tick; bounded work even next to an obstacle
    substep_gap_fraction: float = 0.5  # one sub-step may close at most this share of a gap
    stay_gain_per_s: float = 1.0  # after t_c: σ̇ = stay_gain (η − σ) + avoidance
    # Far obstacles (d̂ > ρ_max + this) are left out of the smooth minimum: they cannot bind
    # because ρ ≤ ρ_max always, and their e^{-ν d̂} weight is below ~1e-12.
    radius_cutoff_extra_m: float = 3.5
    # Sub-step length h ≤ this / L, L a bound on the Jacobian norm of the avoidance sum of
    # eq. (6) (tube._stiffness): near an obstacle m_j ~ 1/gap³ makes eq. (6) stiff, and one
    # explicit Euler step per tick overshoots the balance of goal and repulsion, so σ̇
    # reverses every tick at the speed limit. 0 = off (the gap rule alone). docs/tube.md T15.
    stiffness_step_factor: float = 0.0
    # --- vehicle mode only (added by the tube helper, v2) ---
    # Bound on the centre's acceleration ‖σ̈‖ (m/s²); None = unbounded (eq. (6) as written).
    # A safety override lifts it for a sub-step when braking at this rate could not keep the
    # centre out of an obstacle's ρ_min margin (TubeCertificate.accel_limit_overridden).
    centre_accel_max_mps2: float | None = None
    # Side choice of the tangent v_j (vehicle mode): v_j = P⊥m_j(ĝ + w·s_j·r̂_j), normalised,
    # with r_j = σ̇_prev − ȯ_j the centre's last-tick velocity relative to obstacle j and
    # s_j = min(‖r_j‖ / 0.5 m/s, 1): the tube passes a moving obstacle on the side it is
    # already moving to relative to it (behind it, not across its path), instead of reversing.
    # 0 = the goal projection alone (paper mode always uses that). docs/tube.md, T12.
    tangent_relative_weight: float = 0.0
    # Workspace walls (vehicle mode, task.workspace set): each face of X near the centre is
    # fed to the tube as a ball of this radius tangent to the face from outside, recentred
    # at the centre's foot point every tick (docs/tube.md, T13). Its repulsion is that of an
    # obstacle of this radius; the exact plane distance is certified separately.
    wall_virtual_radius_m: float = 1.0
    # θ of a workspace face switches on when its distance d̂ ≤ this (obstacles: activation_
    # distance_m). At most the distance of s and η to X's faces, so that θ_face(t_c) = 0 as
    # Theorem 3.1 (i) needs of every unsafe set (checked by check_mission_assumptions).
    wall_activation_distance_m: float = 0.9


@dataclass(frozen=True, slots=True)
class ObstacleSet:
    """Moving ball obstacles U^(j)(t) = B(o_j, ρ_o,j) at time ``t_s`` (Remark after Def. 2.1).

    Arrays are aligned: ``ids`` (m,), ``centres_m`` (m, n), ``velocities_mps`` (m, n),
    ``radii_m`` (m,), ``radius_rates_mps`` (m,). Velocities let the tube extrapolate the
    obstacle between its sub-steps; nothing else about the future is known.

    Validated once, where obstacles enter the core: :meth:`validated` (the link's obstacle
    table, the simulator) checks shapes and values and converts to the compiled kernels'
    types. The plain constructor checks nothing: it is for sets derived from validated ones
    (a subset, a re-stamp, a concatenation, wall twins); the core trusts the type. A set
    built directly and passed to the tube is validated there (on a kernel status or a type
    the kernel does not take), with the same messages.
    """

    t_s: float
    ids: IntArray
    centres_m: FloatArray
    velocities_mps: FloatArray
    radii_m: FloatArray
    radius_rates_mps: FloatArray

    @property
    def count(self) -> int:
        return int(self.ids.shape[0])

    @staticmethod
    def validated(t_s: float, ids: object, centres_m: object, velocities_mps: object,
                  radii_m: object, radius_rates_mps: object, dim: int | None = None
                  ) -> ObstacleSet:
        """The set of these arrays as writable C-contiguous float64 (``ids``: int64) arrays
        (no copy when they already are), or ValueError naming the array: a shape that does
        not match (centres (m, ``dim``) when ``dim`` is given), a non-finite time or entry,
        a negative radius. The one validation of obstacles (see the class docstring)."""
        if not math.isfinite(t_s):
            raise ValueError(f"obstacles.t_s must be finite, got {t_s!r}")
        ids_a = _as_c(ids, np.int64)
        c, v = _as_c(centres_m, np.float64), _as_c(velocities_mps, np.float64)
        r, rr = _as_c(radii_m, np.float64), _as_c(radius_rates_mps, np.float64)
        if ids_a.ndim != 1:
            raise ValueError(f"obstacles.ids must have shape (m,), got {ids_a.shape}")
        m = ids_a.shape[0]
        n = dim if dim is not None else c.shape[1] if c.ndim == 2 else None
        if c.ndim != 2 or c.shape != (m, n):
            want = f"({m}, {'n' if n is None else n})"
            raise ValueError(f"obstacles.centres_m must have shape {want}, got {c.shape}")
        if v.shape != c.shape:
            raise ValueError(f"obstacles.velocities_mps must have shape {c.shape}, "
                             f"got {v.shape}")
        if r.shape != (m,) or rr.shape != (m,):
            raise ValueError(f"obstacles.radii_m and radius_rates_mps must have shape ({m},), "
                             f"got {r.shape} and {rr.shape}")
        # a finite sum proves every term finite (NaN / ±inf make it NaN / ±inf); min(r) ≥ 0
        # fails for NaN too. Only a failing set (or huge finite entries whose sum overflows)
        # takes the per-array checks that name the array.
        if m and not (math.isfinite(float(_SUM(c, None)) + float(_SUM(v, None))
                                    + float(_SUM(r)) + float(_SUM(rr)))
                      and float(_MIN(r)) >= 0.0):
            for name, arr in (("centres_m", c), ("velocities_mps", v),
                              ("radius_rates_mps", rr), ("radii_m", r)):
                if not np.isfinite(arr).all():
                    raise ValueError(f"obstacles.{name} contains non-finite values: {arr!r}")
            if not float(_MIN(r)) >= 0.0:
                raise ValueError(f"obstacles.radii_m must be >= 0, got {r!r}")
        return ObstacleSet(float(t_s), ids_a, c, v, r, rr)

    @staticmethod
    def empty(dim: int, t_s: float = 0.0) -> ObstacleSet:
        return ObstacleSet(
            t_s=t_s,
            ids=np.zeros(0, dtype=np.int64),
            centres_m=np.zeros((0, dim)),
            velocities_mps=np.zeros((0, dim)),
            radii_m=np.zeros(0),
            radius_rates_mps=np.zeros(0),
        )

    @staticmethod
    def concat(sets: Sequence[ObstacleSet], t_s: float) -> ObstacleSet:
        """The balls of every set in ``sets`` (one dim, at least one set) as one set stamped
        ``t_s``, in order."""
        if not sets:
            raise ValueError("ObstacleSet.concat needs at least one set")
        return ObstacleSet(
            t_s=t_s,
            ids=np.concatenate([s.ids for s in sets]),
            centres_m=np.concatenate([s.centres_m for s in sets]),
            velocities_mps=np.concatenate([s.velocities_mps for s in sets]),
            radii_m=np.concatenate([s.radii_m for s in sets]),
            radius_rates_mps=np.concatenate([s.radius_rates_mps for s in sets]),
        )

    def extrapolated(self, t_s: float) -> ObstacleSet:
        """Constant-velocity prediction to ``t_s`` (radius rate likewise, floored at 0)."""
        dt = t_s - self.t_s
        return ObstacleSet(
            t_s=t_s,
            ids=self.ids,
            centres_m=self.centres_m + dt * self.velocities_mps,
            velocities_mps=self.velocities_mps,
            radii_m=np.maximum(self.radii_m + dt * self.radius_rates_mps, 0.0),
            radius_rates_mps=self.radius_rates_mps,
        )


_SUM = np.add.reduce
_MIN = np.minimum.reduce


def _as_c(a: object, dtype: type[np.generic]) -> NDArray[Any]:
    """``a`` as a writable C-contiguous array of ``dtype``: the compiled kernels' type (a
    read-only or strided array is a different numba type); ``a`` itself when it is one."""
    if (type(a) is np.ndarray and a.dtype == dtype and a.flags.c_contiguous
            and a.flags.writeable):
        return a
    return np.array(a, dtype=dtype, order="C")


@dataclass(frozen=True, slots=True)
class TubeCertificate:
    """Per-tick safety evidence, computed with exact (not smooth) distances.

    The tube reports it; the supervisor acts on it. ``ok`` is the conjunction of the three
    safety facts of Theorem 3.1 (ii)-(iii) and the centre margin of its proof.
    """

    tube_clear: bool  # Γ(t) ∩ U(t) = ∅: ρ ≤ min_j (‖σ − o_j‖ − ρ_o,j) (inflated radii)
    radius_positive: bool  # ρ > 0
    centre_margin_ok: bool  # min_j (‖σ − o_j‖ − ρ_o,j − ρ_min) > 0
    clearance_m: float  # min_j (‖σ − o_j‖ − ρ_o,j) − ρ; +inf with no obstacles
    centre_margin_m: float  # min_j (‖σ − o_j‖ − ρ_o,j − ρ_min); +inf with no obstacles
    substeps: int  # sub-steps used in the last tick
    substep_budget_exhausted: bool  # the last tick hit max_substeps (step size was floored)
    speed_limited: bool  # vehicle mode clipped |σ̇| in the last tick
    # The last tick had to take a last-resort step (pure repulsion or hold) because the
    # integrated step would have entered an obstacle's ρ_min margin (added by the tube helper).
    fallback_step: bool = False
    # Vehicle mode with centre_accel_max_mps2 set (added by the tube helper, v2):
    # accel_limited: the limit shaped σ̇ in at least one sub-step of the last tick;
    # accel_limit_overridden: in at least one sub-step σ̇ changed faster than the limit
    # (braking-envelope / gap-rule override, or a last-resort step): safety went first and
    # the vehicle may fall behind the tube on this tick.
    accel_limited: bool = False
    accel_limit_overridden: bool = False
    # Workspace (task.workspace set; T13): Γ(t) ⊂ X shrunk by the vehicle radius, from the
    # exact plane distances: in_workspace ⇔ workspace_clearance_m ≥ 0, with
    # workspace_clearance_m = min over the faces of (plane distance − vehicle radius) − ρ.
    # +inf / True without a workspace.
    in_workspace: bool = True
    workspace_clearance_m: float = math.inf

    @property
    def ok(self) -> bool:
        return (self.tube_clear and self.radius_positive and self.centre_margin_ok
                and self.in_workspace)


@dataclass(frozen=True, slots=True)
class TubeSample:
    """The tube Γ(t) = B(σ(t), ρ(t)) of eq. (10) at ``t_s``, with rates and its certificate."""

    t_s: float
    centre_m: FloatArray  # σ
    centre_velocity_mps: FloatArray  # σ̇ as integrated over the last tick
    radius_m: float  # ρ, closed form eq. (15)
    radius_rate_mps: float  # ρ̇ over the last tick
    phase: Literal["reach", "stay"]  # stay: t ≥ t_c, σ held at η
    active_obstacles: int  # rows with θ_j ≠ 0 (workspace faces included, T13)
    certificate: TubeCertificate


# TubeSample built through its slot descriptors: the same object as the frozen dataclass's
# __init__ builds (tests: test_tube_kernel.py), at about half the cost of its
# object.__setattr__ per field; used per tick by the tube, the funnel's σ̇ filter (C6) and
# the target approach (C8)
_SAMPLE_SET = tuple(vars(TubeSample)[n].__set__ for n in TubeSample.__slots__)
assert TubeSample.__slots__ == ("t_s", "centre_m", "centre_velocity_mps", "radius_m",
                                "radius_rate_mps", "phase", "active_obstacles", "certificate")


def make_tube_sample(t_s: float, centre_m: FloatArray, centre_velocity_mps: FloatArray,
                     radius_m: float, radius_rate_mps: float, phase: str,
                     active_obstacles: int, certificate: TubeCertificate) -> TubeSample:
    """TubeSample(...) with its fields in declaration order, without the dataclass __init__."""
    o: TubeSample = object.__new__(TubeSample)
    s0, s1, s2, s3, s4, s5, s6, s7 = _SAMPLE_SET
    s0(o, t_s)
    s1(o, centre_m)
    s2(o, centre_velocity_mps)
    s3(o, radius_m)
    s4(o, radius_rate_mps)
    s5(o, phase)
    s6(o, active_obstacles)
    s7(o, certificate)
    return o


@dataclass(frozen=True, slots=True)
class MissionAssumptions:
    """Static checks of the paper's assumptions on a task, made once before flight."""

    k1_tc_gt_1: bool  # Remark after Lemma 3.2: k1·t_c > 1
    rho_max_fits: bool  # ρ_max ≤ min(d_S, d_T)
    start_clear: bool  # Γ(0) = B(s, ρ(0)) clear of U(0) and centre margin positive
    speed_feasible: bool  # vehicle mode: ‖η − s‖ / t_c ≤ fraction · centre speed limit
    messages: tuple[str, ...] = field(default_factory=tuple)
    # task.workspace set: B(s, ρ_max) and B(η, ρ_max), grown by the vehicle radius, lie in X
    workspace_fits: bool = True

    @property
    def ok(self) -> bool:
        return (self.k1_tc_gt_1 and self.rho_max_fits and self.start_clear
                and self.speed_feasible and self.workspace_fits)


@dataclass(frozen=True, slots=True)
class VehicleLimits:
    """What the vehicle can do; the controller saturates its output to these.

    Acceleration limits are for the gravity-excluded setpoint PX4 receives (NED: z down, so
    "up" is negative z). In 2D only the horizontal limits apply.
    """

    accel_max_xy_mps2: float = 5.0
    accel_max_up_mps2: float = 4.0
    accel_max_down_mps2: float = 3.0
    speed_max_xy_mps: float = 3.0  # bound on the velocity reference r_2
    speed_max_z_mps: float = 1.5


@dataclass(frozen=True, slots=True)
class FunnelParams:
    """Gains of the funnel controller (paper §4, eq. (18)).

    ``order`` N = 1: the output is a velocity (r_2); N = 2: an acceleration (u = r_3).
    The stage-2 box funnel γ(t) = (p − q) e^{−μ t} + q bounds the velocity error.
    ``feedforward=True`` adds σ̇ to r_2 (a deviation: the paper's law is purely
    error-driven; feedforward shrinks Φ_1 in the proof of Theorem 4.1 without changing it).
    """

    order: Literal[1, 2] = 2
    kappa1: float = 2.0
    kappa2: float = 2.0
    gamma_p_mps: float = 4.0
    gamma_q_mps: float = 2.0
    gamma_mu_per_s: float = 0.5
    feedforward: bool = True
    # e is clamped to 1 − this before the log transforms; reaching it is reported.
    boundary_eps: float = 1e-3
    # Low-pass of the feedforward σ̇ (deviation C6): σ̇_ff ← α σ̇ + (1 − α) σ̇_ff per update,
    # α = this; 1 = the tube's σ̇ as it is. Among many close obstacles the tube's explicit
    # sub-steps can leave σ̇ alternating tick to tick (a period-2 chatter of a few cm); fed
    # forward raw it saturates the quad (docs/funnel.md).
    feedforward_smoothing: float = 1.0


@dataclass(frozen=True, slots=True)
class FunnelOutput:
    """Controller command and its diagnostics for one tick."""

    command: FloatArray  # velocity (N = 1) or gravity-excluded acceleration (N = 2)
    e1: float  # ‖x − σ‖ / ρ, unclamped: ≥ 1 means the vehicle is outside the tube
    e2_max: float  # max_i |e_{2,i}|, unclamped (0 for N = 1)
    outside_tube: bool  # e1 ≥ 1 − boundary_eps
    velocity_funnel_violated: bool  # e2_max ≥ 1 − boundary_eps
    reference_saturated: bool  # r_2 was clipped to the speed limits
    command_saturated: bool  # the command was clipped to the vehicle limits


@dataclass(frozen=True, slots=True)
class GuardParams:
    """The vehicle-level collision guard (deviation C7, ``core/guard.py``).

    Not in the paper, whose funnel keeps an ideal vehicle inside a certified tube and needs no
    obstacle information. A real quad under acceleration saturation and actuator lag can leave
    a tube that turns faster than it can follow; the guard then bounds the vehicle's own
    closing speed toward every obstacle and workspace face (a braking envelope, the idea of
    PX4's collision prevention). It acts only where the envelope is about to be violated.

    Order 2 (acceleration command): for constraint j with gap g_j (vehicle to obstacle
    surface, less ``margin_m``), closing speed s_j and the command's acceleration toward it c_j
    ≥ 0, the deceleration that stops the approach after a lag τ = ``lag_s`` is a_j =
    (s_j + c_j τ)² / (2 max(g_j − s_j τ − c_j τ²/2, 1 mm)). Where a_j >
    ``trigger_fraction`` · ``brake_accel_mps2`` the command's component along the constraint's
    normal is raised to min(a_j, ``brake_accel_mps2``) (most urgent applied last), then the
    vehicle limits are re-applied. Order 1 (velocity command): the commanded closing speed
    toward constraint j is capped at max(g_j, 0) / ``contact_time_s``.
    """

    brake_accel_mps2: float = 5.0
    lag_s: float = 0.07  # 50 ms actuator lag + one 20 ms tick
    trigger_fraction: float = 0.6
    margin_m: float = 0.05
    contact_time_s: float = 0.12  # order 1 only
    range_m: float = 3.0  # constraints with a larger gap are not looked at (cost only)
    include_workspace: bool = True  # the faces of ReachAvoidTask.workspace are constraints


@dataclass(frozen=True, slots=True)
class GuardOutput:
    """The guarded command and what the guard did on this tick."""

    command: FloatArray
    active_constraints: int  # constraints over the trigger, acted on (0: passed through as is)
    min_gap_m: float  # smallest gap over the constraints looked at (inf if none)
    max_required_mps2: float  # order 2: largest a_j (0 if none closing); order 1: 0
