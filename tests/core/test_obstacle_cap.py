"""The obstacle cap of the flight stack (deviation T18): the tube and its look-ahead are handed
at most ``max_obstacles`` obstacles (the nearest by gap), the certificate still sees all."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from stt_offboard.core import tube as tube_mod
from stt_offboard.core.flight_stack import (
    FlightStack,
    certify_all_obstacles,
    nearest_obstacles,
)
from stt_offboard.core.profiles import PROFILES, QUAD_2D, QUAD_3D
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask
from stt_offboard.sim.scenarios import paper_case_3d

K = 16
TASK = ReachAvoidTask(start_m=(0.0, 0.0, 0.0), start_radius_m=1.0, target_m=(8.0, 0.0, 0.0),
                      target_radius_m=1.0, t_c_s=12.0)


def _crowd(n: int, seed: int) -> ObstacleSet:
    """``n`` slow balls in a cylinder of radius 2.5 m round the leg, clear of S and T."""
    rng = np.random.default_rng(seed)
    pts: list[np.ndarray] = []
    while len(pts) < n:
        r = 2.5 * np.sqrt(rng.uniform())
        phi = rng.uniform(0.0, 2.0 * np.pi)
        p = np.array([rng.uniform(-1.0, 9.0), r * np.cos(phi), r * np.sin(phi)])
        if min(np.linalg.norm(p), np.linalg.norm(p - np.array([8.0, 0.0, 0.0]))) > 1.6:
            pts.append(p)
    return ObstacleSet(t_s=0.0, ids=np.arange(n, dtype=np.int64), centres_m=np.asarray(pts),
                       velocities_mps=rng.uniform(-0.2, 0.2, size=(n, 3)),
                       radii_m=rng.uniform(0.1, 0.2, size=n), radius_rates_mps=np.zeros(n))


def _fly(stack: FlightStack, obs0: ObstacleSet, ticks: int) -> list[float]:
    """Closed loop with an ideal double integrator; returns max over ticks of how far the
    certificate's clearance is from the exact one over ALL obstacles."""
    stack.reset(TASK)
    x, v = np.zeros(3), np.zeros(3)
    errors = []
    for k in range(ticks):
        t = 0.02 * k
        obs = obs0.extrapolated(t)
        tick = stack.step(t, x, v, obs)
        s = tick.sample
        exact = float(np.min(np.linalg.norm(obs.centres_m - s.centre_m, axis=1)
                             - obs.radii_m)) - s.radius_m
        errors.append(abs(s.certificate.clearance_m - exact))
        a = np.asarray(tick.command)
        x, v = x + 0.02 * v + 2e-4 * a, v + 0.02 * a
    return errors


def _spy(monkeypatch: pytest.MonkeyPatch) -> dict[str, list[int]]:
    """Record the obstacle counts handed to the tube's step and its look-ahead rollouts."""
    seen: dict[str, list[int]] = {"step": [], "rollouts": []}
    step, rollouts = tube_mod.SpatiotemporalTube.step, tube_mod.SpatiotemporalTube.rollouts

    def spy_step(self, t_s, obstacles):  # type: ignore[no-untyped-def]
        seen["step"].append(obstacles.count)
        return step(self, t_s, obstacles)

    def spy_rollouts(self, obstacles, *a, **kw):  # type: ignore[no-untyped-def]
        seen["rollouts"].append(obstacles.count)
        return rollouts(self, obstacles, *a, **kw)

    monkeypatch.setattr(tube_mod.SpatiotemporalTube, "step", spy_step)
    monkeypatch.setattr(tube_mod.SpatiotemporalTube, "rollouts", spy_rollouts)
    return seen


def test_the_cap_bounds_the_obstacles_handed_to_the_tube_and_the_lookahead(
        monkeypatch: pytest.MonkeyPatch) -> None:
    obs0 = _crowd(300, seed=1)
    seen = _spy(monkeypatch)
    capped = FlightStack(replace(QUAD_3D, max_obstacles=K))
    errors = _fly(capped, obs0, 150)
    assert seen["rollouts"], "the look-ahead never predicted: the scene is not a crowd"
    assert max(seen["step"]) == K and max(seen["rollouts"]) <= K
    assert capped.work.max_obstacles_to_kernels == K and capped.work.obstacles_in == 300
    assert capped.work.capped_ticks == 150
    # the certificate is the exact one over all 300 obstacles on every tick
    assert max(errors) < 1e-9
    # without the cap the same flight hands them every obstacle (the spy can tell)
    seen["step"].clear()
    _fly(FlightStack(QUAD_3D), obs0, 5)
    assert max(seen["step"]) == 300


