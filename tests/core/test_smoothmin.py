"""Smooth minimum of eqs. (9)/(15) against hand-computed values and its bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stt_offboard.core.smoothmin import smooth_min, smooth_min_weights


def _naive(values: list[float], nu: float) -> float:
    return -math.log(sum(math.exp(-nu * v) for v in values)) / nu


@pytest.mark.parametrize(
    "values",
    [[0.7], [0.9, 0.3], [0.9, 0.25, 0.4], [1.0, 1.0], [0.1, 0.1, 0.1]],
)
@pytest.mark.parametrize("nu", [1.0, 8.0, 30.0])
def test_matches_the_definition(values: list[float], nu: float) -> None:
    assert smooth_min(np.array(values), nu) == pytest.approx(_naive(values, nu), abs=1e-12)


def test_hand_values() -> None:
    # One value: exact. Two equal values: min − ln 2 / ν. Three: ln 3.
    assert smooth_min(np.array([0.42]), 8.0) == 0.42
    assert smooth_min(np.array([0.5, 0.5]), 8.0) == pytest.approx(0.5 - math.log(2) / 8, abs=1e-15)
    assert smooth_min(np.array([0.1, 0.1, 0.1]), 8.0) == pytest.approx(
        0.1 - math.log(3) / 8, abs=1e-15
    )
    # ρ_max = 0.9, d = 0.3, ν = 8: −1/8 ln(e^{−7.2} + e^{−2.4}) by hand.
    assert smooth_min(np.array([0.9, 0.3]), 8.0) == pytest.approx(
        -math.log(math.exp(-7.2) + math.exp(-2.4)) / 8, abs=1e-15
    )


def test_bounds_hold_in_floating_point() -> None:
    rng = np.random.default_rng(7)
    for _ in range(500):
        m = int(rng.integers(1, 40))
        x = rng.uniform(-2.0, 5.0, size=m)
        nu = float(rng.uniform(0.5, 200.0))
        s = smooth_min(x, nu)
        assert s <= x.min()  # exact, no tolerance: Theorem 3.1 (ii) relies on it
        assert s >= x.min() - math.log(m) / nu - 1e-12


def test_is_stable_for_large_nu_times_x() -> None:
    # The naive formula underflows to ln(0) here; the shifted one does not.
    x = np.array([500.0, 501.0, 900.0])
    s = smooth_min(x, 100.0)
    assert math.isfinite(s)
    assert s == pytest.approx(500.0 - math.log1p(math.exp(-100.0)) / 100.0, abs=1e-12)
    assert smooth_min(np.array([-400.0, 3.0]), 50.0) == pytest.approx(-400.0, abs=1e-12)


def test_infinite_entries() -> None:
    assert smooth_min(np.array([np.inf, 0.3]), 8.0) == 0.3
    assert smooth_min(np.array([np.inf]), 8.0) == np.inf


def test_weights_are_the_gradient() -> None:
    x = np.array([0.9, 0.3, 0.45, 1.7])
    nu = 8.0
    w = smooth_min_weights(x, nu)
    assert w.sum() == pytest.approx(1.0, abs=1e-15)
    assert int(np.argmax(w)) == 1
    eps = 1e-6
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = eps
        numeric = (smooth_min(x + e, nu) - smooth_min(x - e, nu)) / (2 * eps)
        assert w[j] == pytest.approx(numeric, abs=1e-8)


@pytest.mark.parametrize("nu", [0.0, -1.0, math.nan, math.inf])
def test_rejects_bad_nu(nu: float) -> None:
    with pytest.raises(ValueError, match="nu_per_m"):
        smooth_min(np.array([1.0]), nu)
    with pytest.raises(ValueError, match="nu_per_m"):
        smooth_min_weights(np.array([1.0]), nu)


def test_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="values_m"):
        smooth_min(np.array([]), 8.0)
    with pytest.raises(ValueError, match="values_m"):
        smooth_min(np.array([0.2, math.nan]), 8.0)
    with pytest.raises(ValueError, match="values_m"):
        smooth_min(np.array([0.2, -math.inf]), 8.0)
