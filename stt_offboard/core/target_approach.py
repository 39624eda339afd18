"""Target approach: near t_c the funnel tracks the part of the tube nearest the target (C8).

Why. The T-RAS task asks for y(t_c) ∈ T (the paper's T-RAS definition), and Theorem 3.1 (i)
delivers it through the tube: Γ(t_c) ⊆ T. In vehicle mode the centre's speed is limited (T2),
so among obstacles crowding round the target σ(t_c) can end 1-1.5 m from η; the funnel keeps
the vehicle somewhere in Γ(t_c) = B(σ, ρ), which then overlaps T only in part, and a vehicle
trailing its centre is outside T at t_c although the tube offers room inside it.

What. From ``window_s`` before t_c on, the funnel is handed the sub-ball

    Γ'(t) = B(σ + δ, ρ − ‖δ‖),   δ = m·(η − σ)/‖η − σ‖,   0 ≤ m ≤ ``max_shift_fraction``·ρ,

instead of Γ(t). By the triangle inequality Γ' ⊆ Γ, so a vehicle kept in Γ' is in Γ: the tube's
clearance (Theorem 3.1 (ii), certificate T8) carries over unchanged, and nothing of the tube
itself changes (its centre, radius, look-ahead and certificate are the same with and without).
The wanted m grows linearly from 0 to its cap over ``ramp_s``, never exceeds the distance
‖η − σ‖ (Γ' never passes η), and is the largest for which the vehicle lies within
``vehicle_fraction`` of Γ''s radius (closed form, a quadratic in m), so the sub-ball never jumps
away from the vehicle; δ itself moves at most ``shift_rate_mps``, and its rate is added to the
feedforward σ̇ (and −d‖δ‖/dt to ρ̇) of the sample the funnel gets. It stays on after t_c (the
stay phase, T7). Without it (``SttMethod(target_approach=None)``) the funnel tracks Γ itself,
as in eq. (18).

Pure: no clock, no I/O; Python floats for the 2-3 components (numpy's per-call overhead would
dominate); before the window a call is one comparison and returns the sample it was given
(~1 µs), inside it ~9 µs (2D, this VM).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stt_offboard.core.types import FloatArray, ReachAvoidTask, TubeSample, make_tube_sample

__all__ = ["TargetApproach", "TargetApproachParams", "validate_target_approach"]


@dataclass(frozen=True, slots=True)
class TargetApproachParams:
    """Tuning of the target approach (values: docs/funnel.md C8; chosen on the benchmark's
    tuning seeds, not its evaluation seeds)."""

    window_s: float = 2.0  # start this long before t_c
    ramp_s: float = 1.0  # the wanted shift grows from 0 to its cap over this
    max_shift_fraction: float = 0.5  # ‖δ‖ ≤ this · ρ (Γ' keeps ≥ (1 − this)·ρ of radius)
    vehicle_fraction: float = 0.8  # the shift grows only while ‖x − σ − δ‖ ≤ this · (ρ − ‖δ‖)
    shift_rate_mps: float = 1.0  # ‖δ̇‖ ≤ this


def validate_target_approach(params: TargetApproachParams) -> None:
    """ValueError naming the field and value of anything out of range."""
    checks = {
        "window_s": (params.window_s, 0.0, math.inf, False),
        "ramp_s": (params.ramp_s, 0.0, math.inf, True),
        "max_shift_fraction": (params.max_shift_fraction, 0.0, 1.0, False),
        "vehicle_fraction": (params.vehicle_fraction, 0.0, 1.0, False),
        "shift_rate_mps": (params.shift_rate_mps, 0.0, math.inf, False),
    }
    for name, (value, lo, hi, zero_ok) in checks.items():
        ok = isinstance(value, (int, float)) and math.isfinite(value) and (
            (lo <= value if zero_ok else lo < value) and value < hi)
        if not ok:
            bound = f"in [{lo}, {hi})" if zero_ok else f"in ({lo}, {hi})"
            raise ValueError(f"TargetApproachParams.{name} must be finite and {bound}, "
                             f"got {value!r}")


class TargetApproach:
    """Per-mission state of the target approach: the shift δ of the last tick."""

    def __init__(self, params: TargetApproachParams, task: ReachAvoidTask) -> None:
        validate_target_approach(params)
        self.params = params
        self._eta = [float(v) for v in task.target_m]
        self._t_on_s = task.t_c_s - params.window_s
        self._shift: list[float] | None = None  # δ of the last tick (None: never shifted)
        self._t_prev_s: float | None = None

    @property
    def shift_m(self) -> float:
        """‖δ‖ handed to the funnel on the last call (0 before the window)."""
        return 0.0 if self._shift is None else math.sqrt(sum(d * d for d in self._shift))

    def apply(self, t_s: float, position_m: FloatArray, tube: TubeSample) -> TubeSample:
        """The sample the funnel should track at ``t_s``: ``tube`` itself before the window
        (and whenever δ = 0), else Γ' = B(σ + δ, ρ − ‖δ‖) with δ's rate in the feedforward."""
        if t_s < self._t_on_s and self._shift is None:
            return tube
        p = self.params
        rho = float(tube.radius_m)
        sigma = tube.centre_m.tolist()
        dim = len(sigma)
        eta = self._eta
        d = [eta[i] - sigma[i] for i in range(dim)]
        dist = math.hypot(*d)
        cap = p.max_shift_fraction * rho if rho > 0.0 else 0.0
        prev = self._shift if self._shift is not None else [0.0] * dim
        ramp = 1.0 if p.ramp_s == 0.0 else (t_s - self._t_on_s) / p.ramp_s
        if ramp > 0.0 and dist > 1e-9 and rho > 0.0:
            bound = self._vehicle_bound(position_m.tolist(), sigma, d, dist, rho)
            if not bound >= 0.0:  # a non-finite position: no growth (and no NaN kept in δ)
                bound = 0.0
            m = min(ramp * cap if ramp < 1.0 else cap, dist, bound)
            k = m / dist
            step = [k * d[i] - prev[i] for i in range(dim)]
        else:
            step = [-q for q in prev]
        dt = 0.02 if self._t_prev_s is None else max(t_s - self._t_prev_s, 1e-6)
        self._t_prev_s = t_s
        n = math.hypot(*step)
        limit = p.shift_rate_mps * dt
        if n > limit:
            f = limit / n
            step = [f * v for v in step]
        shift = [prev[i] + step[i] for i in range(dim)]
        m_now = math.hypot(*shift)
        if m_now > cap:  # ρ fell faster than δ may move: Γ' ⊆ Γ holds before anything else
            f = cap / m_now
            shift = [f * v for v in shift]
            m_now = cap
        if m_now == 0.0:
            self._shift = None if t_s < self._t_on_s else [0.0] * dim
            return tube
        m_prev = math.hypot(*prev)
        self._shift = shift
        cv = tube.centre_velocity_mps.tolist()
        return make_tube_sample(
            tube.t_s, np.array([sigma[i] + shift[i] for i in range(dim)]),
            np.array([cv[i] + (shift[i] - prev[i]) / dt for i in range(dim)]),
            rho - m_now, tube.radius_rate_mps - (m_now - m_prev) / dt, tube.phase,
            tube.active_obstacles, tube.certificate)

    def _vehicle_bound(self, x: list[float], sigma: list[float], d: list[float], dist: float,
                       rho: float) -> float:
        """Largest m ≥ 0 with ‖x − σ − m u‖ ≤ γ(ρ − m), u = d/‖d‖ (γ = ``vehicle_fraction``);
        0 if even m = 0 fails. Squared: a m² − 2 b m + c ≤ 0 with a = 1 − γ² > 0,
        b = (x − σ)·u − γ²ρ, c = ‖x − σ‖² − γ²ρ²; c ≤ 0 puts 0 inside, so the bound is the
        larger root."""
        g2 = self.params.vehicle_fraction ** 2
        rel = [x[i] - sigma[i] for i in range(len(x))]
        c = math.hypot(*rel) ** 2 - g2 * rho * rho
        if c > 0.0:
            return 0.0
        a = 1.0 - g2
        b = sum(rel[i] * d[i] for i in range(len(d))) / dist - g2 * rho
        return (b + math.sqrt(max(b * b - a * c, 0.0))) / a
