"""Scripted, seeded moving ball obstacles for the simulator.

Each obstacle is a ball B(o(t), ρ_o(t)) with one *motion* law and one *radius* law:

* :class:`ConstantVelocity` — o(t) = o₀ + v t.
* :class:`Bouncing` — constant velocity, reflected elastically at the walls of a box (the centre
  stays in [lo, hi]); evaluated analytically with a triangle wave, so any t is O(1).
* :class:`Circular` — o(t) = c + R (cos(ωt + φ) e₁ + sin(ωt + φ) e₂) in the plane (e₁, e₂).
* :class:`RandomWalk` — velocity does a seeded random walk with bounded speed and bounces in a
  box. It has no closed form, so it is pre-computed on a fixed grid up to ``horizon_s`` when the
  field is built and linearly interpolated; after the horizon it stays put. Deterministic.

Radius: ρ_o(t) = max(0, r + A sin(ω_r t + φ_r)) (A = 0: constant).

:class:`ObstacleField` holds all obstacles grouped by law in arrays; ``at(t_s)`` returns the true
:class:`ObstacleSet` (positions, velocities, radii, radius rates) at any time, vectorised and
pure in t. ``step(dt_s)`` advances an internal clock for callers that prefer stepping.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from stt_offboard.core.types import FloatArray, ObstacleSet


@dataclass(frozen=True, slots=True)
class ConstantVelocity:
    start_m: tuple[float, ...]
    velocity_mps: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class Bouncing:
    start_m: tuple[float, ...]
    velocity_mps: tuple[float, ...]
    box_lo_m: tuple[float, ...]
    box_hi_m: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class Circular:
    centre_m: tuple[float, ...]
    orbit_radius_m: float
    angular_rate_rad_s: float
    phase_rad: float = 0.0
    # Plane of the orbit (3D): two orthonormal axes; default the xy plane.
    axis1: tuple[float, ...] | None = None
    axis2: tuple[float, ...] | None = None


@dataclass(frozen=True, slots=True)
class RandomWalk:
    start_m: tuple[float, ...]
    speed_max_mps: float
    box_lo_m: tuple[float, ...]
    box_hi_m: tuple[float, ...]
    accel_std_mps2: float = 1.0  # white-noise acceleration driving the walk
    seed: int = 0
    horizon_s: float = 120.0
    grid_dt_s: float = 0.01


Motion = ConstantVelocity | Bouncing | Circular | RandomWalk


@dataclass(frozen=True, slots=True)
class ObstacleSpec:
    """One obstacle: a motion law and a (possibly sinusoidal) radius."""

    motion: Motion
    radius_m: float
    radius_amplitude_m: float = 0.0
    radius_rate_rad_s: float = 0.0
    radius_phase_rad: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.radius_m) and self.radius_m >= 0.0):
            raise ValueError(f"obstacle radius_m must be finite and ≥ 0, got {self.radius_m}")
        for name in ("radius_amplitude_m", "radius_rate_rad_s", "radius_phase_rad"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"obstacle {name} must be finite, got {v}")


def _triangle(u: FloatArray, lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Fold the unbounded coordinate u into [lo, hi]; returns (position, velocity sign)."""
    span = hi - lo
    safe = np.where(span > 0.0, span, 1.0)
    s = np.mod(u - lo, 2.0 * safe)
    forward = s <= safe
    pos = np.where(forward, lo + s, hi - (s - safe))
    sign = np.where(forward, 1.0, -1.0)
    pos = np.where(span > 0.0, pos, lo)
    sign = np.where(span > 0.0, sign, 0.0)
    return pos, sign


def _walk_track(m: RandomWalk, dim: int) -> tuple[FloatArray, FloatArray]:
    """Pre-compute a random-walk track: positions (k, n) and velocities (k, n) on the grid."""
    rng = np.random.default_rng(m.seed)
    k = math.ceil(m.horizon_s / m.grid_dt_s) + 1
    lo = np.asarray(m.box_lo_m, float)
    hi = np.asarray(m.box_hi_m, float)
    x = np.asarray(m.start_m, float).copy()
    direction = rng.normal(size=dim)
    v = direction / max(float(np.linalg.norm(direction)), 1e-12) * m.speed_max_mps * rng.uniform()
    pos = np.empty((k, dim))
    vel = np.empty((k, dim))
    kick = rng.normal(0.0, m.accel_std_mps2 * math.sqrt(m.grid_dt_s), size=(k, dim))
    for i in range(k):
        pos[i] = x
        vel[i] = v
        v = v + kick[i]
        speed = float(np.linalg.norm(v))
        if speed > m.speed_max_mps:
            v *= m.speed_max_mps / speed
        x = x + m.grid_dt_s * v
        low = x < lo
        high = x > hi
        x = np.where(low, 2 * lo - x, np.where(high, 2 * hi - x, x))
        v = np.where(low | high, -v, v)
    return pos, vel


