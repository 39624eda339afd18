"""ObstacleSet.concat: the one way sets are joined (mission checks, the runtime's tube input)."""

from __future__ import annotations

import numpy as np
import pytest

from stt_offboard.core.types import ObstacleSet


def _one(oid: int, x: float, t_s: float) -> ObstacleSet:
    return ObstacleSet(t_s=t_s, ids=np.array([oid]), centres_m=np.array([[x, 0.0]]),
                       velocities_mps=np.array([[0.1, 0.0]]), radii_m=np.array([0.3]),
                       radius_rates_mps=np.array([0.0]))


def test_concat_keeps_order_and_restamps() -> None:
    out = ObstacleSet.concat((_one(1, 1.0, 5.0), ObstacleSet.empty(2, 5.0), _one(2, 2.0, 5.0)),
                             0.25)
    assert out.t_s == 0.25 and out.ids.tolist() == [1, 2]
    np.testing.assert_array_equal(out.centres_m, [[1.0, 0.0], [2.0, 0.0]])
    assert out.velocities_mps.shape == (2, 2) and out.radii_m.tolist() == [0.3, 0.3]
    empty = ObstacleSet.concat((ObstacleSet.empty(3, 1.0), ObstacleSet.empty(3, 1.0)), 1.0)
    assert empty.count == 0 and empty.centres_m.shape == (0, 3)
    with pytest.raises(ValueError, match="at least one"):
        ObstacleSet.concat((), 0.0)
