"""ObstacleSet.concat: the one way sets are joined (mission checks, the runtime's tube input);
ObstacleSet.validated: the one validation of obstacles entering the core."""

from __future__ import annotations

import math
from typing import Any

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


# --------------------------------------------------------------------------------------
# ObstacleSet.validated: the one validation of obstacles entering the core (issue 20)
# --------------------------------------------------------------------------------------


def _fields(m: int = 2, dim: int = 3) -> dict[str, Any]:
    return {"t_s": 0.5, "ids": np.arange(m, dtype=np.int64),
            "centres_m": np.full((m, dim), 3.0), "velocities_mps": np.zeros((m, dim)),
            "radii_m": np.full(m, 0.3), "radius_rates_mps": np.zeros(m)}


@pytest.mark.parametrize(("change", "message"), [
    ({"t_s": math.nan}, "obstacles.t_s must be finite, got nan"),
    ({"centres_m": np.array([[3.0, 3.0, 3.0], [math.inf, 3.0, 3.0]])},
     "obstacles.centres_m contains non-finite values: array([["),
    ({"velocities_mps": np.array([[0.0, math.nan, 0.0], [0.0, 0.0, 0.0]])},
     "obstacles.velocities_mps contains non-finite values: array([["),
    ({"radius_rates_mps": np.array([0.0, math.nan])},
     "obstacles.radius_rates_mps contains non-finite values: array([ 0., nan])"),
    ({"radii_m": np.array([0.3, -0.1])}, "obstacles.radii_m must be >= 0, got array([ 0.3, -0.1])"),
    ({"radii_m": np.array([math.nan, 0.1])},
     "obstacles.radii_m contains non-finite values: array([nan, 0.1])"),
    ({"radii_m": np.array([0.3, math.inf])},
     "obstacles.radii_m contains non-finite values: array([0.3, inf])"),
    ({"centres_m": np.full((2, 2), 3.0)}, "obstacles.centres_m must have shape (2, 3), got (2, 2)"),
    ({"centres_m": np.full(6, 3.0)}, "obstacles.centres_m must have shape (2, 3), got (6,)"),
    ({"velocities_mps": np.zeros((3, 3))},
     "obstacles.velocities_mps must have shape (2, 3), got (3, 3)"),
    ({"radii_m": np.zeros(3)}, "obstacles.radii_m and radius_rates_mps must have shape (2,)"),
    ({"ids": np.zeros((2, 1), dtype=np.int64)}, "obstacles.ids must have shape (m,), got (2, 1)"),
])
def test_validated_rejects_bad_input_naming_it(change: dict[str, Any], message: str) -> None:
    """A NaN, an infinity, a negative radius or a wrong shape is refused at the entry, the
    message naming the array (the link's snapshot and the simulator build sets this way)."""
    with pytest.raises(ValueError) as err:
        ObstacleSet.validated(**{**_fields(), **change}, dim=3)
    assert str(err.value).startswith(message), str(err.value)


def test_validated_dimension_is_checked_only_when_given() -> None:
    f = {**_fields(), "centres_m": np.full((2, 2), 3.0), "velocities_mps": np.zeros((2, 2))}
    assert ObstacleSet.validated(**f).centres_m.shape == (2, 2)
    with pytest.raises(ValueError, match=r"centres_m must have shape \(2, 3\)"):
        ObstacleSet.validated(**f, dim=3)
    with pytest.raises(ValueError, match=r"centres_m must have shape \(2, n\), got \(4,\)"):
        ObstacleSet.validated(**{**f, "centres_m": np.zeros(4)})


def test_validated_converts_once_to_the_kernels_types_and_copies_nothing_else() -> None:
    """Kernel-typed arrays (writable C-contiguous float64, int64 ids) are kept as they are;
    views, read-only arrays, other dtypes and an int time become them, with the same values;
    huge finite entries (whose sum overflows) are legal."""
    good = _fields()
    out = ObstacleSet.validated(**good, dim=3)
    assert all(getattr(out, k) is v for k, v in good.items() if k != "t_s")
    wide = np.zeros((2, 6))
    wide[:, ::2] = 3.0
    ro = np.full(2, 0.3)
    ro.flags.writeable = False
    odd = ObstacleSet.validated(1, np.arange(2, dtype=np.int32), wide[:, ::2],
                                np.zeros((2, 3), dtype=np.float32, order="F"), ro,
                                [0.0, 0.0], dim=3)
    assert type(odd.t_s) is float and odd.t_s == 1.0
    for name, dtype in (("ids", np.int64), ("centres_m", np.float64),
                        ("velocities_mps", np.float64), ("radii_m", np.float64),
                        ("radius_rates_mps", np.float64)):
        arr = getattr(odd, name)
        assert arr.dtype == dtype and arr.flags.c_contiguous and arr.flags.writeable, name
    np.testing.assert_array_equal(odd.centres_m, good["centres_m"])
    np.testing.assert_array_equal(odd.radii_m, good["radii_m"])
    huge = ObstacleSet.validated(**{**good, "radii_m": np.array([0.3, 1e308]),
                                    "radius_rates_mps": np.array([0.0, 1e308])})
    assert huge.radii_m[1] == 1e308
    empty = ObstacleSet.validated(0.0, np.zeros(0, dtype=np.int64), np.zeros((0, 2)),
                                  np.zeros((0, 2)), np.zeros(0), np.zeros(0), dim=2)
    assert empty.count == 0
