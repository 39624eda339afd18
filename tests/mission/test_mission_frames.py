"""ENU ↔ NED in its one place (stt_offboard/mission/frames.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stt_offboard.mission.frames import box_to_ned, enu_to_ned, ned_to_enu, spec_to_ned, to_ned
from stt_offboard.sim.obstacles import (
    Bouncing,
    Circular,
    ConstantVelocity,
    ObstacleField,
    ObstacleSpec,
)

M3 = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def test_known_vectors() -> None:
    assert enu_to_ned((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)  # east 1, north 2, up 3
    assert enu_to_ned((1.0, 2.0)) == (2.0, 1.0)
    assert enu_to_ned((0.5, 0.0, 0.0)) == (0.0, 0.5, 0.0)  # east is NED's second axis
    assert to_ned((1.0, 2.0, 3.0), "ned") == (1.0, 2.0, 3.0)
    # no negative zero in the output (it prints as -0.0 in logs)
    assert math.copysign(1.0, enu_to_ned((0.0, 0.0, 0.0))[2]) == 1.0


def test_round_trip_random() -> None:
    rng = np.random.default_rng(5)
    for _ in range(100):
        v = tuple(rng.normal(size=int(rng.integers(2, 4))))
        assert ned_to_enu(enu_to_ned(v)) == pytest.approx(v)
        assert np.allclose(enu_to_ned(v), (M3[: len(v), : len(v)] if len(v) == 3
                                           else np.array([[0, 1], [1, 0]])) @ np.array(v))


def test_paper_3d_altitudes_come_out_negative_down() -> None:
    assert enu_to_ned((1.0, 1.0, 1.0))[2] == -1.0
    assert enu_to_ned((8.0, 8.0, 8.0))[2] == -8.0


def test_box_is_re_sorted() -> None:
    lo, hi = box_to_ned((0.0, 1.0, 2.0), (9.0, 8.0, 7.0), "enu")
    assert lo == (1.0, 0.0, -7.0) and hi == (8.0, 9.0, -2.0)
    assert all(a < b for a, b in zip(lo, hi, strict=True))
    with pytest.raises(ValueError, match="2 or 3 components"):
        enu_to_ned((1.0,))


@pytest.mark.parametrize("spec", [
    ObstacleSpec(ConstantVelocity((1.0, 2.0, 3.0), (0.3, -0.2, 0.1)), 0.4),
    ObstacleSpec(Bouncing((1.0, 2.0, 3.0), (0.7, -0.5, 0.9), (0.0, 0.0, 1.0), (4.0, 5.0, 6.0)),
                 0.3, radius_amplitude_m=0.1, radius_rate_rad_s=0.7),
    ObstacleSpec(Circular((3.0, 3.0, 3.0), 1.0, 0.6, 0.3), 0.5),
    ObstacleSpec(Circular((3.0, 3.0, 3.0), 1.0, 0.6, 0.3, axis1=(0.0, 0.6, 0.8),
                          axis2=(1.0, 0.0, 0.0)), 0.5),
])
def test_obstacle_laws_map_exactly(spec: ObstacleSpec) -> None:
    """o_ned(t) = M o_enu(t) for every deterministic law (bounce: the wall fold commutes)."""
    enu = ObstacleField([spec], 3)
    ned = ObstacleField([spec_to_ned(spec, "enu", 3)], 3)
    for t in np.linspace(0.0, 30.0, 61):
        a, b = enu.at(float(t)), ned.at(float(t))
        assert np.allclose(b.centres_m[0], M3 @ a.centres_m[0], atol=1e-12)
        assert np.allclose(b.velocities_mps[0], M3 @ a.velocities_mps[0], atol=1e-12)
        assert b.radii_m[0] == pytest.approx(a.radii_m[0])