def _check_dim(name: str, value: Sequence[float], dim: int) -> FloatArray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (dim,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"obstacle {name} must be {dim} finite numbers, got {value}")
    return arr


@dataclass(slots=True)
class _Group:
    idx: list[int] = field(default_factory=list)
    rows: list[tuple[FloatArray, ...]] = field(default_factory=list)


class ObstacleField:
    """All scripted obstacles of a scene, evaluated vectorised: ``at(t_s) -> ObstacleSet``."""

    def __init__(self, specs: Sequence[ObstacleSpec], dim: int,
                 ids: Sequence[int] | None = None) -> None:
        """``ids``: the obstacle ids reported in ``at(t).ids`` (default 0..m−1), e.g. the
        ids a mission or scenario file chose."""
        if dim not in (2, 3):
            raise ValueError(f"obstacle field dim must be 2 or 3, got {dim}")
        self.dim = dim
        self.specs: tuple[ObstacleSpec, ...] = tuple(specs)
        m = len(self.specs)
        if ids is None:
            self._ids = np.arange(m, dtype=np.int64)
        else:
            self._ids = np.array(list(ids), dtype=np.int64).reshape(-1)
            if self._ids.shape != (m,):
                raise ValueError(f"obstacle field: {len(self._ids)} ids for {m} obstacles")
        self._r0 = np.array([s.radius_m for s in self.specs], float)
        self._ra = np.array([s.radius_amplitude_m for s in self.specs], float)
        self._rw = np.array([s.radius_rate_rad_s for s in self.specs], float)
        self._rp = np.array([s.radius_phase_rad for s in self.specs], float)
        self._has_radius_law = bool(np.any(self._ra != 0.0))
        cv, bo, ci, rw = _Group(), _Group(), _Group(), _Group()
        walks: list[tuple[FloatArray, FloatArray, float]] = []
        for j, s in enumerate(self.specs):
            mo = s.motion
            if isinstance(mo, ConstantVelocity):
                cv.idx.append(j)
                cv.rows.append((_check_dim("start_m", mo.start_m, dim),
                                _check_dim("velocity_mps", mo.velocity_mps, dim)))
            elif isinstance(mo, Bouncing):
                lo = _check_dim("box_lo_m", mo.box_lo_m, dim)
                hi = _check_dim("box_hi_m", mo.box_hi_m, dim)
                if np.any(hi < lo):
                    raise ValueError(f"bouncing obstacle {j}: box_hi {mo.box_hi_m} < box_lo")
                st = _check_dim("start_m", mo.start_m, dim)
                if np.any(st < lo) or np.any(st > hi):
                    raise ValueError(f"bouncing obstacle {j}: start {mo.start_m} outside its box")
                bo.idx.append(j)
                bo.rows.append((st, _check_dim("velocity_mps", mo.velocity_mps, dim), lo, hi))
            elif isinstance(mo, Circular):
                a1 = np.eye(dim)[0] if mo.axis1 is None else _check_dim("axis1", mo.axis1, dim)
                a2 = np.eye(dim)[1] if mo.axis2 is None else _check_dim("axis2", mo.axis2, dim)
                if abs(np.linalg.norm(a1) - 1) > 1e-6 or abs(np.linalg.norm(a2) - 1) > 1e-6 or \
                        abs(float(a1 @ a2)) > 1e-6:
                    raise ValueError(f"circular obstacle {j}: axes must be orthonormal")
                ci.idx.append(j)
                ci.rows.append((_check_dim("centre_m", mo.centre_m, dim), a1, a2,
                                np.array([mo.orbit_radius_m, mo.angular_rate_rad_s,
                                          mo.phase_rad])))
            else:
                lo = _check_dim("box_lo_m", mo.box_lo_m, dim)
                hi = _check_dim("box_hi_m", mo.box_hi_m, dim)
                if not (mo.speed_max_mps >= 0.0 and mo.grid_dt_s > 0.0 and mo.horizon_s > 0.0):
                    raise ValueError(f"random-walk obstacle {j}: bad speed/grid/horizon")
                _check_dim("start_m", mo.start_m, dim)
                rw.idx.append(j)
                pos, vel = _walk_track(mo, dim)
                walks.append((pos, vel, mo.grid_dt_s))
        self._cv = (np.array(cv.idx, np.int64),
                    *(np.array([r[i] for r in cv.rows]).reshape(-1, dim) for i in range(2)))
        self._bo = (np.array(bo.idx, np.int64),
                    *(np.array([r[i] for r in bo.rows]).reshape(-1, dim) for i in range(4)))
        self._ci_idx = np.array(ci.idx, np.int64)
        self._ci_c = np.array([r[0] for r in ci.rows]).reshape(-1, dim)
        self._ci_a1 = np.array([r[1] for r in ci.rows]).reshape(-1, dim)
        self._ci_a2 = np.array([r[2] for r in ci.rows]).reshape(-1, dim)
        self._ci_p = np.array([r[3] for r in ci.rows]).reshape(-1, 3)
        self._rw_idx = np.array(rw.idx, np.int64)
        self._walks = walks
        self.t_s = 0.0

    @property
    def count(self) -> int:
        return int(self._ids.shape[0])

    def at(self, t_s: float) -> ObstacleSet:
        """True obstacle state at ``t_s`` (pure function of t)."""
        if not math.isfinite(t_s):
            raise ValueError(f"obstacle time must be finite, got {t_s}")
        m, n = self.count, self.dim
        centres = np.empty((m, n))
        vel = np.empty((m, n))
        idx, p0, v0 = self._cv
        if idx.size:
            centres[idx] = p0 + t_s * v0
            vel[idx] = v0
        idx, p0, v0, lo, hi = self._bo
        if idx.size:
            pos, sign = _triangle(p0 + t_s * v0, lo, hi)
            centres[idx] = pos
            vel[idx] = sign * v0
        if self._ci_idx.size:
            r, w, ph = self._ci_p[:, 0:1], self._ci_p[:, 1:2], self._ci_p[:, 2:3]
            ang = w * t_s + ph
            c, s = np.cos(ang), np.sin(ang)
            centres[self._ci_idx] = self._ci_c + r * (c * self._ci_a1 + s * self._ci_a2)
            vel[self._ci_idx] = r * w * (-s * self._ci_a1 + c * self._ci_a2)
        for j, (pos_track, vel_track, gdt) in zip(self._rw_idx, self._walks, strict=True):
            last = pos_track.shape[0] - 1
            u = t_s / gdt
            if u >= last:
                centres[j] = pos_track[last]
                vel[j] = 0.0
            elif u <= 0.0:
                centres[j] = pos_track[0]
                vel[j] = vel_track[0]
            else:
                i = int(u)
                f = u - i
                centres[j] = (1.0 - f) * pos_track[i] + f * pos_track[i + 1]
                vel[j] = (pos_track[i + 1] - pos_track[i]) / gdt
        if self._has_radius_law:
            ang = self._rw * t_s + self._rp
            raw = self._r0 + self._ra * np.sin(ang)
            radii = np.maximum(raw, 0.0)
            rates = np.where(raw > 0.0, self._ra * self._rw * np.cos(ang), 0.0)
        else:
            radii = self._r0.copy()
            rates = np.zeros(m)
        return ObstacleSet(t_s=float(t_s), ids=self._ids, centres_m=centres,
                           velocities_mps=vel, radii_m=radii, radius_rates_mps=rates)

    def reset(self, t_s: float = 0.0) -> ObstacleSet:
        self.t_s = float(t_s)
        return self.at(self.t_s)

    def step(self, dt_s: float) -> ObstacleSet:
        """Advance the field's own clock by ``dt_s`` and return the state there."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(f"obstacle step dt_s must be finite and ≥ 0, got {dt_s}")
        self.t_s += dt_s
        return self.at(self.t_s)


def clearance_m(position_m: FloatArray, obstacles: ObstacleSet, vehicle_radius_m: float = 0.0
                ) -> float:
    """min_j ‖x − o_j‖ − ρ_o,j − vehicle radius (+inf with no obstacles)."""
    if obstacles.count == 0:
        return math.inf
    d = np.linalg.norm(obstacles.centres_m - position_m, axis=1) - obstacles.radii_m
    return float(d.min()) - vehicle_radius_m


# --- The one parser of obstacle entries (fake-PX4 scenario files and mission files) ---------

# kind -> its keys (besides id, kind, radius_m and the radius law's keys)
OBSTACLE_KINDS: dict[str, tuple[str, ...]] = {
    "constant_velocity": ("start_m", "velocity_mps"),
    "bounce": ("start_m", "velocity_mps", "box_min_m", "box_max_m"),
    "circle": ("centre_m", "orbit_radius_m", "period_s", "phase_rad", "axis1", "axis2"),
    "random_walk": ("start_m", "speed_max_mps", "box_min_m", "box_max_m", "accel_std_mps2",
                    "seed", "horizon_s"),
}
RADIUS_LAW_KEYS: tuple[str, ...] = ("radius_amplitude_m", "radius_rate_rad_s",
                                    "radius_phase_rad")
_AXES = ("x", "y", "z")


class ObstacleSpecError(ValueError):
    """A malformed obstacle entry. ``key`` is the offending key inside the entry ("" for the
    entry as a whole), ``detail`` what is wrong with it (including the value)."""

    def __init__(self, key: str, detail: str) -> None:
        super().__init__(f"{key}: {detail}" if key else detail)
        self.key = key
        self.detail = detail


def _entry_num(raw: Mapping[str, object], name: str, default: object = None, *,
               required_for: str = "", positive: bool = False, nonneg: bool = False) -> float:
    value = raw.get(name, default)
    if value is None:
        raise ObstacleSpecError(name, f"required for obstacle kind {required_for!r}")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ObstacleSpecError(name, f"expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ObstacleSpecError(name, f"must be finite, got {value!r}")
    if positive and v <= 0.0:
        raise ObstacleSpecError(name, f"must be > 0, got {value!r}")
    if nonneg and v < 0.0:
        raise ObstacleSpecError(name, f"must be ≥ 0, got {value!r}")
    return v


def _entry_vec(raw: Mapping[str, object], name: str, dim: int, unit: str = "metres",
               optional: bool = False) -> tuple[float, ...] | None:
    value = raw.get(name)
    if value is None and optional:
        return None
    shape = "[" + ", ".join(_AXES[:dim]) + "]"
    if not isinstance(value, list | tuple) or len(value) != dim:
        raise ObstacleSpecError(name, f"expected {shape} in {unit}, got {value!r}")
    out = []
    for i, v in enumerate(value):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ObstacleSpecError(f"{name}[{i}]", f"expected a finite number, got {v!r}")
        out.append(float(v))
    return tuple(out)


def parse_obstacle_entry(raw: object, dim: int) -> tuple[int, ObstacleSpec]:
    """One obstacle entry (a mapping as read from YAML) → (its id, its :class:`ObstacleSpec`),
    coordinates as given (the caller converts frames). Keys: ``id`` (0..65535, the wire id),
    ``kind`` (see :data:`OBSTACLE_KINDS`), ``radius_m`` > 0, the optional radius law
    (:data:`RADIUS_LAW_KEYS`) and the kind's own keys; ``circle`` takes ``period_s`` (> 0) and
    optionally the orbit plane's orthonormal ``axis1``/``axis2`` (default the first two axes).
    Raises :class:`ObstacleSpecError` naming the key and value; the field's own checks (start
    inside a bounce box, ...) are run too (key "")."""
    if not isinstance(raw, Mapping):
        raise ObstacleSpecError("", f"expected a mapping, got {raw!r}")
    kind = raw.get("kind")
    if kind not in OBSTACLE_KINDS:
        raise ObstacleSpecError("kind", f"expected one of {tuple(OBSTACLE_KINDS)}, got {kind!r}")
    allowed = {"id", "kind", "radius_m", *RADIUS_LAW_KEYS, *OBSTACLE_KINDS[kind]}
    for k in raw:
        if k not in allowed:
            raise ObstacleSpecError(
                str(k), f"unknown key for obstacle kind {kind!r} "
                f"(allowed: {', '.join(sorted(allowed))})")
    oid = raw.get("id")
    if isinstance(oid, bool) or not isinstance(oid, int) or not 0 <= oid <= 65535:
        raise ObstacleSpecError("id", f"expected an integer 0..65535, got {oid!r}")

    def num(name: str, default: object = None, **kw: bool) -> float:
        return _entry_num(raw, name, default, required_for=kind, **kw)

    def vec(name: str, unit: str = "metres") -> tuple[float, ...]:
        v = _entry_vec(raw, name, dim, unit)
        assert v is not None
        return v

    motion: Motion
    if kind == "constant_velocity":
        motion = ConstantVelocity(vec("start_m"), vec("velocity_mps", "m/s"))
    elif kind == "bounce":
        motion = Bouncing(vec("start_m"), vec("velocity_mps", "m/s"), vec("box_min_m"),
                          vec("box_max_m"))
    elif kind == "circle":
        period = num("period_s", positive=True)
        motion = Circular(vec("centre_m"), num("orbit_radius_m", positive=True),
                          2.0 * math.pi / period, num("phase_rad", 0.0),
                          _entry_vec(raw, "axis1", dim, "unit-vector components", True),
                          _entry_vec(raw, "axis2", dim, "unit-vector components", True))
    else:
        seed = raw.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise ObstacleSpecError("seed", f"expected an integer, got {seed!r}")
        motion = RandomWalk(vec("start_m"), num("speed_max_mps", nonneg=True), vec("box_min_m"),
                            vec("box_max_m"), num("accel_std_mps2", 1.0, nonneg=True), seed,
                            num("horizon_s", 600.0, positive=True))
    spec = ObstacleSpec(
        motion, num("radius_m", positive=True), num("radius_amplitude_m", 0.0),
        num("radius_rate_rad_s", 0.0), num("radius_phase_rad", 0.0))
    try:
        ObstacleField([spec], dim=dim)  # the field's own checks (box, start inside, axes, ...)
    except ValueError as exc:
        raise ObstacleSpecError("", str(exc)) from exc
    return oid, spec
