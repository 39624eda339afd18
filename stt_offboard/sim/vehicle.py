"""Vehicle models for the lock-step simulator and the fake PX4 (one model in the project).

Two models, both driven by a zero-order-held command and integrated with a fine physics step
(semi-implicit Euler):

* :class:`FirstOrderRobot` — the paper's omnidirectional mobile robot (N = 1 in eq. (1)):
  ẋ = sat(u_lag) + b + w, where u is a velocity command, u_lag a first-order lag of it,
  b a constant unknown velocity bias and w a bounded, smooth disturbance.
* :class:`PointMassQuad` — an acceleration-controlled multicopter as PX4 offboard sees it
  (N = 2): the gravity-excluded acceleration setpoint goes through a first-order lag τ (the
  attitude/thrust response), is saturated to what the airframe can do (horizontal norm; up and
  down separately, NED: up is −z), and then an unknown constant bias (PX4 runs acceleration
  open loop on its hover-thrust estimate, so a wrong estimate is a vertical bias), a bounded
  smooth disturbance and optional linear drag are added. An optional ground plane in NED
  (``ground_z_m``: the vehicle cannot go below it, i.e. z ≤ ground_z) lets the fake PX4 sit on
  the ground before take-off.

The disturbance is per-axis Ornstein-Uhlenbeck noise passed through a first-order low-pass
(both with time constant ``tau_s``), its vector clipped to the norm bound: continuous with a
bounded rate, bounded, and reproducible from the seed.

Cost: one :meth:`step` of 20 ms at the 2 ms physics step is ten small numpy updates (~0.1 ms);
the fake PX4 may call it every few milliseconds with any duration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stt_offboard.core.types import FloatArray, VehicleLimits


def _vector(value: FloatArray | tuple[float, ...] | list[float], dim: int, what: str) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (dim,):
        raise ValueError(f"{what} must have {dim} components, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True, slots=True)
class DisturbanceParams:
    """A bounded, smooth, seeded disturbance: per-axis OU noise, vector clipped to ``max_norm``."""

    max_norm: float = 0.0  # bound on ‖w‖ (m/s² for the quad, m/s for the robot); 0 = none
    std: float | None = None  # per-axis stationary std before clipping; default max_norm / 2
    tau_s: float = 0.5  # correlation time: larger is smoother
    seed: int = 0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_norm) and self.max_norm >= 0.0):
            raise ValueError(f"disturbance max_norm must be finite and ≥ 0, got {self.max_norm}")
        if not (math.isfinite(self.tau_s) and self.tau_s > 0.0):
            raise ValueError(f"disturbance tau_s must be finite and > 0, got {self.tau_s}")


class _Disturbance:
    """z' = −z/τ + noise (OU), w' = (z − w)/τ, ‖w‖ clipped to the bound after every update."""

    def __init__(self, params: DisturbanceParams, dim: int) -> None:
        self._p = params
        self._dim = dim
        self._std = params.max_norm / 2.0 if params.std is None else params.std
        self._rng = np.random.default_rng(params.seed)
        self.value = np.zeros(dim)
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng(self._p.seed)
        self.value = np.zeros(self._dim)
        self._ou = np.zeros(self._dim)
        if self._p.max_norm > 0.0:
            # Start in the stationary distribution (the low-pass halves the OU variance).
            self._ou = self._rng.normal(0.0, self._std * math.sqrt(2.0), self._dim)
            self.value = self._clip(self._rng.normal(0.0, self._std, self._dim))

    def _clip(self, w: FloatArray) -> FloatArray:
        n = float(np.linalg.norm(w))
        if n > self._p.max_norm:
            return w * (self._p.max_norm / n)
        return w

    def samples(self, n: int, dt_s: float) -> FloatArray:
        """The next ``n`` values at spacing ``dt_s`` (rows); advances the process."""
        out = np.zeros((n, self._dim))
        if self._p.max_norm <= 0.0:
            return out
        a = math.exp(-dt_s / self._p.tau_s)
        b = self._std * math.sqrt(2.0) * math.sqrt(1.0 - a * a)
        noise = self._rng.standard_normal((n, self._dim)) * b
        z, w = self._ou, self.value
        for i in range(n):
            z = a * z + noise[i]
            w = self._clip(w + (1.0 - a) * (z - w))
            out[i] = w
        self._ou, self.value = z, w
        return out


def _substeps(duration_s: float, physics_dt_s: float) -> tuple[int, float]:
    if not (math.isfinite(duration_s) and duration_s >= 0.0):
        raise ValueError(f"step duration must be finite and ≥ 0 s, got {duration_s}")
    if duration_s == 0.0:
        return 0, 0.0
    n = max(1, math.ceil(duration_s / physics_dt_s - 1e-9))
    return n, duration_s / n


@dataclass(frozen=True, slots=True)
class RobotModelParams:
    """First-order (velocity-commanded) robot. 2D: speed saturated in norm; 3D: xy norm + |z|."""

    dim: int = 2
    speed_max_xy_mps: float = 2.0
    speed_max_z_mps: float = 1.5
    lag_s: float = 0.05  # first-order lag on the velocity command; 0 = none
    bias_mps: tuple[float, ...] | None = None  # constant unknown velocity bias
    disturbance: DisturbanceParams = DisturbanceParams()
    physics_dt_s: float = 0.002

    def __post_init__(self) -> None:
        if self.dim not in (2, 3):
            raise ValueError(f"robot dim must be 2 or 3, got {self.dim}")
        for name in ("speed_max_xy_mps", "speed_max_z_mps", "physics_dt_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")
        if not (math.isfinite(self.lag_s) and self.lag_s >= 0.0):
            raise ValueError(f"lag_s must be finite and ≥ 0, got {self.lag_s}")
        if self.bias_mps is not None and len(self.bias_mps) != self.dim:
            raise ValueError(f"bias_mps must have {self.dim} components, got {self.bias_mps}")


def saturate_speed(v: FloatArray, speed_max_xy_mps: float, speed_max_z_mps: float) -> FloatArray:
    """Clip a velocity: horizontal norm to ``speed_max_xy``; in 3D |v_z| to ``speed_max_z``."""
    out = np.array(v, dtype=np.float64)
    nxy = math.hypot(out[0], out[1])
    if nxy > speed_max_xy_mps:
        out[:2] *= speed_max_xy_mps / nxy
    if out.shape[0] == 3:
        out[2] = min(max(out[2], -speed_max_z_mps), speed_max_z_mps)
    return out


def saturate_accel_ned(
    a: FloatArray, accel_max_xy_mps2: float, accel_max_up_mps2: float, accel_max_down_mps2: float
) -> FloatArray:
    """Clip a gravity-excluded NED acceleration: xy norm; z in [−up, +down] (up is −z)."""
    out = np.array(a, dtype=np.float64)
    nxy = math.hypot(out[0], out[1])
    if nxy > accel_max_xy_mps2:
        out[:2] *= accel_max_xy_mps2 / nxy
    if out.shape[0] == 3:
        out[2] = min(max(out[2], -accel_max_up_mps2), accel_max_down_mps2)
    return out


class FirstOrderRobot:
    """ẋ = sat(u_lag) + b + w (velocity command u, lag τ: u̇_lag = (u − u_lag)/τ)."""

    def __init__(self, params: RobotModelParams) -> None:
        self.params = params
        self._dim = params.dim
        self._bias = (
            np.zeros(self._dim) if params.bias_mps is None else np.asarray(params.bias_mps, float)
        )
        self._dist = _Disturbance(params.disturbance, self._dim)
        self._x = np.zeros(self._dim)
        self._u_lag = np.zeros(self._dim)
        self._v = np.zeros(self._dim)
        self._a = np.zeros(self._dim)

    @property
    def dim(self) -> int:
        return self._dim

    @property
    def position_m(self) -> FloatArray:
        return self._x.copy()

    @property
    def velocity_mps(self) -> FloatArray:
        return self._v.copy()

    @property
    def acceleration_mps2(self) -> FloatArray:
        """Finite-difference acceleration over the last physics step."""
        return self._a.copy()

    def reset(
        self, position_m: FloatArray | tuple[float, ...], velocity_mps: FloatArray | None = None
    ) -> None:
        """Place the robot; the lagged command starts at the given velocity (no transient)."""
        self._x = _vector(position_m, self._dim, "robot position_m")
        v0 = np.zeros(self._dim) if velocity_mps is None else velocity_mps
        self._u_lag = _vector(v0, self._dim, "robot velocity_mps")
        self._v = self._u_lag.copy()
        self._a = np.zeros(self._dim)
        self._dist.reset()

    def step(self, command: FloatArray, duration_s: float) -> None:
        """Hold the velocity command for ``duration_s`` and integrate."""
        u = _vector(command, self._dim, "robot velocity command")
        p = self.params
        n, h = _substeps(duration_s, p.physics_dt_s)
        if n == 0:
            return
        w = self._dist.samples(n, h)
        alpha = 1.0 if p.lag_s == 0.0 else -math.expm1(-h / p.lag_s)
        x, ul, v = self._x, self._u_lag, self._v
        for i in range(n):
            ul = ul + alpha * (u - ul)
            v_new = saturate_speed(ul, p.speed_max_xy_mps, p.speed_max_z_mps) + self._bias + w[i]
            self._a = (v_new - v) / h
            v = v_new
            x = x + h * v
        self._x, self._u_lag, self._v = x, ul, v


@dataclass(frozen=True, slots=True)
class QuadModelParams:
    """Point-mass multicopter behind PX4's acceleration setpoint (gravity excluded, NED)."""

    dim: int = 3
    accel_max_xy_mps2: float = 5.0
    accel_max_up_mps2: float = 4.0
    accel_max_down_mps2: float = 3.0
    lag_s: float = 0.05  # first-order lag of the achieved acceleration; 0 = none
    bias_mps2: tuple[float, ...] | None = None  # constant unknown acceleration bias
    disturbance: DisturbanceParams = DisturbanceParams()
    drag_per_s: float = 0.0  # linear drag: a −= drag · v
    ground_z_m: float | None = None  # NED ground plane (3D only): z ≤ ground_z_m always
    physics_dt_s: float = 0.002

    def __post_init__(self) -> None:
        if self.dim not in (2, 3):
            raise ValueError(f"quad dim must be 2 or 3, got {self.dim}")
        for name in ("accel_max_xy_mps2", "accel_max_up_mps2", "accel_max_down_mps2",
                     "physics_dt_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")
        for name in ("lag_s", "drag_per_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and ≥ 0, got {v}")
        if self.bias_mps2 is not None and len(self.bias_mps2) != self.dim:
            raise ValueError(f"bias_mps2 must have {self.dim} components, got {self.bias_mps2}")
        if self.ground_z_m is not None and self.dim != 3:
            raise ValueError("ground_z_m needs a 3D (NED) quad")

    @staticmethod
    def from_limits(limits: VehicleLimits, dim: int = 3, **kwargs: object) -> QuadModelParams:
        """Airframe limits equal to the controller's limits (the usual simulation choice)."""
        return QuadModelParams(
            dim=dim,
            accel_max_xy_mps2=limits.accel_max_xy_mps2,
            accel_max_up_mps2=limits.accel_max_up_mps2,
            accel_max_down_mps2=limits.accel_max_down_mps2,
            **kwargs,  # type: ignore[arg-type]
        )