def test_nearest_obstacles_are_the_k_smallest_gaps_in_set_order() -> None:
    obs = _crowd(200, seed=2).extrapolated(0.0)
    centre = np.array([3.0, 0.2, -0.1])
    near = nearest_obstacles(obs, centre, 0.5, K)
    moved = obs.extrapolated(0.5)
    gap = np.linalg.norm(moved.centres_m - centre, axis=1) - moved.radii_m
    want = np.sort(np.argsort(gap, kind="stable")[:K])
    np.testing.assert_array_equal(near.ids, obs.ids[want])
    np.testing.assert_array_equal(near.centres_m, obs.centres_m[want])  # as reported
    assert near.t_s == obs.t_s
    assert nearest_obstacles(obs, centre, 0.5, 0) is obs
    assert nearest_obstacles(obs, centre, 0.5, 200) is obs
    bad = replace(obs, centres_m=obs.centres_m.copy())
    bad.centres_m[150] = np.nan  # a non-finite row is kept, so the tube reports it
    assert 150 in nearest_obstacles(bad, centre, 0.0, K).ids


def test_the_certificate_sees_an_obstacle_the_cap_dropped() -> None:
    stack = FlightStack(QUAD_3D)
    stack.reset(TASK)
    far = ObstacleSet(t_s=0.0, ids=np.array([1], dtype=np.int64),
                      centres_m=np.array([[0.0, 3.0, 0.0]]), velocities_mps=np.zeros((1, 3)),
                      radii_m=np.array([0.2]), radius_rates_mps=np.zeros(1))
    sample = stack.step(0.0, np.zeros(3), np.zeros(3), far).sample
    assert sample.certificate.ok
    inside = ObstacleSet(t_s=0.0, ids=np.array([1, 2], dtype=np.int64),
                         centres_m=np.array([[0.0, 3.0, 0.0], [0.3, 0.0, 0.0]]),
                         velocities_mps=np.zeros((2, 3)), radii_m=np.array([0.2, 0.1]),
                         radius_rates_mps=np.zeros(2))
    fixed = certify_all_obstacles(sample, inside, QUAD_3D.tube)
    c = fixed.certificate
    assert not c.ok and not c.tube_clear and c.centre_margin_ok
    assert c.clearance_m == pytest.approx(0.3 - 0.1 - sample.radius_m, abs=1e-12)
    assert c.centre_margin_m == pytest.approx(0.2 - QUAD_3D.tube.rho_min_m, abs=1e-12)
    assert (fixed.centre_m is sample.centre_m and fixed.radius_m == sample.radius_m
            and c.substeps == sample.certificate.substeps)
    assert certify_all_obstacles(sample, far, QUAD_3D.tube) is sample  # nothing nearer


def test_at_most_k_obstacles_the_capped_stack_is_the_uncapped_one() -> None:
    sc = paper_case_3d()
    assert sc.obstacles.at(0.0).count <= K
    a, b = FlightStack(QUAD_3D), FlightStack(replace(QUAD_3D, max_obstacles=K))
    a.reset(sc.task)
    b.reset(sc.task)
    x, v = np.asarray(sc.task.start_m, dtype=np.float64), np.zeros(3)
    for k in range(300):
        t = 0.02 * k
        obs = sc.obstacles.at(t)
        ta, tb = a.step(t, x, v, obs), b.step(t, x, v, obs)
        np.testing.assert_array_equal(ta.command, tb.command)
        np.testing.assert_array_equal(ta.sample.centre_m, tb.sample.centre_m)
        assert ta.sample.radius_m == tb.sample.radius_m
        assert ta.sample.certificate == tb.sample.certificate
        x, v = x + 0.02 * v + 2e-4 * ta.command, v + 0.02 * ta.command
    assert b.work.capped_ticks == 0


def test_the_cap_is_validated_and_on_in_every_flight_profile() -> None:
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="max_obstacles"):
            FlightStack(replace(QUAD_3D, max_obstacles=bad))  # type: ignore[arg-type]
    # off in the simulator's presets (its scenarios unchanged), on wherever a mission flies
    assert QUAD_3D.max_obstacles == 0 and QUAD_2D.max_obstacles == 0
    for name, p in PROFILES.items():
        assert p.max_obstacles > 0, name


