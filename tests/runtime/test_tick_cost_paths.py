"""The per-tick and per-datagram shortcuts (docs/benchmark.md, "Companion app runtime") give
the same answers as the plain computations they replace: the runtime's clearance and nearest
obstacles (capped selection reused, O(N) three-nearest), and STT_OBSTACLE's checks."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

from stt_offboard.core.flight_stack import CapSelection, _nearest
from stt_offboard.core.types import ObstacleSet
from stt_offboard.link import obstacles as lo
from stt_offboard.runtime.controller import _nearest_to, _norm, _three_nearest


def _random_set(rng: np.random.Generator, n: int, dim: int = 3) -> ObstacleSet:
    return ObstacleSet(t_s=0.0, ids=np.arange(n, dtype=np.int64) * 3 + 1,
                       centres_m=rng.uniform(-10.0, 10.0, (n, dim)),
                       velocities_mps=rng.uniform(-0.5, 0.5, (n, dim)),
                       radii_m=rng.uniform(0.05, 0.6, n), radius_rates_mps=np.zeros(n))


def _plain(obs: ObstacleSet, x: np.ndarray) -> tuple[float, np.ndarray]:
    """What the controller computed before: every gap, min, the 3 nearest (stable order)."""
    gaps = np.linalg.norm(obs.centres_m - x, axis=1) - obs.radii_m
    order = np.argsort(gaps, kind="stable")[:3]
    return float(gaps.min()), obs.centres_m[order]


def test_norm_is_numpys_bit_for_bit() -> None:
    rng = np.random.default_rng(5)
    for n in (2, 3):
        for _ in range(20000):
            v = rng.normal(0.0, 1.0, n) * 10.0 ** rng.uniform(-6.0, 6.0)
            assert _norm(v) == float(np.linalg.norm(v))


@pytest.mark.parametrize("m", [1, 2, 3, 4, 7, 50, 1000])
def test_three_nearest_is_the_stable_sort(m: int) -> None:
    rng = np.random.default_rng(m)
    for trial in range(300):
        g = rng.uniform(-1.0, 5.0, m)
        if trial % 3 == 0:
            g = np.round(g)  # many ties
        if trial % 7 == 0:
            g[rng.integers(m)] = np.nan
        if trial % 11 == 0:
            g[rng.integers(m)] = np.inf
        np.testing.assert_array_equal(_three_nearest(g), np.argsort(g, kind="stable")[:3])


@pytest.mark.parametrize("seed", range(6))
def test_clearance_from_the_cap_selection_equals_the_full_pass(seed: int) -> None:
    rng = np.random.default_rng(seed)
    obs = _random_set(rng, 400)
    reused = 0
    for _ in range(200):
        sigma0 = rng.uniform(-8.0, 8.0, 3)
        # the vehicle near the centre (the usual case) or far from it (the bound fails)
        x = sigma0 + rng.normal(0.0, 0.3 if rng.random() < 0.7 else 6.0, 3)
        sub, dropped = _nearest(obs, sigma0, 0.0, 16)
        got_obs, gaps, idx = _nearest_to(obs, x, CapSelection(sub, sigma0, dropped))
        reused += got_obs is sub
        want_min, want_centres = _plain(obs, x)
        assert float(gaps.min()) == want_min
        np.testing.assert_array_equal(got_obs.centres_m[idx], want_centres)
    assert reused > 50  # the shortcut is taken, not only the fallback


def test_no_selection_and_tiny_subsets_take_the_full_pass() -> None:
    rng = np.random.default_rng(9)
    obs = _random_set(rng, 30)
    x = np.zeros(3)
    got, _, _ = _nearest_to(obs, x, None)
    assert got is obs
    sub, dropped = _nearest(obs, x, 0.0, 2)
    got, gaps, _ = _nearest_to(obs, x, CapSelection(sub, x, dropped))
    assert got is obs and float(gaps.min()) == _plain(obs, x)[0]


def test_non_finite_rows_in_the_subset_take_the_full_pass() -> None:
    rng = np.random.default_rng(3)
    obs = _random_set(rng, 100)
    obs.centres_m[5] = np.nan
    x = np.zeros(3)
    sub, dropped = _nearest(obs, x, 0.0, 10)  # the NaN row ranks first: kept
    got, gaps, _ = _nearest_to(obs, x, CapSelection(sub, x, dropped))
    assert got is obs and math.isnan(float(gaps.min()))


# --------------------------------------------------------------------------- STT_OBSTACLE

def _verdict(*args: object) -> object:
    try:
        return lo.from_stt_obstacle(*args)  # type: ignore[arg-type]
    except lo.ObstacleRejected as exc:
        return ("rejected", str(exc))


def _detailed(oid: int, frame: int, action: int, pos: tuple[float, float, float],
              vel: tuple[float, float, float], r: float, rr: float, std: float) -> object:
    """The checks as written before the fast accept (the reference)."""
    if frame != lo.MAV_FRAME_LOCAL_NED:
        return ("rejected", f"STT_OBSTACLE {oid}: frame {frame} is not LOCAL_NED (1)")
    if action != 2:
        what = f"STT_OBSTACLE {oid}"
        if not all(math.isfinite(v) for v in (*pos, *vel, r, rr)):
            return ("rejected", f"{what}: non-finite state")
        if not 0 <= r <= lo.MAX_RADIUS_M:
            return ("rejected", f"{what}: radius {r} m outside [0, {lo.MAX_RADIUS_M}]")
        if max(abs(v) for v in pos) > lo.MAX_ABS_POSITION_M:
            return ("rejected", f"{what}: position {pos} beyond {lo.MAX_ABS_POSITION_M} m")
        if max(abs(v) for v in (*vel, rr)) > lo.MAX_SPEED_MPS:
            return ("rejected", f"{what}: speed above {lo.MAX_SPEED_MPS} m/s")
    return lo.ObstacleBall(oid, pos, vel, r, rr, std)


def test_stt_obstacle_fast_accept_gives_the_detailed_verdicts() -> None:
    p, s, rmax = lo.MAX_ABS_POSITION_M, lo.MAX_SPEED_MPS, lo.MAX_RADIUS_M
    specials = [0.0, -0.0, 1.5, -2.0, p, -p, math.nextafter(p, math.inf), s, -s,
                math.nextafter(s, math.inf), rmax, math.nextafter(rmax, math.inf), -1e-12,
                1e307, -1e307, 1.7e308, math.inf, -math.inf, math.nan, 3.4e38]
    rng = np.random.default_rng(0)
    cases = 0
    for _ in range(4000):
        vals = [float(rng.uniform(-5.0, 5.0)) for _ in range(8)]
        vals[6] = abs(vals[6])  # radius
        for k in rng.choice(8, size=int(rng.integers(0, 3)), replace=False):
            vals[int(k)] = specials[int(rng.integers(len(specials)))]
        pos, vel = tuple(vals[0:3]), tuple(vals[3:6])
        for action in (0, 1, 2):
            args = (42, 1, action, pos, vel, vals[6], vals[7], 0.1)
            assert _verdict(*args) == _detailed(*args), args  # type: ignore[arg-type]
            cases += 1
    assert _verdict(1, 7, 1, (0.0,) * 3, (0.0,) * 3, 0.2, 0.0, 0.0) == _detailed(
        1, 7, 1, (0.0,) * 3, (0.0,) * 3, 0.2, 0.0, 0.0)
    assert cases == 12000


# --------------------------------------------------------------------------- imports

def test_kernels_load_without_scipy_linalg() -> None:
    """numba's BLAS probe (scipy.linalg, ~0.5 s and ~10 MB at start-up) is kept out of the
    flight path; scipy.linalg itself still imports afterwards."""
    code = ("import sys\n"
            "from stt_offboard.core import tube, funnel, guard\n"
            "tube.warm_up(); funnel.warm_up(); guard.warm_up()\n"
            "assert 'scipy.linalg' not in sys.modules, 'scipy.linalg loaded'\n"
            "import scipy.linalg.cython_blas\n"
            "print('ok')\n")
    env = {k: v for k, v in os.environ.items() if k != "STT_OFFBOARD_NUMBA_BLAS"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=600, check=False)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("ok")
