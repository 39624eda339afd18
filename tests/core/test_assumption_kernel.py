"""The paper's assumption checks of a mission (core/assumptions.py): verdicts and messages.
Γ(0) is the tube kernel's sample, compiled in this process and plain Python in the
``stt-offboard check`` process (STT_OFFBOARD_NO_NUMBA); tests/mission/test_mission_corpus.py
checks that the check process gives every mission this process's verdicts word for word."""

from __future__ import annotations

import numpy as np
import pytest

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


VERDICTS = {  # (k1·t_c > 1, ρ_max fits, start clear, speed feasible, workspace fits)
    "clear": (True, True, True, True, True),
    "start blocked": (True, True, False, True, True),
    "too fast, fenced": (False, True, True, False, False),
}
START_BLOCKED = ("start not clear: centre margin -0.3 m (must be > 0), tube clearance "
                 "1.42003e-09 m (must be >= 0), radius positive: False, workspace clearance "
                 "inf m (must be >= 0)")


@pytest.mark.parametrize(("name", "task", "obs"), CASES, ids=[c[0] for c in CASES])
def test_verdicts_and_messages(name: str, task: ReachAvoidTask, obs: ObstacleSet) -> None:
    v = check_mission_assumptions(task, QUAD_3D.tube, obs)
    assert (v.k1_tc_gt_1, v.rho_max_fits, v.start_clear, v.speed_feasible,
            v.workspace_fits) == VERDICTS[name]
    assert v.ok == (name == "clear") and len(v.messages) == VERDICTS[name].count(False)
    if name == "start blocked":  # Γ(0) from the tube kernel: its numbers, word for word
        assert v.messages == (START_BLOCKED,)
