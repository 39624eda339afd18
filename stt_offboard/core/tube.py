"""Online spatiotemporal tube Γ(t) = B(σ(t), ρ(t)) of paper §3, safe in discrete time.

Paper: R. Das, S. Upadhyay, P. Jagtap, "Real-Time Spatiotemporal Tubes for Dynamic Unsafe
Sets" (shared/paper/real_time_stt.tex). Equation numbers refer to it: (6) centre dynamics,
(7) switch θ_j, (9) smooth-minimum distance, (10) the ball Γ, (15) closed-form radius,
Theorem 3.1 (tube properties).

What the paper proves is a property of the continuous-time ODE. A 50 Hz implementation has
to earn it again, so this module:

* integrates the goal term of eq. (6) exactly (no division by t_c − t near t_c), and the
  avoidance term with explicit Euler over adaptive sub-steps sized so that no sub-step can
  close more than a fixed share of any centre gap g_j = ‖σ − o_j‖ − ρ_o,j − ρ_min;
* re-checks every gap exactly after each sub-step and never accepts one that closes a gap,
  falling back to halving, then to a flagged last-resort step;
* evaluates the radius in closed form (15), ρ = smoothmin(ρ_max, d̂_1..d̂_m), so ρ ≤ min_j d̂_j
  holds exactly at every tick instead of drifting with an integrated eq. (8);
* reports a per-tick TubeCertificate with exact distances, so the supervisor acts on facts.

``mode="vehicle"`` adds what a real vehicle needs (centre speed limit, separate activation
distance, inflation by the vehicle radius, optionally a centre acceleration limit that a
braking-envelope check lifts whenever safety needs it, and optionally a workspace box X the
whole tube stays in, ``ReachAvoidTask.workspace``, workspace.py); ``mode="paper"`` is eqs.
(6)-(9) literally.

Two implementations of one algorithm: this module's numpy code is the reference
(``SpatiotemporalTube(..., kernel="numpy")``); ``tube_kernel.py`` is its compiled (numba)
translation, function by function, used by default when numba imports (``kernel="auto"``).
Validation, errors and the dataclasses stay here. **Every change of the tube algorithm must
be made in both**; tests/core/test_tube_kernel.py flies both against each other and every
tube test runs on both. ``warm_up()`` compiles (first time ~25 s, then cached on disk) before
arming.
Design notes and deviations: docs/tube.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from stt_offboard.core import tube_kernel as _tube_kernel
from stt_offboard.core._jit import HAVE_NUMBA, KernelChoice, resolve_kernel
from stt_offboard.core.tube_constants import (
    _DEGENERATE_SIN,
    _DIST_FLOOR_M,
    _FAST_PATH_SKIP_M,
    _GAP_FLOOR_M,
    _GOAL_FLOOR_M,
    _KEEP_SIDE_SIN,
    _MAX_HALVINGS,
    _PAPER_FALLBACK_SPEED_MPS,
    _PRUNE_MIN,
    _REL_MIN_NORM,
    _REL_SPEED_FULL_MPS,
    _T_EPS_S,
    VEHICLE_TUBE,
    _activation,
    _check_obstacles,
    _inflation,
)
from stt_offboard.core.types import (
    FloatArray,
    IntArray,
    ObstacleSet,
    ReachAvoidTask,
    TubeCertificate,
    TubeParams,
    TubeSample,
    make_tube_sample,
)
from stt_offboard.core.workspace import Walls, validate_workspace

__all__ = [
    "PAPER_PARAMS_2D",
    "PAPER_PARAMS_3D",
    "AvoidanceTerms",
    "KernelChoice",
    "SpatiotemporalTube",
    "avoidance_terms",
    "centre_velocity_mps",
    "side_direction",
    "tube_radius_m",
    "validate_params",
    "validate_task",
    "warm_up",
    "with_overrides",
]


# Table I of the paper, literal (paper mode). Only meaningful with the authors' speed
# normalisation; integrated literally the centre jumps to η within the first tick.
PAPER_PARAMS_2D = TubeParams(
    rho_max_m=0.9, rho_min_m=0.1, nu_per_m=8.0, k1=600.0, k2=600.0, k3=600.0, mode="paper"
)
PAPER_PARAMS_3D = TubeParams(
    rho_max_m=0.9, rho_min_m=0.1, nu_per_m=8.0, k1=300.0, k2=1000.0, k3=300.0, mode="paper"
)
_BRAKES_WHOLE_MAX = 64  # braking envelope: whole-array evaluation up to this many obstacles


@dataclass(frozen=True, slots=True)
class AvoidanceTerms:
    """The avoidance part of eq. (6) at one point, for diagnostics and tests."""

    indices: IntArray  # obstacles with θ_j ≠ 0, as indices into the ObstacleSet
    theta: FloatArray  # (k,) eq. (7)
    m: FloatArray  # (k, n) (σ − o_j) / (‖σ − o_j‖ − (ρ_o,j + ρ_min))³
    v: FloatArray  # (k, n) unit vectors ⟂ m_j
    velocity_mps: FloatArray  # (n,) Σ_j θ_j (k2 m_j + k3 v_j)


# --------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------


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


def _check_obstacle_values(obstacles: ObstacleSet, speed_screen: float | None = None) -> None:
    """Values, screened cheaply every tick: non-finite entries and negative radii raise.

    An infinite entry does not show up as a NaN distance (an obstacle at/moving to infinity
    gets d̂ = +inf and silently drops out of the certificate; an infinite radius gives
    ρ = NaN), so shapes alone are not enough. Screen: one sum of the centres plus the
    Frobenius speed bound (``speed_screen`` when the caller has it, _Obs.crude_speed_bound);
    a non-finite screen means an inf/NaN entry or an overflow of huge finite ones, which the
    exact check then tells apart. min(radii) ≥ 0 also rejects NaN radii.
    """
    if not math.isfinite(obstacles.t_s):
        raise ValueError(f"obstacles.t_s must be finite, got {obstacles.t_s!r}")
    r0 = obstacles.radii_m
    if not r0.shape[0]:
        return
    if speed_screen is None:
        v = obstacles.velocities_mps.ravel()
        rr = obstacles.radius_rates_mps
        speed_screen = float(v @ v) + float(rr @ rr)
    if not math.isfinite(float(_ADD_REDUCE(obstacles.centres_m.ravel())) + speed_screen):
        for name in ("centres_m", "velocities_mps", "radius_rates_mps"):
            arr = getattr(obstacles, name)
            if not np.isfinite(arr).all():
                raise ValueError(f"obstacles.{name} contains non-finite values: {arr!r}")
    if not float(_MIN_REDUCE(r0)) >= 0.0:
        if np.isnan(r0).any():
            raise ValueError(f"obstacles.radii_m contains non-finite values: {r0!r}")
        raise ValueError(f"obstacles.radii_m must be >= 0, got {r0!r}")
    # +inf radii: d̂ = −inf, caught where min d̂ is formed (_geometry, _pass).


def _raise_non_finite(obstacles: ObstacleSet, t_s: float) -> None:
    for name in ("centres_m", "velocities_mps", "radii_m", "radius_rates_mps"):
        arr = getattr(obstacles, name)
        if not np.isfinite(arr).all():
            raise ValueError(f"obstacles.{name} contains non-finite values: {arr!r}")
    raise ValueError(f"obstacle distances are not finite at t_s={t_s!r}")


# --------------------------------------------------------------------------------------
# Pure pieces: radius (15) and the avoidance term of (6)-(7)
# --------------------------------------------------------------------------------------


def _radius_from_dhat(
    dhat: FloatArray, dhat_min: float, rho_max: float, nu: float, cutoff: float
) -> float:
    """Eq. (15): ρ = −1/ν ln(e^{−νρ_max} + Σ_j e^{−ν d̂_j}) = smoothmin(ρ_max, d̂_1..d̂_m).

    Obstacles with d̂_j > ρ_max + cutoff may be left out: they cannot bind because the result
    is ≤ ρ_max < d̂_j anyway, and their weight e^{−ν(d̂_j − ρ_max)} < e^{−ν·cutoff} changes ρ
    by less than that over ν. They are: all of them when every obstacle is that far (ρ = ρ_max
    exactly), and in large sets (> _PRUNE_MIN obstacles), where selecting is cheaper than
    exponentiating. Shifted by the minimum, so ρ ≤ min(ρ_max, min_j d̂_j) exactly.
    """
    limit = rho_max + cutoff
    if not dhat_min <= limit:  # also: no obstacles (dhat_min = +inf)
        return rho_max
    shift = rho_max if rho_max < dhat_min else dhat_min
    near = dhat[dhat <= limit] if dhat.shape[0] > _PRUNE_MIN else dhat
    total = math.exp(-nu * (rho_max - shift)) + float(_ADD_REDUCE(np.exp((near - shift) * -nu)))
    return shift - math.log(total) / nu


def _tangents(
    ghat: FloatArray,
    mhat: FloatArray,
    ids: IntArray,
    mem_ids: IntArray,
    mem_v: FloatArray,
    has_goal: bool = True,
    c: FloatArray | None = None,
) -> FloatArray:
    """Unit v_j ⟂ m_j, steering toward the goal, with per-id memory (docs/tube.md).

    v_j = normalised projection of the goal direction on the plane ⊥ m_j (in 2D this is
    sign(R90 m̂_j · ĝ) R90 m̂_j: the side toward the goal). While that projection is weak
    (goal nearly straight behind or in front of the obstacle) the previous v_j of the same
    id is kept, re-projected: hysteresis, no side flipping. With no usable history and a
    degenerate projection: the least aligned world axis, projected.

    ``c`` = m̂_j·ĝ when the caller has it and already knows some ‖p_j‖ < _KEEP_SIDE_SIN.
    """
    if mhat.shape[0] == 0:
        return mhat.copy()
    known = c is not None
    if c is None:
        c = mhat @ ghat
    p = ghat - c[:, None] * mhat
    if has_goal and not known:
        # ĝ and m̂_j are unit vectors, so ‖p_j‖² = 1 − c_j²; good to ~1e-16, plenty while
        # ‖p_j‖ ≥ _KEEP_SIDE_SIN (the common case: no memory, no fallback needed).
        pn2 = 1.0 - c * c
        if float(_MIN_REDUCE(pn2)) >= _KEEP_SIDE_SIN * _KEEP_SIDE_SIN:
            fast: FloatArray = p / np.sqrt(pn2)[:, None]
            return fast
    pn = np.sqrt(_rowdot(p, p))
    v: FloatArray = p / np.maximum(pn, _DEGENERATE_SIN)[:, None]
    weak = pn < _KEEP_SIDE_SIN
    if not _ANY(weak):
        return v
    use_prev = None
    if mem_ids.shape[0]:
        pos = np.minimum(np.searchsorted(mem_ids, ids), mem_ids.shape[0] - 1)
        found = mem_ids[pos] == ids
        prev = mem_v[pos]
        q = prev - _rowdot(prev, mhat)[:, None] * mhat
        qn = np.sqrt(_rowdot(q, q))
        use_prev = weak & found & (qn > _DEGENERATE_SIN)
        v = np.where(use_prev[:, None], q / np.maximum(qn, _DEGENERATE_SIN)[:, None], v)
    if float(_MIN_REDUCE(pn)) >= _DEGENERATE_SIN:  # the common case: nothing degenerate
        return v
    degenerate = pn < _DEGENERATE_SIN
    if use_prev is not None:
        degenerate &= ~use_prev
    if _ANY(degenerate):
        rows = np.arange(mhat.shape[0])
        axis = np.argmin(np.abs(mhat), axis=1)
        f = -mhat[rows, axis][:, None] * mhat
        f[rows, axis] += 1.0
        fn = np.sqrt(_rowdot(f, f))
        v = np.where(degenerate[:, None], f / fn[:, None], v)
    return v


def side_direction(ghat: FloatArray, label: int) -> FloatArray:
    """Unit e_L ⟂ ĝ of side label L ≥ 1 (look-ahead, T14). 2D: L = 1/2 → ±R90 ĝ (left /
    right of the way to the goal); 3D: L = 1/2 → ±e1, 3/4 → ±e2, e1 the first least-aligned
    world axis projected ⟂ ĝ, e2 = ĝ × e1."""
    if ghat.shape[0] == 2:
        sign = 1.0 if label == 1 else -1.0
        return np.array([-sign * ghat[1], sign * ghat[0]])
    ax = int(np.argmin(np.abs(ghat)))
    e1 = -ghat[ax] * ghat
    e1[ax] += 1.0
    e1 = e1 / math.sqrt(float(e1 @ e1))
    if label <= 2:
        out: FloatArray = e1 if label == 1 else -e1
        return out
    e2: FloatArray = np.cross(ghat, e1)
    return e2 if label == 3 else -e2


# Detour candidates (T16) stay this far inside every face of the workspace X
_DETOUR_WALL_MARGIN_M = 0.3
# their directions: ĝ turned toward each side direction e_L by these angles, and −ĝ
_DETOUR_ANGLES_RAD = (math.pi / 4.0, math.pi / 2.0, 3.0 * math.pi / 4.0)


def detour_directions(ghat: FloatArray) -> FloatArray:
    """Unit directions of the detour candidates (T16) around the goal direction ĝ: cos a·ĝ
    + sin a·e_L for every side direction e_L (side_direction: 2 in 2D, 4 in 3D) and a in
    45°, 90°, 135°, then −ĝ. (7, 2) in 2D, (13, 3) in 3D."""
    n = ghat.shape[0]
    rows = [math.cos(a) * ghat + math.sin(a) * side_direction(ghat, label)
            for label in range(1, 3 if n == 2 else 5) for a in _DETOUR_ANGLES_RAD]
    rows.append(-ghat)
    return np.array(rows)


def _avoidance(
    sigma: FloatArray,
    eta: FloatArray,
    diff: FloatArray,
    dist: FloatArray,
    dhat: FloatArray,
    idx: IntArray,
    ids: IntArray,
    params: TubeParams,
    d_act: float,
    mem_ids: IntArray,
    mem_v: FloatArray,
) -> AvoidanceTerms:
    """Σ_j θ_j (k2 m_j + k3 v_j) over the active obstacles ``idx`` (eqs. (6)-(7))."""
    d = diff.take(idx, axis=0)
    dh = dhat.take(idx)
    di = dist.take(idx)
    gap = dh - params.rho_min_m
    if gap.shape[0] and float(_MIN_REDUCE(gap)) <= _GAP_FLOOR_M:  # at/inside a margin: floor
        gap = np.maximum(gap, _GAP_FLOOR_M)
        dh = np.maximum(dh, _GAP_FLOOR_M)
        di = np.maximum(di, _DIST_FLOOR_M)
    theta = 1.0 / dh - 1.0 / d_act
    mhat = d / di[:, None]
    m = d / (gap * gap * gap)[:, None]
    goal = eta - sigma
    gn = math.sqrt(float(goal @ goal))
    has_goal = gn > _GOAL_FLOOR_M
    ghat = goal / gn if has_goal else np.zeros_like(goal)
    v = _tangents(ghat, mhat, ids.take(idx), mem_ids, mem_v, has_goal)
    velocity = theta @ (params.k2 * m + params.k3 * v)
    return AvoidanceTerms(idx, theta, m, v, velocity)


def _stiffness(theta: FloatArray, gap: FloatArray, g3: FloatArray, dh: FloatArray,
               di: FloatArray, p: TubeParams) -> float:
    """L ≥ ‖∂/∂σ Σ_j θ_j (k2 m_j + k3 v_j)‖ (row by row, triangle inequality; T15).

    With m_j = (σ − o_j)/gap_j³ and θ_j = 1/d̂_j − 1/d_act: ‖∂(θ m)/∂σ‖ ≤ θ 3‖σ − o‖/gap⁴
    + ‖σ − o‖/(gap³ d̂²); ‖∂(θ v)/∂σ‖ ≤ θ/‖σ − o‖ + 1/d̂² (v_j turns with m̂_j). Explicit
    Euler on eq. (6) is stable for h·L < 2 and monotone for h·L ≤ 1.
    """
    lj = p.k2 * (theta * 3.0 * di / (g3 * gap) + di / (g3 * dh * dh)) + p.k3 * (
        theta / di + 1.0 / (dh * dh))
    return float(_ADD_REDUCE(lj))


def _geometry(
    centre_m: FloatArray, obstacles: ObstacleSet, params: TubeParams
) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """diff (m, n), ‖σ − o_j‖, d̂_j (inflated in vehicle mode), min d̂ at obstacles.t_s."""
    sigma = np.asarray(centre_m, dtype=np.float64)
    _check_obstacles(obstacles, sigma.shape[0])
    _check_obstacle_values(obstacles)
    diff = sigma - obstacles.centres_m
    dist = np.sqrt(_rowdot(diff, diff))
    dhat = dist - (obstacles.radii_m + _inflation(params))
    dmin = float(dhat.min()) if dhat.shape[0] else math.inf
    if math.isnan(dmin) or dmin == -math.inf:  # −inf: an infinite radius
        _raise_non_finite(obstacles, obstacles.t_s)
    return diff, dist, dhat, dmin


def tube_radius_m(centre_m: FloatArray, obstacles: ObstacleSet, params: TubeParams) -> float:
    """Closed-form radius (15) at ``centre_m`` against ``obstacles`` as reported (no
    extrapolation). Not an integral of eq. (8): exact ρ ≤ min_j d̂_j at every call."""
    validate_params(params)
    _, _, dhat, dmin = _geometry(centre_m, obstacles, params)
    return _radius_from_dhat(
        dhat, dmin, params.rho_max_m, params.nu_per_m, params.radius_cutoff_extra_m
    )


def avoidance_terms(
    centre_m: FloatArray, obstacles: ObstacleSet, task: ReachAvoidTask, params: TubeParams
) -> AvoidanceTerms:
    """θ_j, m_j, v_j of eqs. (6)-(7) at ``centre_m`` (no v_j history), obstacles as reported."""
    validate_params(params)
    sigma = np.asarray(centre_m, dtype=np.float64)
    diff, dist, dhat, _ = _geometry(sigma, obstacles, params)
    idx = np.flatnonzero(dhat <= _activation(params))
    n = sigma.shape[0]
    return _avoidance(
        sigma, np.asarray(task.target_m, dtype=np.float64), diff, dist, dhat, idx,
        obstacles.ids, params, _activation(params), np.zeros(0, dtype=np.int64),
        np.zeros((0, n)),
    )


def centre_velocity_mps(
    t_s: float,
    centre_m: FloatArray,
    obstacles: ObstacleSet,
    task: ReachAvoidTask,
    params: TubeParams,
) -> FloatArray:
    """Instantaneous σ̇ of eq. (6) at (t_s, centre_m), obstacles extrapolated to t_s.

    Reach phase (t < t_c): k1 t_c/(t_c − t)(η − σ) + avoidance; stay phase (t ≥ t_c):
    stay_gain (η − σ) + avoidance. Vehicle mode clips ‖σ̇‖ to centre_speed_max_mps. No v_j
    history is used (the tube's integrator keeps one per obstacle id).
    """
    validate_task(task)
    obs = obstacles.extrapolated(t_s) if t_s != obstacles.t_s else obstacles
    terms = avoidance_terms(centre_m, obs, task, params)
    sigma = np.asarray(centre_m, dtype=np.float64)
    eta = np.asarray(task.target_m, dtype=np.float64)
    t_c = task.t_c_s
    gain = params.k1 * t_c / (t_c - t_s) if t_s < t_c else params.stay_gain_per_s
    velocity: FloatArray = gain * (eta - sigma) + terms.velocity_mps
    if params.mode == "vehicle":
        speed = math.sqrt(float(velocity @ velocity))
        if speed > params.centre_speed_max_mps:
            velocity = velocity * (params.centre_speed_max_mps / speed)
    return velocity


# --------------------------------------------------------------------------------------
# The tube
# --------------------------------------------------------------------------------------


class SpatiotemporalTube:
    """Γ(t) = B(σ(t), ρ(t)), advanced tick by tick from reported obstacles.

    σ(0) = s, t = 0. ``step(t_s, obstacles)`` integrates eq. (6) from the previous tick to
    ``t_s``; ``sample(obstacles)`` evaluates Γ at the current time without advancing.
    """

    __slots__ = (
        "_amax", "_cvel", "_d_act", "_d_act_o", "_d_act_w", "_dim", "_eta", "_goal", "_inflate",
        "_kernel", "_kmem_ids", "_kmem_k", "_kmem_v", "_kres", "_kst", "_last_radius",
        "_mem_ids", "_mem_lazy", "_mem_v",
        "_near", "_p", "_params", "_radius_rate", "_relw", "_rho_min", "_rollout_tube",
        "_side_bias", "_side_label", "_sigma", "_t", "_t_c",
        "_task", "_tick_limited", "_tick_overridden", "_vehicle", "_velocity", "_vmax",
        "_walls",
    )

    def __init__(
        self, task: ReachAvoidTask, params: TubeParams, kernel: KernelChoice = "auto"
    ) -> None:
        """``kernel``: "numpy" = the reference implementation in this module; "numba" = the
        compiled translation in tube_kernel.py (ValueError if numba is not importable);
        "auto" = numba when it is importable, else numpy. ``tube.kernel`` tells which."""
        validate_task(task)
        validate_params(params)
        validate_workspace(task, params)
        self._kernel: str = resolve_kernel(kernel, "tube")
        # The workspace X (T13): its faces join the obstacles as virtual balls (workspace.py)
        # (vehicle mode; paper mode ignores it like every other vehicle-mode extension)
        ws = task.workspace if params.mode == "vehicle" else None
        self._walls = None if ws is None else Walls(ws, params, task.dim)
        self._task = task
        self._params = params
        self._dim = task.dim
        self._eta = np.array(task.target_m, dtype=np.float64)
        # the point the centre dynamics pull toward: η, or a look-ahead detour (T16, set_goal)
        self._goal = self._eta.copy()
        self._sigma = np.array(task.start_m, dtype=np.float64)
        self._t = 0.0
        self._t_c = float(task.t_c_s)
        self._p = params.k1 * self._t_c  # exponent of the exact goal-term solution
        self._rho_min = params.rho_min_m
        self._vehicle = params.mode == "vehicle"
        # Activation distances: obstacles d_act (paper: ρ_max), the workspace faces their own
        # (T13); self._d_act = the larger, for the screens; per row: _Obs.act.
        self._d_act_o = _activation(params)
        self._d_act_w = params.wall_activation_distance_m if self._walls else self._d_act_o
        self._d_act = max(self._d_act_o, self._d_act_w)
        self._inflate = _inflation(params)
        self._vmax = params.centre_speed_max_mps if self._vehicle else math.inf
        self._relw = params.tangent_relative_weight if self._vehicle else 0.0
        self._mem_ids = np.zeros(0, dtype=np.int64)
        self._mem_v: FloatArray | None = np.zeros((0, self._dim))
        # v_j memory stored as its ingredients (ĝ, σ − o_j, ‖σ − o_j‖, c_j, s_j), see _active
        self._mem_lazy: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray] | None
        self._mem_lazy = None
        self._last_radius: float | None = None
        self._velocity = np.zeros(self._dim)
        # Side label L and weight λ of the look-ahead (T14, lookahead.py; 0 = none): every
        # tangent preference of the relative side choice gets + λ e_L (side_direction)
        self._side_label = 0
        self._side_bias = 0.0
        self._rollout_tube: SpatiotemporalTube | None = None  # numpy path's rollout copy
        self._radius_rate = 0.0
        self._near = False
        # Centre acceleration limit (vehicle mode only) and the centre velocity state σ̇
        # (the last sub-step's applied velocity; σ̇(0) = 0).
        a_c = params.centre_accel_max_mps2
        self._amax: float | None = float(a_c) if (self._vehicle and a_c is not None) else None
        self._cvel = np.zeros(self._dim)
        self._tick_limited = False
        self._tick_overridden = False
        # Compiled path: the state vector (parameters, η, σ, σ̇, tick velocity; updated in
        # place by the kernel, so _sigma / _cvel / _velocity are unused there) and the v_j
        # memory as buffers (capacity ≥ the largest obstacle count seen; the first _kmem_k
        # rows are the memory). _t, _near, _last_radius, _radius_rate stay Python values.
        self._kst: FloatArray | None = None
        self._kmem_ids = np.zeros(0, dtype=np.int64)
        self._kmem_v = np.zeros((0, self._dim))
        self._kmem_k = 0
        self._kres = np.zeros(0)
        if self._kernel == "numba":
            self._kres = np.zeros(_tk().S_LEN)  # the kernel's scalar results (overwritten)
            self._kst = _tk().state_vector(
                params, self._t_c, self._eta, self._sigma, self._cvel, self._velocity,
                self._walls)

    @staticmethod
    def _default_kernel() -> str:
        """The kernel a tube built without ``kernel=`` gets (tests switch the default)."""
        default = SpatiotemporalTube.__init__.__defaults__
        return resolve_kernel("auto" if not default else default[0], "tube")

    @property
    def kernel(self) -> str:
        """The implementation in use: "numba" (compiled) or "numpy" (reference)."""
        return self._kernel

    @property
    def t_s(self) -> float:
        return self._t

    @property
    def centre_m(self) -> FloatArray:
        if self._kst is not None:
            return self._kvec(1).copy()
        return self._sigma.copy()

    @property
    def last_radius_m(self) -> float | None:
        """ρ of the last tick (None before the first)."""
        return self._last_radius

    @property
    def side_label(self) -> int:
        """The look-ahead's side label L (0 = none; deviation T14, lookahead.py)."""
        return self._side_label

    def side_labels(self) -> tuple[int, ...]:
        """The valid side labels: 0 (none), then 1-2 in 2D, 1-4 in 3D (side_direction)."""
        return tuple(range(3 if self._dim == 2 else 5))

    def set_side(self, label: int, bias: float) -> None:
        """Pass every obstacle on side L from now on: the relative side choice's preference
        gets + λ·e_L, e_L ⟂ ĝ (side_direction), λ = ``bias``. Any unit v_j ⟂ m_j keeps the
        paper's guarantees (its proofs use only v_j·m_j = 0), so this chooses a side and
        nothing else. Vehicle mode with tangent_relative_weight > 0 only (elsewhere it has
        no effect, like the relative side choice itself)."""
        self._check_side_label(label)
        if not (math.isfinite(bias) and bias >= 0.0):
            raise ValueError(f"side bias must be finite and >= 0, got {bias!r}")
        self._side_label = int(label)
        self._side_bias = float(bias)
        if self._kst is not None:
            tk = _tk()
            self._kst[tk.P_SIDE_LABEL] = float(label)
            self._kst[tk.P_SIDE_BIAS] = float(bias)

    def _check_side_label(self, label: int) -> None:
        if label not in self.side_labels():
            raise ValueError(f"side label must be one of {self.side_labels()}, got {label!r}")

    @property
    def goal_m(self) -> FloatArray:
        """The point the centre dynamics pull toward: η, or the detour in force (set_goal)."""
        return self._goal.copy()

    def set_goal(self, point_m: FloatArray | None) -> None:
        """Pull the centre toward ``point_m`` instead of η from now on (None: η again).

        A look-ahead detour (deviation T16, lookahead.py): the goal term of eq. (6) and the
        goal direction ĝ of the tangent preference use this point; the radius (15), the
        certificate, the phase (t_c) and every prediction's score keep the real target η.
        While a detour is in force the tube does not converge to η by t_c (the caller drops
        it at t_c: SideSelector)."""
        if point_m is None:
            goal = self._eta.copy()
        else:
            goal = np.array(point_m, dtype=np.float64).reshape(-1)
            if goal.shape != (self._dim,) or not bool(np.isfinite(goal).all()):
                raise ValueError(f"goal point must be {self._dim} finite values, got {point_m!r}")
        self._goal = goal
        if self._kst is not None:
            self._kvec(0)[:] = goal  # the kernels' η slot is the dynamics' goal

    def detour_points(self, distance_m: float) -> FloatArray:
        """Candidate detour goals (T16): σ + ``distance_m``·d for each of
        ``detour_directions(ĝ)`` (ĝ toward the real target η), kept inside the workspace X
        shrunk by ``_DETOUR_WALL_MARGIN_M``. Shape (k, n): k = 7 in 2D, 13 in 3D."""
        if not (math.isfinite(distance_m) and distance_m > 0.0):
            raise ValueError(f"detour distance must be finite and > 0, got {distance_m!r}")
        sigma = self.centre_m
        to_eta = self._eta - sigma
        dist = _norm(to_eta)
        ghat = to_eta / dist if dist > 1e-9 else np.eye(self._dim)[0]
        points: FloatArray = sigma + float(distance_m) * detour_directions(ghat)
        if self._walls is not None:
            ws = self._task.workspace
            assert ws is not None
            lo = np.asarray(ws.lo_m, dtype=np.float64) + _DETOUR_WALL_MARGIN_M
            hi = np.asarray(ws.hi_m, dtype=np.float64) - _DETOUR_WALL_MARGIN_M
            points = np.clip(points, lo, np.maximum(hi, lo))
        return points

    def rollout(
        self, obstacles: ObstacleSet, label: int, bias: float, horizon_steps: int,
        step_s: float,
    ) -> tuple[float, float]:
        """Predict: fly a copy of the tube ``horizon_steps`` steps of ``step_s`` from its
        last tick with side label ``label`` (weight ``bias``) against ``obstacles`` at
        constant velocity (the workspace faces included). Returns (min ρ over the steps, or
        −inf as soon as a step's certificate (ρ ≤ min d̂, ρ > 0, centre margin > 0) fails;
        ‖σ − η‖ at the end). The tube itself is unchanged. Used by lookahead.SideSelector."""
        return self.rollouts(obstacles, (label,), bias, horizon_steps, step_s)[0]

    def rollouts(
        self, obstacles: ObstacleSet, labels: tuple[int, ...], bias: float,
        horizon_steps: int, step_s: float,
        prune: tuple[float, float] | None = None,
        goals: FloatArray | None = None,
    ) -> list[tuple[float, float]]:
        """``rollout`` for each of ``labels``, the inputs prepared once. In vehicle mode
        obstacles that cannot come within the activation distance of the predicted centre
        (d̂_j now > d_act + (v_max + ‖ȯ_j‖ + max(ρ̇_j, 0))·(horizon + report age)) are left
        out of the prediction: they would have θ_j = 0 on every predicted step (their share
        of the smooth-minimum radius (15) is below e^{−ν(d_act − ρ_max)} relative).

        ``prune = (w, margin)`` (vehicle mode; lookahead.SideSelector): branch and bound
        for the score min ρ − w·‖σ_end − η‖. ``labels[0]`` is the incumbent and is always
        flown to the end; a later label stops as soon as its score cannot exceed
        max(incumbent score + margin, best score so far) and reports min ρ = −inf (its
        score is then below both, so a selector that switches only to the best label and
        only past the margin decides exactly as without pruning; tested).

        ``goals`` (k, n), one row per label: the goal each prediction's centre dynamics pull
        toward (a detour, T16, set_goal); None = the goal in force for every label. The
        distance scored is always to the real target η."""
        for label in labels:
            self._check_side_label(label)
        if goals is not None:
            goals = np.ascontiguousarray(goals, dtype=np.float64)
            if goals.shape != (len(labels), self._dim) or not bool(np.isfinite(goals).all()):
                raise ValueError(f"rollouts goals must be finite, shape ({len(labels)}, "
                                 f"{self._dim}), got {goals!r}")
        else:
            goals = np.tile(self._goal, (len(labels), 1))
        if prune is not None and not (
                self._vehicle and float(prune[0]) >= 0.0 and float(prune[1]) >= 0.0):
            raise ValueError("rollouts(prune=(w, margin)) needs vehicle mode, w and "
                             f"margin ≥ 0, got {prune!r}")
        w_p, margin_p = (0.0, 0.0) if prune is None else (float(prune[0]), float(prune[1]))
        if self._kst is not None:  # the kernel filters the obstacles itself (_reachable_rows)
            tk = _tk()
            self._kernel_inputs(obstacles)
            std = _standard(obstacles)
            out = np.empty((len(labels), 2))
            status = tk.tube_rollouts(
                self._kst, self._t, self._near, std.t_s, std.centres_m, std.velocities_mps,
                std.radii_m, std.radius_rates_mps, std.ids, self._kmem_ids, self._kmem_v,
                self._kmem_k, np.array(labels, dtype=np.int64), float(bias),
                int(horizon_steps), float(step_s), prune is not None, w_p, margin_p,
                goals, self._eta, out)
            if status:  # (the kernel does not return a predicted centre: NaN)
                self._kernel_error(status, np.full(self._dim, math.nan), obstacles, self._t,
                                   self._t)
            return [(float(r), float(d)) for r, d in out.tolist()]
        obs = self._reachable(obstacles, horizon_steps * step_s)
        results: list[tuple[float, float]] = []

        def cutoff() -> float:
            """The score a label must still be able to reach (−inf: no pruning)."""
            if prune is None or not results:
                return -math.inf
            scores = [r - w_p * d for r, d in results]
            return max(scores[0] + margin_p, max(scores))
        clone = self._rollout_tube
        if clone is None:
            # predictions integrate without the stiffness cap (T15): it would cost up to
            # a quarter of the sub-step budget per 0.2 s step in dense scenes, for a
            # chatter that only the vehicle, not a prediction of ρ, suffers from
            clone = self._rollout_tube = SpatiotemporalTube(
                self._task, replace(self._params, stiffness_step_factor=0.0), "numpy")
        state = self._export_state()
        t0 = self._t
        horizon = int(horizon_steps)
        for label, goal in zip(labels, goals, strict=True):
            clone._import_state(state)
            clone.set_side(label, bias)
            clone.set_goal(goal)
            rmin = math.inf
            bound = cutoff()
            for k in range(1, horizon + 1):
                sample = clone.step(t0 + k * step_s, obs)
                cert = sample.certificate
                if not (cert.tube_clear and cert.radius_positive and cert.centre_margin_ok):
                    rmin = -math.inf
                    break
                rmin = min(rmin, sample.radius_m)
                if bound > -math.inf and k < horizon:  # as tube_kernel._rollout_one
                    lb = _norm(clone._sigma - self._eta) - self._vmax * (
                        horizon - k) * step_s * (1.0 + 1e-9)
                    if rmin - w_p * (lb if lb > 0.0 else 0.0) < bound:
                        rmin = -math.inf
                        break
            results.append((rmin, _norm(clone._sigma - self._eta)))
        return results

    def _reachable(self, obstacles: ObstacleSet, horizon_s: float) -> ObstacleSet:
        """The obstacles a prediction over ``horizon_s`` must see (rollouts)."""
        if not self._vehicle or obstacles.ids.shape[0] == 0:
            return obstacles
        _check_obstacles(obstacles, self._dim)
        span = horizon_s + abs(self._t - obstacles.t_s)
        c = obstacles.centres_m
        diff = c - self.centre_m
        dist = np.sqrt(_rowdot(diff, diff))
        dhat = dist - obstacles.radii_m - self._inflate
        v = obstacles.velocities_mps
        speed = np.sqrt(_rowdot(v, v))
        reach = self._d_act_o + self._vmax * span + (
            speed + np.maximum(obstacles.radius_rates_mps, 0.0)) * span
        keep = ~(dhat > reach)  # NaN rows are kept: the step reports them
        if bool(_ALL(keep)):
            return obstacles
        idx = keep.nonzero()[0]
        return ObstacleSet(
            t_s=obstacles.t_s, ids=obstacles.ids[idx], centres_m=c[idx],
            velocities_mps=v[idx], radii_m=obstacles.radii_m[idx],
            radius_rates_mps=obstacles.radius_rates_mps[idx])

    def _kvec(self, j: int) -> FloatArray:
        """Compiled path: η (0), σ (1), σ̇ state (2), tick velocity (3), views into _kst."""
        assert self._kst is not None
        o = _tk().P_LEN + j * self._dim
        return self._kst[o:o + self._dim]

    @property
    def task(self) -> ReachAvoidTask:
        return self._task

    @property
    def params(self) -> TubeParams:
        return self._params

    # ---------------------------------------------------------------- geometry of a pass
    def _pass(
        self, sigma: FloatArray, tau: float, ob: _Obs
    ) -> tuple[FloatArray, FloatArray, FloatArray, float]:
        """diff, dist, d̂ and min d̂ with obstacles extrapolated to ``tau``."""
        if ob.m == 0:
            return ob.empty2, ob.empty1, ob.empty1, math.inf
        dt_o = tau - ob.t_s
        diff = sigma - ob.c
        if dt_o != 0.0:
            diff -= dt_o * ob.v
        dist = np.sqrt((diff * diff) @ ob.ones)
        if dt_o != 0.0 and ob.rates:
            r = np.maximum(ob.r0 + dt_o * ob.rr, 0.0)
            if self._inflate:
                r += self._inflate
        else:
            r = ob.r_static
        dhat = dist - r
        dmin = float(_MIN_REDUCE(dhat))
        if math.isnan(dmin) or dmin == -math.inf:  # −inf: an infinite radius
            _raise_non_finite(ob.src, tau)
        return diff, dist, dhat, dmin

    def _certify(
        self, dhat: FloatArray, dmin: float, substeps: int, exhausted: bool, limited: bool,
        fallback: bool,
    ) -> tuple[float, TubeCertificate]:
        p = self._params
        rho = _radius_from_dhat(dhat, dmin, p.rho_max_m, p.nu_per_m, p.radius_cutoff_extra_m)
        margin = dmin - p.rho_min_m
        cert = TubeCertificate(
            tube_clear=rho <= dmin,
            radius_positive=rho > 0.0,
            centre_margin_ok=margin > 0.0,
            clearance_m=dmin - rho,
            centre_margin_m=margin,
            substeps=substeps,
            substep_budget_exhausted=exhausted,
            speed_limited=limited,
            fallback_step=fallback,
            accel_limited=self._tick_limited,
            accel_limit_overridden=self._tick_overridden,
        )
        return rho, cert

    def _active(
        self, sigma: FloatArray, goal: FloatArray,
        geo: tuple[FloatArray, FloatArray, FloatArray, float], ob: _Obs,
    ) -> _Terms | None:
        """Avoidance velocity Σ_j θ_j (k2 m_j + k3 v_j) of eqs. (6)-(7) over the active set.

        Common case (a goal direction exists and every v_j is the plain projection of ĝ,
        ‖p_j‖ ≥ _KEEP_SIDE_SIN): with c_j = m̂_j·ĝ and s_j = ‖p_j‖ = √(1 − c_j²),
        v_j = (ĝ − c_j m̂_j)/s_j, so the sum folds to α ĝ + Σ_j β_j (σ − o_j) with
        α = k3 Σ θ_j/s_j and β_j = θ_j (k2/gap_j³ − k3 c_j/(‖σ − o_j‖ s_j)): one k-vector
        pass, no (k, n) intermediates. v_j is then only stored lazily for the hysteresis
        (materialised if a later sub-step needs it). Otherwise: _tangents, as in
        avoidance_terms.
        """
        diff, dist, dhat, dmin = geo
        act = ob.act
        # (with faces, rows can be within the screen's d_act and still all inactive)
        idx = (dhat <= act).nonzero()[0] if dmin <= self._d_act else ob.no_ids
        if not idx.shape[0]:
            self._forget_sides(ob)
            return None
        p = self._params
        d = diff.take(idx, axis=0)
        dh = dhat.take(idx)
        di = dist.take(idx)
        gap = dh - p.rho_min_m
        if dmin - p.rho_min_m <= _GAP_FLOOR_M:  # = min_j gap_j: at/inside a margin: floor
            gap = np.maximum(gap, _GAP_FLOOR_M)
            dh = np.maximum(dh, _GAP_FLOOR_M)
            di = np.maximum(di, _DIST_FLOOR_M)
        theta = 1.0 / dh - 1.0 / (act if ob.act_scalar else act.take(idx))
        g3 = gap * gap * gap
        ids_a = ob.ids.take(idx)
        gn = _norm(goal)  # goal = η − σ
        has_goal = gn > _GOAL_FLOOR_M
        c_known: FloatArray | None = None
        relative = has_goal and self._relw > 0.0
        if relative:
            ghat = goal * (1.0 / gn)
        elif has_goal:
            ghat = goal * (1.0 / gn)
            c = (d @ ghat) / di
            q = 1.0 - c * c
            if float(_MIN_REDUCE(q)) >= _KEEP_SIDE_SIN * _KEEP_SIDE_SIN:
                s_ = np.sqrt(q)
                ts = theta / s_
                beta = theta * (p.k2 / g3) - ts * (p.k3 * c / di)
                velocity = beta @ d + (p.k3 * float(_ADD_REDUCE(ts))) * ghat
                self._mem_ids = ids_a  # sorted when (if ever) materialised
                self._mem_v = None
                self._mem_lazy = (ghat, d, di, c, s_)
                return _Terms(theta, g3, d, velocity, self._stiffness_of(theta, gap, g3, dh, di))
            c_known = c
        else:
            ghat = np.zeros_like(goal)
        mhat = d / di[:, None]
        m = d / g3[:, None]
        if relative:
            v = self._relative_tangents(ghat, mhat, ids_a, idx, ob)
        else:
            mem_ids, mem_v = self._memory()
            v = _tangents(ghat, mhat, ids_a, mem_ids, mem_v, has_goal, c_known)
        velocity = theta @ (p.k2 * m + p.k3 * v)
        self._remember(ids_a, v)
        return _Terms(theta, g3, d, velocity, self._stiffness_of(theta, gap, g3, dh, di))

    def _stiffness_of(self, theta: FloatArray, gap: FloatArray, g3: FloatArray,
                      dh: FloatArray, di: FloatArray) -> float:
        """L of the sub-step (T15), or 0 where the cap is off (stiffness_step_factor 0:
        TubeParams' default, the look-ahead's prediction clone): nothing to compute."""
        p = self._params
        return _stiffness(theta, gap, g3, dh, di, p) if p.stiffness_step_factor > 0.0 else 0.0

    def _forget_sides(self, ob: _Obs) -> None:
        """Nothing is active: drop the v_j memory (the hysteresis starts afresh)."""
        if self._mem_ids.shape[0]:
            self._mem_ids = ob.no_ids
            self._mem_v = ob.empty2
            self._mem_lazy = None

    def _relative_tangents(
        self, ghat: FloatArray, mhat: FloatArray, ids_a: IntArray, idx: IntArray, ob: _Obs,
    ) -> FloatArray:
        """v_j with the relative-velocity side choice (vehicle mode,
        ``tangent_relative_weight`` w > 0; a deviation from the paper, docs/tube.md T12).

        pref_j = ĝ + w·s_j·r̂_j, r_j = σ̇_prev − ȯ_j (σ̇_prev: the last tick's centre velocity,
        fixed over the tick's sub-steps, so the step stays a function of the tick's inputs),
        s_j = min(‖r_j‖/_REL_SPEED_FULL_MPS, 1); v_j = pref_j projected ⊥ m̂_j, normalised.
        Where that projection is shorter than _REL_MIN_NORM, v_j is the goal/hysteresis
        tangent of ``_tangents``. With ‖r_j‖ = 0 (a centre at rest next to a static
        obstacle) pref_j = ĝ: the paper's goal projection.
        """
        rel = self._velocity - ob.v.take(idx, axis=0)
        rn = np.sqrt(_rowdot(rel, rel))
        scale = (self._relw / _REL_SPEED_FULL_MPS) * np.minimum(
            1.0, _REL_SPEED_FULL_MPS / np.maximum(rn, 1e-300))  # w·s_j/‖r_j‖
        pref = ghat + scale[:, None] * rel
        if self._side_label:
            pref = pref + self._side_bias * side_direction(ghat, self._side_label)
        pp = pref - _rowdot(pref, mhat)[:, None] * mhat
        ppn = np.sqrt(_rowdot(pp, pp))
        strong = ppn >= _REL_MIN_NORM
        v = pp / np.maximum(ppn, _REL_MIN_NORM)[:, None]
        if not bool(_ALL(strong)):
            mem_ids, mem_v = self._memory()
            vt = _tangents(ghat, mhat, ids_a, mem_ids, mem_v, True)
            v = np.where(strong[:, None], v, vt)
        return v

    def _remember(self, ids_a: IntArray, v: FloatArray) -> None:
        """v_j per id for the hysteresis, as a sorted id array for searchsorted."""
        self._mem_lazy = None
        if ids_a.shape[0] > 1 and not bool(_ALL(ids_a[1:] > ids_a[:-1])):
            order = np.argsort(ids_a, kind="stable")
            self._mem_ids = ids_a[order]
            self._mem_v = v[order]
        else:
            self._mem_ids = ids_a
            self._mem_v = v

    def _memory(self) -> tuple[IntArray, FloatArray]:
        """(sorted ids, v_j) of the last active set, materialising a lazily stored one."""
        lazy = self._mem_lazy
        if lazy is not None:
            ghat, d, di, c, s_ = lazy
            v = (ghat - (c / di)[:, None] * d) / s_[:, None]
            self._remember(self._mem_ids, v)
        mem_v = self._mem_v
        assert mem_v is not None
        return self._mem_ids, mem_v

    # ---------------------------------------------------------------- public
    def sample(self, obstacles: ObstacleSet) -> TubeSample:
        """Γ at the current time (obstacles extrapolated to it), without advancing."""
        walls = self._walls
        if walls is None:
            return self._sample_now(obstacles)
        if self._kst is not None:  # the kernel adds the faces itself (tube_kernel._augment)
            return walls.certify(self._sample_now(obstacles))
        return walls.certify(self._sample_now(walls.augment(obstacles, self._sigma, 0.0)))

    def _sample_now(self, obstacles: ObstacleSet) -> TubeSample:
        if self._kst is not None:
            return self._sample_kernel(self._t, obstacles, False)
        ob = _Obs(obstacles, self._dim, self._inflate, self._d_act_o, self._d_act_w)
        geo = self._pass(self._sigma, self._t, ob)
        self._tick_limited = self._tick_overridden = False
        active = 0 if not geo[3] <= self._d_act else int(np.count_nonzero(geo[2] <= ob.act))
        rho, cert = self._certify(geo[2], geo[3], 0, False, False, False)
        if self._last_radius is None:
            self._last_radius = rho
        return TubeSample(
            t_s=self._t,
            centre_m=self._sigma.copy(),
            centre_velocity_mps=self._velocity.copy(),
            radius_m=rho,
            radius_rate_mps=self._radius_rate,
            phase="stay" if self._t >= self._t_c else "reach",
            active_obstacles=active,
            certificate=cert,
        )

    def _negligible_tick(self, t_s: float, obstacles: ObstacleSet) -> TubeSample:
        """A tick too short to integrate (dt ≤ 1e-12·max(1, |t_s|), the integrator's own
        "empty segment" threshold): σ and σ̇ are held, time advances to ``t_s`` and Γ(t_s) is
        certified against the obstacles extrapolated to ``t_s``. The tick-difference rates
        would divide by ~dt (1/dt overflows to inf for subnormal dt: NaN, or a ValueError
        from the acceleration limit), so the previous tick's rates are reported."""
        if self._kst is not None:
            return self._sample_kernel(t_s, obstacles, True)
        ob = _Obs(obstacles, self._dim, self._inflate, self._d_act_o, self._d_act_w)
        geo = self._pass(self._sigma, t_s, ob)
        self._tick_limited = self._tick_overridden = False
        rho, cert = self._certify(geo[2], geo[3], 0, False, False, False)
        d_act = self._d_act
        active = int(np.count_nonzero(geo[2] <= ob.act)) if geo[3] <= d_act else 0
        self._near = ob.near(geo[2], geo[3])
        self._last_radius = rho
        self._t = t_s
        return TubeSample(
            t_s=t_s,
            centre_m=self._sigma.copy(),
            centre_velocity_mps=self._velocity.copy(),
            radius_m=rho,
            radius_rate_mps=self._radius_rate,
            phase="stay" if t_s >= self._t_c else "reach",
            active_obstacles=active,
            certificate=cert,
        )

    def step(self, t_s: float, obstacles: ObstacleSet) -> TubeSample:
        """Advance σ from the previous tick to ``t_s`` and return Γ(t_s) with its certificate.

        Obstacles are as reported at ``obstacles.t_s`` and extrapolated with their velocities
        to every sub-step time (either direction). With ``task.workspace`` set, the faces of X
        near the centre are added to them (workspace.py) and Γ(t_s) ⊂ X is certified exactly.
        """
        walls = self._walls
        if walls is None:
            return self._step(t_s, obstacles)
        if self._kst is not None:  # the kernel adds the faces itself (tube_kernel._augment)
            return walls.certify(self._step(t_s, obstacles))
        dt = t_s - self._t
        return walls.certify(self._step(t_s, walls.augment(obstacles, self._sigma, dt)))

    def _step(self, t_s: float, obstacles: ObstacleSet) -> TubeSample:
        t0 = self._t
        dt = t_s - t0
        if not dt > 0.0:
            if not math.isfinite(t_s):
                raise ValueError(f"t_s must be finite, got {t_s!r}")
            if dt == 0.0:
                return self._sample_now(obstacles)
            raise ValueError(f"t_s must not go back in time: t_s={t_s!r} < tube time {t0!r}")
        if math.isinf(t_s):
            raise ValueError(f"t_s must be finite, got {t_s!r}")
        if dt <= _T_EPS_S * max(1.0, abs(t_s)):
            return self._negligible_tick(t_s, obstacles)
        if self._kst is not None:
            return self._step_kernel(float(t_s), obstacles)
        p = self._params
        ob = _Obs(obstacles, self._dim, self._inflate, self._d_act_o, self._d_act_w)
        rho_min = p.rho_min_m
        frac = p.substep_gap_fraction
        stiff_c = p.stiffness_step_factor
        t_c = self._t_c
        sigma0 = self._sigma
        reach = t0 < t_c
        amax = self._amax
        self._tick_limited = self._tick_overridden = False
        # Fast path (the common tick): one exact goal-only sub-step and ONE distance pass,
        # at the end. The start distances are bounded from the end ones by the triangle
        # inequality, d̂_j(t0) ≥ d̂_j(t_s) − ‖Δσ‖ − (‖ȯ_j‖ + |ρ̇_o,j|) dt, so if even that lower
        # bound shows nothing active at t0 and a gap the rule of the general path would have
        # stepped over in one go, the goal-only step *is* the general path's step, and the
        # end pass is both its exact re-check and the certificate's input.
        if not self._near and not (reach and t_s > t_c):
            goal = self._goal - sigma0
            cand, clipped, disp, disp_norm = self._propose(sigma0, goal, None, t0, dt, reach)
            if not math.isfinite(disp_norm):
                raise ValueError(f"tube centre became non-finite at t_s={t_s!r}: {cand!r}")
            if amax is not None:
                # Nothing is active at either end of this step (checked below before it is
                # accepted), so the braking envelope has nothing to check: limit and go.
                lim = self._accel_limit(disp, dt, amax)
                if lim is not None:
                    disp, disp_norm, _ = lim
                    cand = sigma0 + disp
                    self._tick_limited = True
            geo = self._pass(cand, t_s, ob)
            if ob.m == 0:
                if amax is not None:
                    self._cvel = disp * (1.0 / dt)
                return self._finish(t_s, dt, cand, geo, 1, False, clipped, False, ob, disp)
            crude = ob.crude_speed_bound()
            travel = disp_norm + crude * dt
            dmin_start_lb = geo[3] - travel
            # nothing active at t0: d̂_j(t0) ≥ d̂_j(t_s) − travel > act_j for every row j
            if (dmin_start_lb > ob.act) if ob.act_scalar else (
                    ob.slack(geo[2]) - travel > 0.0):
                vb = self._vmax if self._vehicle else self._speed_bound(goal, None, t0, reach)
                gmin_lb = dmin_start_lb - rho_min
                if frac * gmin_lb >= (vb + crude) * dt and travel < gmin_lb:
                    self._forget_sides(ob)
                    if amax is not None:
                        self._cvel = disp * (1.0 / dt)
                    return self._finish(t_s, dt, cand, geo, 1, False, clipped, False, ob, disp)
            self._tick_limited = False
        geo = self._pass(sigma0, t0, ob)
        h_floor = dt / p.max_substeps
        sigma = sigma0
        tau = t0
        n_sub = 0
        exhausted = limited = fallback = False
        while True:
            reach = tau < t_c
            split = reach and t_s > t_c  # the t_c boundary lies inside the rest of the tick
            seg_end = t_c if split else t_s
            seg = seg_end - tau
            if seg <= _T_EPS_S * max(1.0, abs(seg_end)):
                if split:  # land exactly on t_c
                    tau = t_c
                    continue
                break
            goal = self._goal - sigma
            terms = self._active(sigma, goal, geo, ob)
            a = None if terms is None else terms.velocity_mps
            last = n_sub >= p.max_substeps - (2 if split else 1)
            # Sub-step length: no obstacle may close more than `frac` of its gap, with the
            # closing speed bounded by ‖σ̇‖ + ‖ȯ_j‖ + |ρ̇_o,j| (triangle inequality).
            gmin = geo[3] - rho_min
            if ob.m == 0 or math.isinf(gmin):
                h = seg
            else:
                vb = self._vmax if self._vehicle else self._speed_bound(goal, a, tau, reach)
                if gmin <= 0.0:
                    h = h_floor  # already inside a margin: nothing to bound the step with
                elif frac * gmin >= (vb + ob.crude_speed_bound()) * seg:
                    h = seg  # cheap bound suffices (the common case)
                else:
                    so = ob.closing_speeds()
                    if self._vehicle:  # tighten before sub-stepping
                        tight = self._speed_bound(goal, a, tau, reach)
                        if amax is not None:  # the limited σ̇ stays within a·seg of σ̇_prev
                            cv = self._cvel
                            tight = max(tight, _norm(cv) + amax * seg)
                        vb = min(vb, tight)
                    if frac * gmin >= (vb + ob.so_max) * seg:
                        h = seg
                    else:
                        gaps = geo[2] - rho_min
                        h = frac * float(_MIN_REDUCE(gaps / np.maximum(vb + so, 1e-300)))
            # Stiffness (T15): h ≤ c/L keeps explicit Euler on eq. (6) from overshooting
            # the balance of goal and repulsion (the tick-rate chatter of σ̇ the vehicle
            # cannot follow). At most a quarter of the sub-step budget goes to it
            # (h ≥ 4 h_floor: the cost in dense scenes), the rest stays for the gap rule
            # and the halvings; never flagged as exhausted. Below c/L: see _propose's caller.
            if stiff_c > 0.0 and terms is not None and terms.stiffness > 0.0:
                h_cap = max(stiff_c / terms.stiffness, 4.0 * h_floor)
                if h_cap < h:
                    h = h_cap
            h_rule = h
            if last:
                if h < seg:
                    exhausted = True
                h = seg
            else:
                if h < h_floor and h < seg:  # the rule wants more sub-steps than the budget
                    h = h_floor
                    exhausted = True
                if h > seg:
                    h = seg
            # propose, verify exactly, halve if needed
            halvings = 0
            new_vel = None  # σ̇ applied over this sub-step (acceleration-limited tubes only)
            over = False
            while True:
                # Budget floor bound: the step is longer than the gap rule allows, so cap the
                # centre's displacement to what the rule would have allowed. Without the cap a
                # stiff eq. (6) (paper gains, gap → 0 makes m_j ~ 1/gap³) throws the centre
                # hundreds of metres in one Euler step. The integration then lags the ODE,
                # which substep_budget_exhausted reports.
                max_disp = None
                if h > h_rule and gmin > 0.0:
                    cap = frac * gmin - h * ob.so_max
                    if cap > 0.0:
                        max_disp = cap
                a_h = a
                if a is not None and terms is not None and stiff_c > 0.0 and (
                        h * terms.stiffness > stiff_c):
                    # the budget (or the last sub-step) left h·L > c: scale the avoidance
                    # velocity so that h·L_eff = c (T15), stable where Euler is not
                    a_h = a * (stiff_c / (h * terms.stiffness))
                cand, clipped, disp, dn = self._propose(sigma, goal, a_h, tau, h, reach,
                                                        max_disp)
                t_end = tau + h if h < seg else seg_end
                if amax is not None:
                    # Centre acceleration limit with a safety override: the limited σ̇ is
                    # used only if it keeps the braking envelope of every active obstacle,
                    # the budget-floor displacement cap and the exact re-check; otherwise
                    # the unlimited σ̇_d of eq. (6) is taken (flagged after the step).
                    lim = self._accel_limit(disp, h, amax)
                    if lim is not None:
                        ldisp, ldn, _ = lim
                        if max_disp is None or ldn <= max_disp:
                            lcand = sigma + ldisp
                            lgeo = self._pass(lcand, t_end, ob)
                            if self._brakes(lgeo, ldisp * (1.0 / h), h, amax, ob) and (
                                ob.m == 0 or self._acceptable(geo, lgeo, ldisp, ldn, h, ob)
                            ):
                                cand, disp, dn, cgeo = lcand, ldisp, ldn, lgeo
                                self._tick_limited = True
                                new_vel = (cand - sigma) * (1.0 / h)  # within a_c·h
                                break
                    # Unlimited σ̇_d: within a_c·h if the limit did not bind, else an override.
                    over = lim is not None
                cgeo = self._pass(cand, t_end, ob)
                if ob.m == 0 or self._acceptable(geo, cgeo, disp, dn, h, ob):
                    break
                if last or halvings >= _MAX_HALVINGS:
                    cand, cgeo = self._last_resort(sigma, geo, terms, tau, h, seg, seg_end, ob)
                    clipped = False
                    fallback = True
                    over = False  # measured below
                    new_vel = None
                    break
                h *= 0.5
                halvings += 1
                exhausted = True
            limited = limited or clipped
            if amax is not None:
                if new_vel is None:
                    new_vel = (cand - sigma) * (1.0 / h)
                    if fallback and not over:  # a last-resort step: measure what it did
                        dv = new_vel - self._cvel
                        # tolerance: rounding of (σ' − σ)/h on tiny sub-steps
                        tol = amax * h * 1e-9 + 1e-15 * (1.0 + float(np.abs(sigma).max())) / h
                        over = math.sqrt(float(dv @ dv)) > amax * h + tol
                    if over:
                        self._tick_overridden = True
                self._cvel = new_vel
            sigma = cand
            geo = cgeo
            tau = seg_end if h >= seg else tau + h
            n_sub += 1
        return self._finish(t_s, dt, sigma, geo, n_sub, exhausted, limited, fallback, ob)

    def _finish(
        self,
        t_s: float,
        dt: float,
        sigma: FloatArray,
        geo: tuple[FloatArray, FloatArray, FloatArray, float],
        n_sub: int,
        exhausted: bool,
        limited: bool,
        fallback: bool,
        ob: _Obs,
        disp: FloatArray | None = None,
    ) -> TubeSample:
        """Commit σ(t_s), certify Γ(t_s) with exact distances, build the sample.

        ``disp`` = σ(t_s) − σ(t0) when the caller already has it (and checked it finite).
        """
        if disp is None:
            disp = sigma - self._sigma
            if not math.isfinite(_norm(disp)):
                raise ValueError(f"tube centre became non-finite at t_s={t_s!r}: {sigma!r}")
        rho, cert = self._certify(geo[2], geo[3], n_sub, exhausted, limited, fallback)
        active = int(np.count_nonzero(geo[2] <= ob.act)) if geo[3] <= self._d_act else 0
        # Near an obstacle the fast path would fail next tick: skip its wasted pass.
        self._near = ob.near(geo[2], geo[3])
        t_c = self._t_c
        self._velocity = disp * (1.0 / dt)
        self._radius_rate = 0.0 if self._last_radius is None else (rho - self._last_radius) / dt
        self._last_radius = rho
        self._sigma = sigma
        self._t = t_s
        return TubeSample(
            t_s=t_s,
            centre_m=sigma.copy(),
            centre_velocity_mps=self._velocity.copy(),
            radius_m=rho,
            radius_rate_mps=self._radius_rate,
            phase="stay" if t_s >= t_c else "reach",
            active_obstacles=active,
            certificate=cert,
        )

    # ---------------------------------------------------------------- compiled path
    def _kernel_inputs(self, obstacles: ObstacleSet) -> None:
        """What _Obs checks in Python before the kernel (shapes, report time), and buffer
        capacity for the v_j memory."""
        _check_obstacles(obstacles, self._dim)
        if not math.isfinite(obstacles.t_s):
            raise ValueError(f"obstacles.t_s must be finite, got {obstacles.t_s!r}")
        m = obstacles.ids.shape[0] + (0 if self._walls is None else 2 * self._dim)
        if m > self._kmem_ids.shape[0]:
            cap = max(m, 16)
            k = self._kmem_k
            ids = np.zeros(cap, dtype=np.int64)
            v = np.zeros((cap, self._dim))
            ids[:k] = self._kmem_ids[:k]
            v[:k] = self._kmem_v[:k]
            self._kmem_ids, self._kmem_v = ids, v

    def _kernel_error(
        self, status: int, centre: FloatArray, obstacles: ObstacleSet, t_s: float, tau: float
    ) -> None:
        """Raise what the numpy path raises for a kernel status code (same messages)."""
        tk = _tk()
        if status == tk.ERR_SHAPE:
            _check_obstacles(obstacles, self._dim)
        elif status == tk.ERR_VALUES:
            if not math.isfinite(obstacles.t_s):
                raise ValueError(f"obstacles.t_s must be finite, got {obstacles.t_s!r}")
            _check_obstacle_values(obstacles)
        elif status == tk.ERR_DIST:
            _raise_non_finite(obstacles, tau)
        elif status == tk.ERR_IDS:
            assert self._walls is not None
            self._walls.augment(obstacles, self.centre_m, 0.0)  # raises its error
        elif status == tk.ERR_CENTRE:
            cand = centre[: self._dim].copy()
            raise ValueError(f"tube centre became non-finite at t_s={t_s!r}: {cand!r}")
        raise ValueError(f"tube kernel failed with status {status} at t_s={t_s!r}")

    def _sample_kernel(self, t_s: float, obstacles: ObstacleSet, advance: bool) -> TubeSample:
        """sample (advance False) / _negligible_tick (True) on the compiled kernel."""
        tk = _tk()
        self._kernel_inputs(obstacles)
        res = np.empty(tk.S_LEN)
        std = _standard(obstacles)  # (not the hot path: convert unconditionally)
        status = tk.tube_sample(
            self._kst, float(t_s), std.t_s, std.centres_m, std.velocities_mps, std.radii_m,
            std.radius_rates_mps, std.ids, float(t_s) - self._t if advance else 0.0, res,
        )
        if status:
            self._kernel_error(status, res, obstacles, t_s, float(res[tk.S_TAU]))
        rho, dmin, _, _, active, near, _, _ = res.tolist()
        self._tick_limited = self._tick_overridden = False
        cert = _certificate(rho, dmin, self._params.rho_min_m, 0, 0.0)
        if advance:
            self._near = near != 0.0
            self._last_radius = rho
            self._t = float(t_s)
        elif self._last_radius is None:
            self._last_radius = rho
        return make_tube_sample(
            t_s, self._kvec(1).copy(), self._kvec(3).copy(), rho, self._radius_rate,
            "stay" if t_s >= self._t_c else "reach", int(active), cert,
        )

    def _step_kernel(self, t_s: float, obstacles: ObstacleSet) -> TubeSample:
        """step after its time checks, on the compiled kernel (tube_kernel.tube_step).
        The kernel checks shapes, report time and values itself (status codes). Called
        through its C entry point, which checks dtypes (TypeError) but not the number of
        dimensions: checked here first."""
        n = self._dim
        centre = _EMPTY_VEC(n)
        velocity = _EMPTY_VEC(n)
        res = self._kres
        c, v, r0 = obstacles.centres_m, obstacles.velocities_mps, obstacles.radii_m
        rr, ids = obstacles.radius_rates_mps, obstacles.ids
        try:
            if c.ndim != 2 or v.ndim != 2 or r0.ndim != 1 or rr.ndim != 1 or ids.ndim != 1:
                raise TypeError("obstacle arrays with the wrong number of dimensions")
            status = _TUBE_STEP(self._kst, self._t, t_s, self._near, obstacles.t_s, c, v, r0,
                                rr, ids, self._kmem_ids, self._kmem_v, self._kmem_k, res,
                                centre, velocity)
        except (TypeError, AttributeError):  # other dtypes, non-arrays, dimensions, int time
            _check_obstacles(obstacles, n)  # wrong shapes: the ValueError
            std = _standard(obstacles)  # else convert and retry
            status = _TK.tube_step(
                self._kst, self._t, t_s, self._near, std.t_s, std.centres_m,
                std.velocities_mps, std.radii_m, std.radius_rates_mps, std.ids,
                self._kmem_ids, self._kmem_v, self._kmem_k, res, centre, velocity)
        if status:
            if status == _tk().ERR_CAPACITY:
                self._kernel_inputs(obstacles)
                return self._step_kernel(t_s, obstacles)
            self._kernel_error(status, centre, obstacles, t_s, float(res[_tk().S_TAU]))
        rho, dmin, n_sub, flags, active, near, _, mem_k = res.tolist()
        self._kmem_k = int(mem_k)
        self._near = near != 0.0
        last = self._last_radius
        rate = self._radius_rate = 0.0 if last is None else (rho - last) / (t_s - self._t)
        self._last_radius = rho
        self._t = t_s
        # _certificate inlined (this is the hot path); the sample by types.make_tube_sample
        margin = dmin - self._rho_min
        cert = _NEW(TubeCertificate)
        c0, c1, c2, c3, c4, c5, c6, c7, c8, c9, c10, c11, c12 = _CERT_SET
        f6, f7, f8, f9, f10 = _FLAG_BITS[flags]
        c0(cert, rho <= dmin)
        c1(cert, rho > 0.0)
        c2(cert, margin > 0.0)
        c3(cert, dmin - rho)
        c4(cert, margin)
        c5(cert, int(n_sub))
        c6(cert, f6)
        c7(cert, f7)
        c8(cert, f8)
        c9(cert, f9)
        c10(cert, f10)
        c11(cert, True)  # the workspace fields: set by _Walls.certify when X is set
        c12(cert, math.inf)
        return make_tube_sample(t_s, centre, velocity, rho, rate,
                                "stay" if t_s >= self._t_c else "reach", int(active), cert)

    # ---------------------------------------------------------------- state (tests)
    def _export_state(self) -> dict[str, Any]:
        """The integrator state, path-independent (tests: identical states on both
        kernels). The v_j memory is materialised."""
        if self._kst is not None:
            k = self._kmem_k
            mem_ids, mem_v = self._kmem_ids[:k].copy(), self._kmem_v[:k].copy()
            sigma, cvel, velocity = self._kvec(1), self._kvec(2), self._kvec(3)
        else:
            mem_ids, mem_v = self._memory()
            sigma, cvel, velocity = self._sigma, self._cvel, self._velocity
        return {
            "sigma": sigma.copy(), "cvel": cvel.copy(), "t": self._t, "near": self._near,
            "mem_ids": mem_ids.copy(), "mem_v": mem_v.copy(), "last_radius": self._last_radius,
            "velocity": velocity.copy(), "radius_rate": self._radius_rate,
        }

    def _import_state(self, state: dict[str, Any]) -> None:
        """Set the integrator state (``mem_ids`` sorted int64, ``mem_v`` matching rows)."""
        sigma = np.array(state["sigma"], dtype=np.float64)
        cvel = np.array(state["cvel"], dtype=np.float64)
        velocity = np.array(state["velocity"], dtype=np.float64)
        self._t = float(state["t"])
        self._near = bool(state["near"])
        self._last_radius = state["last_radius"]
        self._radius_rate = float(state["radius_rate"])
        mem_ids = np.array(state["mem_ids"], dtype=np.int64)
        mem_v = np.array(state["mem_v"], dtype=np.float64).reshape(-1, self._dim)
        if self._kst is not None:
            self._kvec(1)[:] = sigma
            self._kvec(2)[:] = cvel
            self._kvec(3)[:] = velocity
            self._kmem_ids, self._kmem_v, self._kmem_k = mem_ids, mem_v, int(mem_ids.shape[0])
        else:
            self._sigma, self._cvel, self._velocity = sigma, cvel, velocity
            self._mem_ids, self._mem_v, self._mem_lazy = mem_ids, mem_v, None

    # ---------------------------------------------------------------- integration pieces
    def _speed_bound(
        self, goal: FloatArray, a: FloatArray | None, tau: float, reach: bool
    ) -> float:
        """Bound on ‖σ̇‖ over a sub-step starting at ``tau`` (before any clip).

        The goal-only solution's speed k1 t_c ‖σ − η‖ (t_c − t)^{k1 t_c − 1}/(t_c − t_0)^{k1 t_c}
        decreases along the sub-step when k1 t_c ≥ 1, so its start value bounds it; the Euler
        avoidance velocity is constant over the sub-step. (For k1 t_c < 1 the exact re-check
        after the step still applies.)
        """
        gain = self._p / (self._t_c - tau) if reach else self._params.stay_gain_per_s
        vb = gain * _norm(goal)
        if a is not None:
            vb += _norm(a)
        return vb

    def _propose(
        self, sigma: FloatArray, goal: FloatArray, a: FloatArray | None, tau: float, h: float,
        reach: bool,
        max_disp_m: float | None = None,
    ) -> tuple[FloatArray, bool, FloatArray, float]:
        """σ after one sub-step: goal term exact, avoidance explicit Euler, speed clip.

        Returns (σ', clipped, Δσ, ‖Δσ‖).

        Reach phase: the goal-only ODE σ̇ = k1 t_c/(t_c − t)(η − σ) has the solution
        σ(t+h) = η + (σ − η)((t_c − t − h)/(t_c − t))^{k1 t_c}: no 1/(t_c − t) is ever formed
        with a small denominator. Stay phase: σ(t+h) = η + (σ − η) e^{−g h}.
        """
        if reach:
            rem = self._t_c - tau
            shrink = 0.0 if h >= rem else ((rem - h) / rem) ** self._p
        else:
            shrink = math.exp(-self._params.stay_gain_per_s * h)
        # Python floats: n = 2-3 elements, where numpy's per-call overhead dominates.
        f = 1.0 - shrink
        if a is None:
            dl = [g_i * f for g_i in goal.tolist()]
        else:
            dl = [g_i * f + h * a_i for g_i, a_i in zip(goal.tolist(), a.tolist(), strict=True)]
        dn = math.hypot(*dl)
        clipped = False
        if max_disp_m is not None and dn > max_disp_m:
            k = max_disp_m / dn
            dl = [x * k for x in dl]
            dn = max_disp_m
        if self._vehicle:
            limit = self._vmax * h
            if dn > limit:
                k = limit / dn
                dl = [x * k for x in dl]
                dn = limit
                clipped = True
        disp = np.array(dl)
        return sigma + disp, clipped, disp, dn

    def _accel_limit(
        self, disp: FloatArray, h: float, amax: float
    ) -> tuple[FloatArray, float, FloatArray] | None:
        """Acceleration-limited displacement over a sub-step of length ``h``, or None when
        the limit does not bind (then the caller keeps ``disp`` bit for bit, so the exact
        goal-term solution, and σ(t_c) = η, survive in clear scenes).

        σ̇_d = disp/h; applied σ̇ = σ̇_prev + clip_norm(σ̇_d − σ̇_prev, a_c·h). The result is
        a convex combination of σ̇_prev and σ̇_d, so it keeps the speed limit. Returns
        (Δσ, ‖Δσ‖, σ̇)."""
        prev = self._cvel
        inv_h = 1.0 / h
        budget = amax * h
        # Python floats (numpy's per-call overhead dominates for n = 2-3).
        pl = prev.tolist()
        dv = [d_i * inv_h - p_i for d_i, p_i in zip(disp.tolist(), pl, strict=True)]
        dvn = math.hypot(*dv)
        if dvn <= budget:
            return None
        k = budget / dvn
        vl = [p_i + e_i * k for p_i, e_i in zip(pl, dv, strict=True)]
        ol = [v_i * h for v_i in vl]
        return np.array(ol), math.hypot(*ol), np.array(vl)

    def _brakes(
        self,
        geo: tuple[FloatArray, FloatArray, FloatArray, float],
        vel: FloatArray,
        h: float,
        amax: float,
        ob: _Obs,
    ) -> bool:
        """Braking envelope at the end of a sub-step with the limited velocity σ̇ = ``vel``:
        every active obstacle j must satisfy gap_j > c_j²/(2 a_c) + c_j·h, with the closing
        speed c_j = −û_j·(σ̇ − ȯ_j) + ρ̇_o,j (û_j from o_j to σ) and gap_j = d̂_j − ρ_min.
        c_j²/(2 a_c) is the relative stopping distance under constant obstacle velocity;
        c_j·h covers the one sub-step before the next check can react.

        Small sets are evaluated whole and masked (fewer numpy calls than gathering the
        active subset); large ones on the active subset only. Same values either way."""
        diff, dist, dhat, dmin = geo
        d_act = self._d_act
        if ob.m == 0 or not dmin <= d_act:
            return True
        # Screen: c_j ≤ ‖σ̇‖ + ‖ȯ_j‖ + |ρ̇_o,j| ≤ C for every j, and need(c) grows with c > 0,
        # so if the smallest gap clears need(C) no obstacle can fail (the factor covers
        # rounding of the exact c_j below).
        ob.closing_speeds()
        big_c = (_norm(vel) + ob.so_max) * (1.0 + 1e-9)
        if dmin - self._params.rho_min_m > big_c * big_c * (0.5 / amax) + big_c * h:
            return True
        if ob.m <= _BRAKES_WHOLE_MAX:
            rel = ob.v - vel  # ȯ_j − σ̇
            c = _rowdot(diff, rel) / np.maximum(dist, _DIST_FLOOR_M)
            if ob.rates:
                c = c + ob.rr
            gap = dhat - self._params.rho_min_m
            need = c * c * (0.5 / amax) + c * h
            return not bool(_ANY((c > 0.0) & (gap <= need) & (dhat <= ob.act)))
        idx = (dhat <= ob.act).nonzero()[0]
        rel = ob.v.take(idx, axis=0) - vel
        c = _rowdot(diff.take(idx, axis=0), rel) / np.maximum(
            dist.take(idx), _DIST_FLOOR_M)
        if ob.rates:
            c = c + ob.rr.take(idx)
        gap = dhat.take(idx) - self._params.rho_min_m
        need = c * c * (0.5 / amax) + c * h
        return not bool(_ANY((c > 0.0) & (gap <= need)))

    def _acceptable(
        self,
        geo: tuple[FloatArray, FloatArray, FloatArray, float],
        cgeo: tuple[FloatArray, FloatArray, FloatArray, float],
        disp: FloatArray,
        disp_norm: float,
        h: float,
        ob: _Obs,
    ) -> bool:
        """No gap may reach ≤ 0 (a gap already ≤ 0 must not shrink), checked at the end of
        the sub-step and, when the end point looks close, along the whole linear segment."""
        rho_min = self._params.rho_min_m
        # Fast path: if the centre's travel plus any obstacle's travel and growth is below
        # the smallest start gap, no gap can have reached 0 anywhere along the sub-step.
        if disp_norm + h * ob.crude_speed_bound() < geo[3] - rho_min:
            return True
        ob.closing_speeds()
        if disp_norm + h * ob.so_max < geo[3] - rho_min:
            return True
        gaps_end = cgeo[2] - rho_min
        gaps_start = geo[2] - rho_min
        # Only a gap that was already ≤ 0 may (not) shrink; a positive one must stay > 0 along
        # the whole segment, even if it ends wider than it started (an obstacle crossing).
        not_worse = (gaps_start <= 0.0) & (gaps_end >= gaps_start)
        if cgeo[3] - rho_min <= 0.0 and not bool(_ALL((gaps_end > 0.0) | not_worse)):
            return False
        # Swept check: σ − o_j moves linearly over the sub-step, so its closest approach is
        # a clamped quadratic minimum; bound the radius by its larger end value.
        rel = disp - h * ob.v
        w0 = geo[0]
        s = np.minimum(np.maximum(-_rowdot(w0, rel) / np.maximum(
            _rowdot(rel, rel), 1e-300), 0.0), 1.0)
        w = w0 + s[:, None] * rel
        closest = np.sqrt(_rowdot(w, w))
        r_hi = np.maximum(geo[1] - geo[2], cgeo[1] - cgeo[2])  # max inflated radius
        gaps_swept = closest - r_hi - rho_min
        return bool(_ALL((gaps_swept > 0.0) | not_worse))

    def _last_resort(
        self,
        sigma: FloatArray,
        geo: tuple[FloatArray, FloatArray, FloatArray, float],
        terms: _Terms | None,
        tau: float,
        h: float,
        seg: float,
        seg_end: float,
        ob: _Obs,
    ) -> tuple[FloatArray, tuple[FloatArray, FloatArray, FloatArray, float]]:
        """Pure repulsion from the nearest obstacles, or hold; whichever leaves the larger
        minimum gap. The certificate then says what happened."""
        t_end = tau + h if h < seg else seg_end
        diff, dist, dhat, _ = geo
        if terms is not None and terms.theta.shape[0]:
            push = (terms.theta / terms.g3) @ terms.d  # Σ_j θ_j m_j
        else:
            j = int(np.argmin(dhat))
            push = diff[j] / max(float(dist[j]), _DIST_FLOOR_M)
        pn = math.sqrt(float(push @ push))
        candidates = [sigma]
        if pn > 0.0:
            if self._vehicle:
                speed = self._vmax
            else:
                ob.closing_speeds()
                speed = max(_PAPER_FALLBACK_SPEED_MPS, 2.0 * ob.so_max)
            candidates.insert(0, sigma + push * (speed * h / pn))
        best = None
        for c in candidates:
            g = self._pass(c, t_end, ob)
            if best is None or g[3] > best[1][3]:
                best = (c, g)
        assert best is not None
        return best


class _Terms:
    """The avoidance term of one sub-step (hot path): θ_j, gap_j³, σ − o_j, Σ (6)."""

    __slots__ = ("d", "g3", "stiffness", "theta", "velocity_mps")

    def __init__(
        self, theta: FloatArray, g3: FloatArray, d: FloatArray, velocity_mps: FloatArray,
        stiffness: float,
    ) -> None:
        self.stiffness = stiffness
        self.theta = theta
        self.g3 = g3
        self.d = d
        self.velocity_mps = velocity_mps


class _Obs:
    """One tick's obstacle arrays, unpacked once (attribute access is the hot path)."""

    __slots__ = ("_crude", "_rates", "_so", "act", "act_scalar", "c", "empty1", "empty2",
                 "ids", "m", "no_ids", "ones", "r0", "r_static", "rr", "so_max", "src", "t_s",
                 "v")

    def __init__(self, obstacles: ObstacleSet, dim: int, inflate: float, d_act_o: float,
                 d_act_w: float) -> None:
        _check_obstacles(obstacles, dim)
        self.src = obstacles
        self.t_s = obstacles.t_s
        self.c = obstacles.centres_m
        self.v = obstacles.velocities_mps
        self.r0 = obstacles.radii_m
        self.rr = obstacles.radius_rates_mps
        self.ids = obstacles.ids
        self.m = int(self.ids.shape[0])
        # Per-row activation distance: the workspace faces (ids < 0, T13) their own
        self.act: Any = d_act_o
        self.act_scalar = True
        if d_act_w != d_act_o and self.m and int(self.ids.min()) < 0:
            self.act = np.where(self.ids < 0, d_act_w, d_act_o)
            self.act_scalar = False
        self._rates: bool | None = None  # any radius rate ≠ 0; evaluated on first need
        self.r_static: Any = self.r0 + inflate if inflate else self.r0
        self.empty1, self.empty2, self.ones = _empties(dim)
        self.no_ids = _NO_IDS
        self._so: FloatArray | None = None
        self.so_max = 0.0
        self._crude = -1.0
        # Values: the fast path needs the crude speed bound anyway, so it doubles as a screen.
        _check_obstacle_values(obstacles, self.crude_speed_bound() if self.m else 0.0)

    def slack(self, dhat: FloatArray) -> float:
        """min_j (d̂_j − act_j): > 0 ⇔ no row is active (rows with their own activation)."""
        return float(_MIN_REDUCE(dhat - self.act))

    def near(self, dhat: FloatArray, dmin: float) -> bool:
        """Within act_j + _FAST_PATH_SKIP_M of some row: the fast path would fail next tick."""
        if self.act_scalar:
            return bool(dmin <= self.act + _FAST_PATH_SKIP_M)
        return self.slack(dhat) <= _FAST_PATH_SKIP_M

    @property
    def rates(self) -> bool:
        r = self._rates
        if r is None:
            r = self._rates = bool(self.m and np.count_nonzero(self.rr))
        return r

    def crude_speed_bound(self) -> float:
        """A cheap bound ≥ max_j (‖ȯ_j‖ + |ρ̇_o,j|): the Frobenius norms (one reduction)."""
        if self._so is not None:
            return self.so_max
        if self._crude < 0.0:
            v = self.v.ravel()
            crude = math.sqrt(float(v @ v))
            if self.rates:
                crude += math.sqrt(float(self.rr @ self.rr))
            self._crude = crude
        return self._crude

    def closing_speeds(self) -> FloatArray:
        """‖ȯ_j‖ + |ρ̇_o,j| per obstacle (computed once per tick, on demand)."""
        so = self._so
        if so is None:
            so = np.sqrt(_rowdot(self.v, self.v))
            if self.rates:
                so = so + np.abs(self.rr)
            self._so = so
            self.so_max = float(_MAX_REDUCE(so)) if self.m else 0.0
        return so


_TK: Any = None  # stt_offboard.core.tube_kernel once its kernels are loaded (first use)
_TUBE_STEP: Any = None


def _tk() -> Any:
    """The compiled-kernel module, its kernels loaded from the disk cache (or compiled, the
    first time) on first use rather than at import: numpy-only users never pay for it."""
    global _TK, _TUBE_STEP
    if _TK is None:
        _tube_kernel.load()  # compile or load from the disk cache, then lock the types
        _TK, _TUBE_STEP = _tube_kernel, _tube_kernel.STEP_ENTRY
    return _TK


def _standard(obstacles: ObstacleSet) -> ObstacleSet:
    """The report as writable float64 / int64 C-contiguous copies: the compiled kernels'
    types (read-only or strided inputs included)."""
    f, i = np.float64, np.int64
    return ObstacleSet(
        float(obstacles.t_s),
        np.array(obstacles.ids, dtype=i, order="C"),
        np.array(obstacles.centres_m, dtype=f, order="C"),
        np.array(obstacles.velocities_mps, dtype=f, order="C"),
        np.array(obstacles.radii_m, dtype=f, order="C"),
        np.array(obstacles.radius_rates_mps, dtype=f, order="C"),
    )


# TubeCertificate built through its slot descriptors (as types.make_tube_sample builds
# TubeSample): the same object as the frozen dataclass's __init__ builds (tests:
# test_tube_kernel.py), at half the cost of its object.__setattr__ per field (the compiled
# tick is ~2 µs of numbers, so this matters).
_NEW = object.__new__
_CERT_SET = tuple(getattr(TubeCertificate, f).__set__ for f in TubeCertificate.__slots__)


# tube_kernel's F_* bits (exhausted 1, limited 2, fallback 4, accel_limited 8, overridden 16),
# keyed by the float the kernel stores them as
_FLAG_BITS = {float(f): tuple(bool(f & (1 << b)) for b in range(5)) for f in range(32)}
_EMPTY_VEC = np.empty


def _certificate(rho: float, dmin: float, rho_min: float, substeps: int, flags: float
                 ) -> TubeCertificate:
    """numpy: SpatiotemporalTube._certify, from ρ, min d̂ and tube_kernel's F_* flag bits."""
    margin = dmin - rho_min
    c = _NEW(TubeCertificate)
    s0, s1, s2, s3, s4, s5, s6, s7, s8, s9, s10, s11, s12 = _CERT_SET
    s0(c, rho <= dmin)
    s1(c, rho > 0.0)
    s2(c, margin > 0.0)
    s3(c, dmin - rho)
    s4(c, margin)
    s5(c, substeps)
    f6, f7, f8, f9, f10 = _FLAG_BITS[flags]
    s6(c, f6)
    s7(c, f7)
    s8(c, f8)
    s9(c, f9)
    s10(c, f10)
    s11(c, True)  # the workspace fields: set by _Walls.certify when X is set
    s12(c, math.inf)
    return c


_NO_IDS = np.zeros(0, dtype=np.int64)
_MIN_REDUCE = np.minimum.reduce
_MAX_REDUCE = np.maximum.reduce
_ADD_REDUCE = np.add.reduce
_ANY = np.logical_or.reduce  # bool arrays: same result as .any(), without the Python wrapper
_ALL = np.logical_and.reduce
_EMPTY: dict[int, tuple[FloatArray, FloatArray, FloatArray]] = {}


def _rowdot(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise dot products of two (k, n) arrays: one multiply and one matmul with ones
    (half the cost of einsum's dispatch at these sizes)."""
    out: FloatArray = (a * b) @ _empties(a.shape[1])[2]
    return out


def _norm(v: FloatArray) -> float:
    """‖v‖ of a short (2-3 element) vector in Python floats (hypot: no numpy call)."""
    return math.hypot(*v.tolist())


def _empties(dim: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Shared constant arrays (never written to): empty (0,), empty (0, n), ones (n,)."""
    e = _EMPTY.get(dim)
    if e is None:
        e = _EMPTY[dim] = (np.zeros(0), np.zeros((0, dim)), np.ones(dim))
    return e


def with_overrides(params: TubeParams, **changes: Any) -> TubeParams:
    """``dataclasses.replace`` that validates the result."""
    out = replace(params, **changes)
    validate_params(out)
    return out


def warm_up() -> None:
    """Compile the tube's numba kernels (2D and 3D, step and sample) so that the first
    flight tick does not pay for it; the runtime calls this before arming. No-op without
    numba. The first compile in a fresh environment takes 17-26 s on the development VM
    (docs/tube.md, "Performance"); the result is cached on disk (numba ``cache=True``: next
    to the package, or numba's user cache directory if that is read-only), so later process
    starts only load it (0.3-0.6 s). The first numba tube of a process loads the kernels
    too; call this to move that before arming."""
    if not HAVE_NUMBA:
        return
    # VEHICLE_TUBE (the conservative flight profile's base) has every vehicle option on (centre
    # acceleration limit, relative side choice, stiffness cap): the warm-up runs a flight's paths
    for dim in (2, 3):
        target = (6.0,) + (0.0,) * (dim - 1)
        task = ReachAvoidTask((0.0,) * dim, 1.0, target, 1.0, 1.0)
        centres = np.zeros((3, dim))
        centres[:, 0] = (1.6, 3.0, 4.5)
        centres[1, 1] = 0.3
        velocities = np.zeros((3, dim))
        velocities[:, 1] = (0.2, -0.2, 0.0)
        obs = ObstacleSet(0.0, np.array([3, 1, 2], dtype=np.int64), centres, velocities,
                          np.full(3, 0.4), np.array([0.0, 0.01, 0.0]))
        for params in (VEHICLE_TUBE, PAPER_PARAMS_3D):
            tube = SpatiotemporalTube(task, params, kernel="numba")
            tube.sample(obs)
            for k in range(1, 60):
                tube.step(0.02 * k, obs)
