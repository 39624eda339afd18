"""Online spatiotemporal tube Γ(t) = B(σ(t), ρ(t)) of paper §3, safe in discrete time.

Paper: R. Das, S. Upadhyay, P. Jagtap, "Real-Time Spatiotemporal Tubes for Dynamic Unsafe
Sets" (shared/paper/real_time_stt.tex). Equation numbers refer to it: (6) centre dynamics,
(7) switch θ_j, (9) smooth-minimum distance, (10) the ball Γ, (15) closed-form radius,
Theorem 3.1 (tube properties).

What the paper proves is a property of the continuous-time ODE. A 50 Hz implementation has
to earn it again, so the tube:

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

One implementation: the algorithm is ``tube_kernel.py`` (numba kernels; where numba is not
importable or ``STT_OFFBOARD_NO_NUMBA`` is set, ``_jit.kernel`` leaves the same functions
plain Python, ``SpatiotemporalTube.kernel == "python"``). This module is the stateful
wrapper: the kernel's status codes as errors naming the input (the checks themselves are
validation.py's and ``ObstacleSet.validated``'s), the kernel's state vector and v_j memory
buffers, the look-ahead API (side label, goal, rollouts) and the TubeSample /
TubeCertificate built from the kernel's outputs. The tests check the kernel against an
independent oracle, tests/core/_tube_reference.py. ``warm_up()`` compiles (first time
~25 s, then cached on disk) before arming.
Design notes and deviations: docs/tube.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from stt_offboard.core import tube_kernel as _tube_kernel
from stt_offboard.core._jit import HAVE_NUMBA
from stt_offboard.core.tube_constants import _T_EPS_S, VEHICLE_TUBE
from stt_offboard.core.tube_geometry import _side_direction
from stt_offboard.core.types import (
    FloatArray,
    ObstacleSet,
    ReachAvoidTask,
    TubeCertificate,
    TubeParams,
    TubeSample,
    make_tube_sample,
)
from stt_offboard.core.validation import validate_params, validate_task, validated_obstacles
from stt_offboard.core.workspace import Walls, refuse_negative_ids, validate_workspace

__all__ = [
    "PAPER_PARAMS_2D",
    "PAPER_PARAMS_3D",
    "SpatiotemporalTube",
    "detour_directions",
    "side_direction",
    "validate_params",
    "validate_task",
    "warm_up",
]

# normalisation; integrated literally the centre jumps to η within the first tick.
PAPER_PARAMS_2D = TubeParams(
    rho_max_m=0.9, rho_min_m=0.1, nu_per_m=8.0, k1=600.0, k2=600.0, k3=600.0, mode="paper"
)
PAPER_PARAMS_3D = TubeParams(
    rho_max_m=0.9, rho_min_m=0.1, nu_per_m=8.0, k1=300.0, k2=1000.0, k3=300.0, mode="paper"
)



# The kernel's side direction, called from Python (detour candidates): as plain Python, so a
# detour never compiles a specialisation mid-flight (same source; numba keeps it as py_func)
_SIDE_DIRECTION = getattr(_side_direction, "py_func", _side_direction)


def side_direction(ghat: FloatArray, label: int) -> FloatArray:
    """Unit e_L ⟂ ĝ of side label L ≥ 1 (look-ahead, T14). 2D: L = 1/2 → ±R90 ĝ (left /
    right of the way to the goal); 3D: L = 1/2 → ±e1, 3/4 → ±e2, e1 the first least-aligned
    world axis projected ⟂ ĝ, e2 = ĝ × e1. The kernel's tangent preference uses the same
    function (tube_geometry._side_direction)."""
    g = np.asarray(ghat, dtype=np.float64)
    out = np.empty(g.shape[0])
    _SIDE_DIRECTION(g, int(label), out)
    return out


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


# --------------------------------------------------------------------------------------
# The tube
# --------------------------------------------------------------------------------------


class SpatiotemporalTube:
    """Γ(t) = B(σ(t), ρ(t)), advanced tick by tick from reported obstacles.

    σ(0) = s, t = 0. ``step(t_s, obstacles)`` integrates eq. (6) from the previous tick to
    ``t_s``; ``sample(obstacles)`` evaluates Γ at the current time without advancing. The
    arithmetic is tube_kernel.py's; this class holds its state between ticks.
    """

    __slots__ = (
        "_dim", "_eta", "_goal", "_kmem_ids", "_kmem_k", "_kmem_v", "_kres", "_kst",
        "_last_radius", "_near", "_params", "_radius_rate", "_rho_min", "_side_bias",
        "_side_label", "_t", "_t_c", "_task", "_vehicle", "_walls",
    )

    def __init__(self, task: ReachAvoidTask, params: TubeParams) -> None:
        validate_task(task)
        validate_params(params)
        validate_workspace(task, params)
        # The workspace X (T13): its faces join the obstacles as virtual balls (the kernel's
        # _augment; Walls holds X and certifies Γ ⊂ X). Vehicle mode only: paper mode ignores
        # it like every other vehicle-mode extension.
        ws = task.workspace if params.mode == "vehicle" else None
        self._walls = None if ws is None else Walls(ws, params)
        self._task = task
        self._params = params
        self._dim = task.dim
        self._eta = np.array(task.target_m, dtype=np.float64)
        # the point the centre dynamics pull toward: η, or a look-ahead detour (T16, set_goal)
        self._goal = self._eta.copy()
        self._t = 0.0
        self._t_c = float(task.t_c_s)
        self._rho_min = params.rho_min_m
        self._vehicle = params.mode == "vehicle"
        self._last_radius: float | None = None
        # Side label L and weight λ of the look-ahead (T14, lookahead.py; 0 = none)
        self._side_label = 0
        self._side_bias = 0.0
        self._radius_rate = 0.0
        self._near = False  # the last tick ended near an obstacle: the kernel skips its fast path
        # The kernel's state vector (parameters, η, σ, σ̇ state, tick velocity, X; updated in
        # place by the kernel; σ(0) = s, σ̇(0) = 0) and the v_j memory as buffers (capacity ≥
        # the largest obstacle count seen; the first _kmem_k rows are the memory).
        # _t, _near, _last_radius, _radius_rate stay Python values.
        self._kmem_ids = np.zeros(0, dtype=np.int64)
        self._kmem_v = np.zeros((0, self._dim))
        self._kmem_k = 0
        tk = _tk()
        self._kres = np.zeros(tk.S_LEN)  # the kernel's scalar results (overwritten)
        zeros = np.zeros(self._dim)
        self._kst: FloatArray = tk.state_vector(
            params, self._t_c, self._eta, np.array(task.start_m, dtype=np.float64), zeros,
            zeros, self._walls)

    @property
    def kernel(self) -> str:
        """How the kernels run here: "numba" (compiled) or "python" (numba not importable
        or disabled by STT_OFFBOARD_NO_NUMBA: the same source, uncompiled)."""
        return "numba" if HAVE_NUMBA else "python"

    @property
    def t_s(self) -> float:
        return self._t

    @property
    def centre_m(self) -> FloatArray:
        return self._kvec(1).copy()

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
        self._kvec(0)[:] = goal  # the kernels' η slot is the dynamics' goal

    def detour_points(self, distance_m: float) -> FloatArray:
        """Candidate detour goals (T16): σ + ``distance_m``·d for each of
        ``detour_directions(ĝ)`` (ĝ toward the real target η), kept inside the workspace X
        shrunk by ``_DETOUR_WALL_MARGIN_M``. Shape (k, n): k = 7 in 2D, 13 in 3D."""
        if not (math.isfinite(distance_m) and distance_m > 0.0):
            raise ValueError(f"detour distance must be finite and > 0, got {distance_m!r}")
        sigma = self.centre_m
        to_eta = self._eta - sigma
        dist = math.hypot(*to_eta.tolist())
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
        # the kernel filters the obstacles itself (_reachable_rows) and predicts without the
        # stiffness cap (T15): it would cost up to a quarter of the sub-step budget per 0.2 s
        # step in dense scenes, for a chatter only the vehicle, not a prediction of ρ, suffers
        tk = _tk()
        out = np.empty((len(labels), 2))
        labels_a = np.array(labels, dtype=np.int64)

        def call(o: ObstacleSet) -> int:
            status: int = tk.tube_rollouts(
                self._kst, self._t, self._near, o.t_s, o.centres_m, o.velocities_mps,
                o.radii_m, o.radius_rates_mps, o.ids, self._kmem_ids, self._kmem_v,
                self._kmem_k, labels_a, float(bias), int(horizon_steps), float(step_s),
                prune is not None, w_p, margin_p, goals, self._eta, out)
            return status

        status = self._call(call, obstacles)
        if status:  # (the kernel does not return a predicted centre: NaN)
            self._kernel_error(status, np.full(self._dim, math.nan), obstacles, self._t,
                               self._t)
        return [(float(r), float(d)) for r, d in out.tolist()]

    def _kvec(self, j: int) -> FloatArray:
        """η (0), σ (1), σ̇ state (2), tick velocity (3): views into the state vector."""
        o = _tk().P_LEN + j * self._dim
        return self._kst[o:o + self._dim]

    @property
    def task(self) -> ReachAvoidTask:
        return self._task

    @property
    def params(self) -> TubeParams:
        return self._params

    # ---------------------------------------------------------------- public
    def sample(self, obstacles: ObstacleSet) -> TubeSample:
        """Γ at the current time (obstacles extrapolated to it), without advancing."""
        sample = self._sample_kernel(self._t, obstacles, False)
        # the kernel adds the faces of X itself (tube_kernel._augment); Walls certifies Γ ⊂ X
        return sample if self._walls is None else self._walls.certify(sample)

    def step(self, t_s: float, obstacles: ObstacleSet) -> TubeSample:
        """Advance σ from the previous tick to ``t_s`` and return Γ(t_s) with its certificate.

        Obstacles are as reported at ``obstacles.t_s`` and extrapolated with their velocities
        to every sub-step time (either direction). With ``task.workspace`` set, the faces of X
        near the centre are added to them (the kernel's tube_obstacles._augment)
        and Γ(t_s) ⊂ X is certified exactly.
        """
        sample = self._step(t_s, obstacles)
        return sample if self._walls is None else self._walls.certify(sample)

    def _step(self, t_s: float, obstacles: ObstacleSet) -> TubeSample:
        t0 = self._t
        dt = t_s - t0
        if not dt > 0.0:
            if not math.isfinite(t_s):
                raise ValueError(f"t_s must be finite, got {t_s!r}")
            if dt == 0.0:
                return self._sample_kernel(t0, obstacles, False)
            raise ValueError(f"t_s must not go back in time: t_s={t_s!r} < tube time {t0!r}")
        if math.isinf(t_s):
            raise ValueError(f"t_s must be finite, got {t_s!r}")
        if dt <= _T_EPS_S * max(1.0, abs(t_s)):
            # A tick too short to integrate (the integrator's own "empty segment"
            # threshold): σ and σ̇ are held, time advances to t_s and Γ(t_s) is certified
            # against the obstacles extrapolated to t_s. The tick-difference rates would
            # divide by ~dt (1/dt overflows to inf for subnormal dt), so the previous tick's
            # rates are reported.
            return self._sample_kernel(t_s, obstacles, True)
        return self._step_kernel(float(t_s), obstacles)

    # ---------------------------------------------------------------- the kernel calls
    def _reserve(self, m: int) -> None:
        """v_j memory buffer capacity for ``m`` reported obstacles (and X's faces)."""
        m += 0 if self._walls is None else 2 * self._dim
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
        """Raise the ValueError of a kernel status code (the messages name the input)."""
        tk = _tk()
        if status in (tk.ERR_SHAPE, tk.ERR_VALUES, tk.ERR_DIST):
            # the kernel checks its inputs itself (shapes: memory safety, numba does not
            # bounds-check); a set that did not come through ObstacleSet.validated gets the
            # entry's message here
            validated_obstacles(obstacles, self._dim)
            if status == tk.ERR_DIST:  # valid inputs whose distances overflowed at τ
                raise ValueError(f"obstacle distances are not finite at t_s={tau!r}")
        elif status == tk.ERR_IDS:
            refuse_negative_ids(obstacles.ids)
        elif status == tk.ERR_CENTRE:
            cand = centre[: self._dim].copy()
            raise ValueError(f"tube centre became non-finite at t_s={t_s!r}: {cand!r}")
        raise ValueError(f"tube kernel failed with status {status} at t_s={t_s!r}")

    def _sample_kernel(self, t_s: float, obstacles: ObstacleSet, advance: bool) -> TubeSample:
        """sample (advance False) / a negligible tick (True) on the kernel (tube_sample)."""
        tk = _tk()
        res = np.empty(tk.S_LEN)
        dt = float(t_s) - self._t if advance else 0.0

        def call(o: ObstacleSet) -> int:
            status: int = tk.tube_sample(self._kst, float(t_s), o.t_s, o.centres_m,
                                         o.velocities_mps, o.radii_m, o.radius_rates_mps,
                                         o.ids, dt, res)
            return status

        status = self._call(call, obstacles)
        if status:
            self._kernel_error(status, res, obstacles, t_s, float(res[tk.S_TAU]))
        rho, dmin, _, _, active, near, _, _ = res.tolist()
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

    def _call(self, call: Callable[[ObstacleSet], int], obstacles: ObstacleSet) -> int:
        """``call`` (a sample or rollout kernel) on the set as it is when the compiled
        kernel takes its types (what ObstacleSet.validated builds; numba's dispatcher checks
        dtypes and dimensions), else on validated's conversion of it. Without numba always
        the conversion, so the plain function runs on the compiled path's numbers."""
        if HAVE_NUMBA:
            o, n = obstacles, self._dim
            try:
                m = o.ids.shape[0]
                # memory safety: unlike tube_step, these kernels check the shapes only with
                # a workspace (numba does not bounds-check); others take validated's error
                if (o.centres_m.shape == (m, n) and o.velocities_mps.shape == (m, n)
                        and o.radii_m.shape == (m,) and o.radius_rates_mps.shape == (m,)):
                    self._reserve(m)
                    return call(o)
            except (TypeError, AttributeError, IndexError):  # other types, int time, ...
                pass
        std = validated_obstacles(obstacles, self._dim)
        self._reserve(std.ids.shape[0])
        return call(std)

    def _step_kernel(self, t_s: float, obstacles: ObstacleSet) -> TubeSample:
        """step after its time checks, on the kernel (tube_kernel.tube_step). The kernel
        checks shapes itself (memory safety: numba does not bounds-check) and screens the
        values (status codes; a validated set passes). Compiled, it is called through its C
        entry point, which checks dtypes (TypeError) but not the number of dimensions:
        checked here first (memory safety). A set of other types, and every set without
        numba (no entry point: the plain function runs on the compiled path's numbers),
        goes through ObstacleSet.validated first."""
        n = self._dim
        centre = _EMPTY_VEC(n)
        velocity = _EMPTY_VEC(n)
        res = self._kres
        c, v, r0 = obstacles.centres_m, obstacles.velocities_mps, obstacles.radii_m
        rr, ids = obstacles.radius_rates_mps, obstacles.ids
        try:
            if _TUBE_STEP is None or (c.ndim != 2 or v.ndim != 2 or r0.ndim != 1
                                      or rr.ndim != 1 or ids.ndim != 1):
                raise TypeError("no entry point, or obstacle arrays with the wrong ndim")
            status = _TUBE_STEP(self._kst, self._t, t_s, self._near, obstacles.t_s, c, v, r0,
                                rr, ids, self._kmem_ids, self._kmem_v, self._kmem_k, res,
                                centre, velocity)
        except (TypeError, AttributeError):  # other dtypes, non-arrays, dimensions, int time
            std = validated_obstacles(obstacles, n)  # bad shapes or values: the entry's ValueError
            self._reserve(std.ids.shape[0])
            status = _TK.tube_step(
                self._kst, self._t, t_s, self._near, std.t_s, std.centres_m,
                std.velocities_mps, std.radii_m, std.radius_rates_mps, std.ids,
                self._kmem_ids, self._kmem_v, self._kmem_k, res, centre, velocity)
        if status:
            if status == _tk().ERR_CAPACITY:
                self._reserve(obstacles.ids.shape[0])
                return self._step_kernel(t_s, obstacles)
            self._kernel_error(status, centre, obstacles, t_s, float(res[_tk().S_TAU]))
        rho, dmin, n_sub, flags, active, near, _, mem_k = res.tolist()
        self._kmem_k = int(mem_k)
        self._near = near != 0.0
        last = self._last_radius
        rate = self._radius_rate = 0.0 if last is None else (rho - last) / (t_s - self._t)
        self._last_radius = rho
        self._t = t_s
        cert = _certificate(rho, dmin, self._rho_min, int(n_sub), flags)
        return make_tube_sample(t_s, centre, velocity, rho, rate,
                                "stay" if t_s >= self._t_c else "reach", int(active), cert)

    # ---------------------------------------------------------------- state (tests)
    def _export_state(self) -> dict[str, Any]:
        """The integrator state (tests: a prediction leaves it unchanged)."""
        k = self._kmem_k
        mem_ids, mem_v = self._kmem_ids[:k].copy(), self._kmem_v[:k].copy()
        sigma, cvel, velocity = self._kvec(1), self._kvec(2), self._kvec(3)
        return {
            "sigma": sigma.copy(), "cvel": cvel.copy(), "t": self._t, "near": self._near,
            "mem_ids": mem_ids, "mem_v": mem_v, "last_radius": self._last_radius,
            "velocity": velocity.copy(), "radius_rate": self._radius_rate,
        }

    def _import_state(self, state: dict[str, Any]) -> None:
        """Set the integrator state (``mem_ids`` sorted int64, ``mem_v`` matching rows)."""
        self._t = float(state["t"])
        self._near = bool(state["near"])
        self._last_radius = state["last_radius"]
        self._radius_rate = float(state["radius_rate"])
        self._kvec(1)[:] = np.array(state["sigma"], dtype=np.float64)
        self._kvec(2)[:] = np.array(state["cvel"], dtype=np.float64)
        self._kvec(3)[:] = np.array(state["velocity"], dtype=np.float64)
        mem_ids = np.array(state["mem_ids"], dtype=np.int64)
        mem_v = np.array(state["mem_v"], dtype=np.float64).reshape(-1, self._dim)
        self._kmem_ids, self._kmem_v, self._kmem_k = mem_ids, mem_v, int(mem_ids.shape[0])


_TK: Any = None  # stt_offboard.core.tube_kernel once its kernels are loaded (first use)
_TUBE_STEP: Any = None  # tube_step's compiled C entry point (None without numba)


def _tk() -> Any:
    """The kernel module, its kernels loaded from the disk cache (or compiled, the first
    time) on first use rather than at import: importing the core costs no kernel load."""
    global _TK, _TUBE_STEP
    if _TK is None:
        _tube_kernel.load()  # compile or load from the disk cache, then lock the types
        _TK, _TUBE_STEP = _tube_kernel, _tube_kernel.STEP_ENTRY
    return _TK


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
    """The TubeCertificate of ρ, min d̂ and tube_kernel's F_* flag bits: the certificate's
    conditions, Theorem 3.1 at this tick (the workspace facts: Walls.certify)."""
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
            tube = SpatiotemporalTube(task, params)
            tube.sample(obs)
            for k in range(1, 60):
                tube.step(0.02 * k, obs)
