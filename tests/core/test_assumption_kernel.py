"""The mission loader checks the paper's assumptions on the tube's numpy reference path (so
validating loads no compiled kernel before the flight's warm-up): the verdict and its
messages must be those of the compiled path the flight stack uses."""

from __future__ import annotations

import numpy as np
import pytest

from stt_offboard.core._jit import HAVE_NUMBA
from stt_offboard.core.assumptions import check_mission_assumptions
from stt_offboard.core.profiles import QUAD_3D
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask, Workspace


def _obstacles(centres: list[tuple[float, float, float]], radius_m: float) -> ObstacleSet:
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    n = c.shape[0]
    return ObstacleSet(0.0, np.arange(n, dtype=np.int64), c, np.zeros((n, 3)),
                       np.full(n, radius_m), np.zeros(n))


CASES = [
    ("clear", ReachAvoidTask((0.0, 0.0, -2.0), 1.0, (8.0, 0.0, -2.0), 1.0, 20.0),
     _obstacles([(4.0, 0.5, -2.0), (6.0, -3.0, -2.0)], 0.3)),
    ("start blocked", ReachAvoidTask((0.0, 0.0, -2.0), 1.0, (8.0, 0.0, -2.0), 1.0, 20.0),
     _obstacles([(0.2, 0.0, -2.0)], 0.4)),
    ("too fast, fenced", ReachAvoidTask((0.0, 0.0, -2.0), 1.0, (30.0, 0.0, -2.0), 1.0, 4.0,
                                        workspace=Workspace((-0.5, -5.0, -6.0),
                                                            (40.0, 5.0, 0.0))),
     _obstacles([], 0.3)),
]


@pytest.mark.skipif(not HAVE_NUMBA, reason="compares the compiled path with the reference")
@pytest.mark.parametrize(("name", "task", "obs"), CASES, ids=[c[0] for c in CASES])
def test_numpy_path_gives_the_compiled_verdict(name: str, task: ReachAvoidTask,
                                               obs: ObstacleSet) -> None:
    ref = check_mission_assumptions(task, QUAD_3D.tube, obs, kernel="numpy")
    fast = check_mission_assumptions(task, QUAD_3D.tube, obs, kernel="numba")
    assert ref == fast
    assert ref.ok == (name == "clear")


def test_unknown_kernel_is_refused() -> None:
    task, obs = CASES[0][1], CASES[0][2]
    with pytest.raises(ValueError, match="kernel"):
        check_mission_assumptions(task, QUAD_3D.tube, obs, kernel="fortran")  # type: ignore[arg-type]
