"""Smooth minimum of eqs. (9) and (15): -1/ν ln Σ_j e^{-ν x_j}.

Computed as a log-sum-exp shifted by the true minimum, so it neither overflows for large ν·x
nor underflows to -inf for far obstacles. The shift also makes the result provably ≤ min(x)
in floating point: the minimum's own term is e^0 = 1, so the logarithm is ≥ 0 and the value
is the minimum minus a non-negative number. That inequality is what Theorem 3.1 (ii) rests on
(ρ ≤ min_j d̂_j), so it must not depend on rounding luck.

The price of smoothness: smooth_min(x) ≥ min(x) − ln(m)/ν for m values. Over several nearly
equal distances the smooth minimum sits below every one of them (see docs/tube.md).
"""

from __future__ import annotations

import math

import numpy as np

from stt_offboard.core.types import FloatArray

__all__ = ["smooth_min", "smooth_min_weights"]


def _checked(values_m: FloatArray, nu_per_m: float) -> FloatArray:
    if not (math.isfinite(nu_per_m) and nu_per_m > 0.0):
        raise ValueError(f"nu_per_m must be finite and > 0, got {nu_per_m!r}")
    x = np.asarray(values_m, dtype=np.float64).reshape(-1)
    if x.size == 0:
        raise ValueError("values_m must hold at least one value, got an empty array")
    if np.isnan(x).any():
        raise ValueError(f"values_m must not contain NaN, got {x!r}")
    if np.isneginf(x).any():
        raise ValueError(f"values_m must not contain -inf, got {x!r}")
    return x


def smooth_min(values_m: FloatArray, nu_per_m: float) -> float:
    """-1/ν ln Σ e^{-ν x}: a smooth lower bound of min(x), within ln(m)/ν of it.

    +inf entries contribute nothing (e^{-∞} = 0); all +inf gives +inf.
    """
    x = _checked(values_m, nu_per_m)
    x_min = float(x.min())
    if math.isinf(x_min):  # every value is +inf
        return x_min
    total = float(np.exp((x - x_min) * -nu_per_m).sum())  # ≥ 1: the minimum contributes e^0
    return x_min - math.log(total) / nu_per_m


def smooth_min_weights(values_m: FloatArray, nu_per_m: float) -> FloatArray:
    """softmax(−ν x) = ∂ smooth_min / ∂x_j: non-negative, sums to 1, largest at the minimum."""
    x = _checked(values_m, nu_per_m)
    x_min = float(x.min())
    if math.isinf(x_min):
        return np.full(x.shape, 1.0 / x.size)
    w = np.exp((x - x_min) * -nu_per_m)
    out: FloatArray = w / w.sum()
    return out