def _nearest_reference(obstacles: ObstacleSet, centre_m: np.ndarray, t_s: float,
                       k: int) -> tuple[np.ndarray, float]:
    """The oracle: flight_stack._nearest as numpy wrote it before the kernel (argpartition),
    returning the kept rows and the smallest gap left out."""
    c, r = obstacles.centres_m, obstacles.radii_m
    dt = t_s - obstacles.t_s
    if dt != 0.0:
        c = c + dt * obstacles.velocities_mps
        r = np.maximum(r + dt * obstacles.radius_rates_mps, 0.0)
    diff = c - centre_m
    gap = np.sqrt(np.einsum("ij,ij->i", diff, diff)) - r
    gap[~np.isfinite(gap)] = -np.inf
    part = np.argpartition(gap, k)
    return np.sort(part[:k]), float(gap[part[k]])


@pytest.mark.parametrize("seed", range(40))
def test_the_selection_kernel_is_the_numpy_oracle(seed: int) -> None:
    from stt_offboard.core.flight_stack import _nearest, _warm_up_nearest

    _warm_up_nearest()  # the locked specialisation, as in flight
    rng = np.random.default_rng(seed)
    n = int(rng.integers(20, 1500))
    k = int(rng.integers(1, n))
    dim = int(rng.integers(2, 4))
    obs = ObstacleSet(t_s=0.0, ids=rng.permutation(n).astype(np.int64),
                      centres_m=rng.uniform(-30.0, 30.0, (n, dim)),
                      velocities_mps=rng.uniform(-2.0, 2.0, (n, dim)),
                      radii_m=rng.uniform(0.0, 1.0, n),
                      radius_rates_mps=rng.uniform(-0.5, 0.5, n))
    centre = rng.uniform(-5.0, 5.0, dim)
    t_s = float(rng.choice([0.0, 0.013, 1.7]))  # radii shrink below 0 at 1.7 s: the clamp
    sub, dropped = _nearest(obs, centre, t_s, k)
    rows, want_dropped = _nearest_reference(obs, centre, t_s, k)
    np.testing.assert_array_equal(sub.ids, obs.ids[rows])
    np.testing.assert_array_equal(sub.centres_m, obs.centres_m[rows])
    # the same gap to the last few ulps: numpy's einsum sums a 3-vector's squares as
    # (x² + z²) + y², the kernel in order; the choice of rows is the same
    assert dropped == pytest.approx(want_dropped, rel=1e-14, abs=1e-14)


def test_ties_at_the_kth_gap_keep_the_lower_rows_and_non_finite_rows_first() -> None:
    from stt_offboard.core.flight_stack import _nearest

    n = 10
    centres = np.zeros((n, 3))
    centres[:, 0] = [5.0, 1.0, 3.0, 3.0, 3.0, 9.0, 3.0, 2.0, 7.0, 3.0]
    obs = ObstacleSet(t_s=0.0, ids=np.arange(100, 100 + n, dtype=np.int64), centres_m=centres,
                      velocities_mps=np.zeros((n, 3)), radii_m=np.zeros(n),
                      radius_rates_mps=np.zeros(n))
    sub, dropped = _nearest(obs, np.zeros(3), 0.0, 4)  # gaps 1, 2 then 3 (rows 2,3,4,6,9)
    assert sub.ids.tolist() == [101, 102, 103, 107] and dropped == 3.0
    bad = replace(obs, velocities_mps=obs.velocities_mps.copy())
    bad.velocities_mps[5, 0] = np.inf  # extrapolated to inf: a non-finite gap ranks first
    sub, dropped = _nearest(bad, np.zeros(3), 0.5, 2)
    assert sub.ids.tolist() == [101, 105] and dropped == 2.0


def test_mismatched_obstacle_arrays_are_refused_before_the_kernel() -> None:
    from stt_offboard.core.flight_stack import _nearest

    obs = _crowd(40, seed=3)
    short = object.__new__(ObstacleSet)  # what validation would refuse, built around it
    for name in ("t_s", "ids", "centres_m", "radii_m", "radius_rates_mps"):
        object.__setattr__(short, name, getattr(obs, name))
    object.__setattr__(short, "velocities_mps", obs.velocities_mps[:10])
    with pytest.raises(ValueError, match="obstacle arrays disagree"):
        _nearest(short, np.zeros(3), 0.1, 5)
