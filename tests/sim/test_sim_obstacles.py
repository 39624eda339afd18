"""Scripted obstacles: analytic laws, bouncing, random walk determinism, radius law."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stt_offboard.sim.obstacles import (
    Bouncing,
    Circular,
    ConstantVelocity,
    ObstacleField,
    ObstacleSpec,
    RandomWalk,
    clearance_m,
)


def test_constant_velocity_and_circular_are_analytic() -> None:
    f = ObstacleField([
        ObstacleSpec(ConstantVelocity((1.0, 2.0), (0.5, -1.0)), radius_m=0.3),
        ObstacleSpec(Circular((0.0, 0.0), 2.0, 0.5, phase_rad=0.0), radius_m=0.2),
    ], dim=2)
    s = f.at(2.0)
    assert s.centres_m[0] == pytest.approx([2.0, 0.0])
    assert s.velocities_mps[0] == pytest.approx([0.5, -1.0])
    assert s.centres_m[1] == pytest.approx([2.0 * math.cos(1.0), 2.0 * math.sin(1.0)])
    assert s.velocities_mps[1] == pytest.approx([-math.sin(1.0), math.cos(1.0)])
    assert list(s.ids) == [0, 1] and s.radii_m == pytest.approx([0.3, 0.2])


def test_bouncing_reflects_at_the_walls() -> None:
    f = ObstacleField([ObstacleSpec(Bouncing((8.0, 5.0), (1.0, 0.0), (0.0, 0.0), (9.0, 9.0)),
                                    radius_m=0.5)], dim=2)
    assert f.at(0.5).centres_m[0] == pytest.approx([8.5, 5.0])
    s = f.at(2.0)  # 8 → 9 at t = 1, back to 8 at t = 2
    assert s.centres_m[0] == pytest.approx([8.0, 5.0])
    assert s.velocities_mps[0] == pytest.approx([-1.0, 0.0])
    s = f.at(11.5)  # 9 → 0 takes 9 s: at t = 10 it is at 0, then forward again
    assert s.centres_m[0] == pytest.approx([1.5, 5.0])
    assert s.velocities_mps[0][0] == 1.0
    traj = np.array([f.at(t).centres_m[0, 0] for t in np.linspace(0, 40, 4001)])
    assert traj.min() >= 0.0 and traj.max() <= 9.0


def test_circular_in_a_tilted_plane_stays_at_the_orbit_radius() -> None:
    s2, s6 = 1 / math.sqrt(2), 1 / math.sqrt(6)
    f = ObstacleField([ObstacleSpec(Circular((5.0, 5.0, 5.0), 1.5, 0.7, 0.3, (s2, -s2, 0.0),
                                             (s6, s6, -2 * s6)), radius_m=0.5)], dim=3)
    for t in (0.0, 1.3, 7.7):
        o = f.at(t)
        assert np.linalg.norm(o.centres_m[0] - 5.0) == pytest.approx(1.5)
        assert np.linalg.norm(o.velocities_mps[0]) == pytest.approx(1.05)
    with pytest.raises(ValueError, match="orthonormal"):
        ObstacleField([ObstacleSpec(Circular((0, 0, 0), 1, 1, 0, (1, 0, 0), (1, 0, 0)), 0.1)], 3)


def test_random_walk_is_seeded_bounded_and_speed_limited() -> None:
    def field(seed: int) -> ObstacleField:
        return ObstacleField([ObstacleSpec(RandomWalk((4.0, 4.0), 0.8, (0.0, 0.0), (9.0, 9.0),
                                                      accel_std_mps2=2.0, seed=seed,
                                                      horizon_s=30.0), radius_m=0.3)], dim=2)

    a, b, c = field(5), field(5), field(6)
    ts = np.linspace(0.0, 30.0, 601)
    pa = np.array([a.at(t).centres_m[0] for t in ts])
    np.testing.assert_array_equal(pa, np.array([b.at(t).centres_m[0] for t in ts]))
    assert not np.array_equal(pa, np.array([c.at(t).centres_m[0] for t in ts]))
    assert pa.min() >= 0.0 and pa.max() <= 9.0
    speed = np.linalg.norm(np.diff(pa, axis=0), axis=1) / (ts[1] - ts[0])
    assert speed.max() <= 0.8 + 1e-9 and speed.mean() > 0.1
    # after the horizon it stays where it was
    assert a.at(100.0).centres_m[0] == pytest.approx(a.at(30.0).centres_m[0])


def test_radius_law_and_its_rate() -> None:
    f = ObstacleField([ObstacleSpec(ConstantVelocity((0.0, 0.0), (0.0, 0.0)), radius_m=0.5,
                                    radius_amplitude_m=0.2, radius_rate_rad_s=2.0)], dim=2)
    s = f.at(0.25)
    assert s.radii_m[0] == pytest.approx(0.5 + 0.2 * math.sin(0.5))
    assert s.radius_rates_mps[0] == pytest.approx(0.4 * math.cos(0.5))
    big = ObstacleField([ObstacleSpec(ConstantVelocity((0.0, 0.0), (0.0, 0.0)), radius_m=0.1,
                                      radius_amplitude_m=0.5, radius_rate_rad_s=1.0)], dim=2)
    s = big.at(-math.pi / 2 + 2 * math.pi)
    assert s.radii_m[0] == 0.0 and s.radius_rates_mps[0] == 0.0


def test_stepping_matches_evaluation_and_clearance() -> None:
    f = ObstacleField([ObstacleSpec(ConstantVelocity((3.0, 0.0), (-1.0, 0.0)), radius_m=1.0)],
                      dim=2)
    f.reset()
    for _ in range(50):
        s = f.step(0.02)
    assert s.t_s == pytest.approx(1.0)
    assert s.centres_m[0] == pytest.approx(f.at(1.0).centres_m[0])
    assert clearance_m(np.zeros(2), s, vehicle_radius_m=0.2) == pytest.approx(0.8)
    assert ObstacleField([], dim=3).at(1.0).count == 0


def test_bad_specs_are_named() -> None:
    with pytest.raises(ValueError, match="radius_m"):
        ObstacleSpec(ConstantVelocity((0.0, 0.0), (0.0, 0.0)), radius_m=-1.0)
    with pytest.raises(ValueError, match="outside its box"):
        ObstacleField([ObstacleSpec(Bouncing((10.0, 0.0), (0, 0), (0, 0), (9, 9)), 0.1)], 2)
    with pytest.raises(ValueError, match="start_m"):
        ObstacleField([ObstacleSpec(ConstantVelocity((0.0,), (0.0, 0.0)), 0.1)], 2)