class PointMassQuad:
    """p̈ = sat(a_lag) + b + w − drag·ṗ, with ȧ_lag = (a_cmd − a_lag)/τ; optional NED ground."""

    def __init__(self, params: QuadModelParams) -> None:
        self.params = params
        self._dim = params.dim
        self._bias = (
            np.zeros(self._dim) if params.bias_mps2 is None else np.asarray(params.bias_mps2, float)
        )
        self._dist = _Disturbance(params.disturbance, self._dim)
        self._x = np.zeros(self._dim)
        self._v = np.zeros(self._dim)
        self._a_lag = np.zeros(self._dim)
        self._a = np.zeros(self._dim)
        self._on_ground = False

    @property
    def dim(self) -> int:
        return self._dim

    @property
    def position_m(self) -> FloatArray:
        return self._x.copy()

    @property
    def velocity_mps(self) -> FloatArray:
        return self._v.copy()

    @property
    def acceleration_mps2(self) -> FloatArray:
        """Net acceleration of the last physics step (what an accelerometer minus g would see)."""
        return self._a.copy()

    @property
    def on_ground(self) -> bool:
        """True while the ground plane holds the vehicle (NED z at ground, pushing down)."""
        return self._on_ground

    def reset(
        self, position_m: FloatArray | tuple[float, ...], velocity_mps: FloatArray | None = None
    ) -> None:
        """Place the vehicle at rest in acceleration (lag state zero = hover)."""
        self._x = _vector(position_m, self._dim, "quad position_m")
        v0 = np.zeros(self._dim) if velocity_mps is None else velocity_mps
        self._v = _vector(v0, self._dim, "quad velocity_mps")
        gz = self.params.ground_z_m
        if gz is not None and self._x[2] > gz:
            raise ValueError(f"quad position z={self._x[2]} is below the ground plane z={gz} (NED)")
        self._a_lag = np.zeros(self._dim)
        self._a = np.zeros(self._dim)
        self._on_ground = gz is not None and self._x[2] >= gz
        self._dist.reset()

    def step(self, command: FloatArray, duration_s: float) -> None:
        """Hold the gravity-excluded acceleration command for ``duration_s`` and integrate."""
        a_cmd = _vector(command, self._dim, "quad acceleration command")
        p = self.params
        n, h = _substeps(duration_s, p.physics_dt_s)
        if n == 0:
            return
        w = self._dist.samples(n, h)
        alpha = 1.0 if p.lag_s == 0.0 else -math.expm1(-h / p.lag_s)
        gz = p.ground_z_m
        x, v, al = self._x, self._v, self._a_lag
        a = self._a
        for i in range(n):
            al = al + alpha * (a_cmd - al)
            a = saturate_accel_ned(al, p.accel_max_xy_mps2, p.accel_max_up_mps2,
                                   p.accel_max_down_mps2) + self._bias + w[i]
            if p.drag_per_s > 0.0:
                a = a - p.drag_per_s * v
            if gz is not None and x[2] >= gz and a[2] >= 0.0:
                # Resting on the ground: the ground carries everything that pushes down, and
                # friction holds it in place (no sliding while landed).
                a = np.zeros(self._dim)
                v = np.zeros(self._dim)
                self._on_ground = True
            else:
                self._on_ground = False
            v = v + h * a
            x = x + h * v
            if gz is not None and x[2] > gz:
                x[2] = gz
                v = np.array([0.0, 0.0, 0.0]) if v[2] > 0.0 else v
                self._on_ground = True
        self._x, self._v, self._a_lag, self._a = x, v, al, a
