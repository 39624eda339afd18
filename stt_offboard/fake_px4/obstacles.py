"""Scripted moving ball obstacles the fake publishes as STT_OBSTACLE.

A thin adapter over the simulator's obstacle scripts (:mod:`stt_offboard.sim.obstacles`), so
the fake and the lock-step simulator share one definition of every motion law. The only thing
added here is the obstacle id the scenario file chose (the simulator numbers 0..m−1), since
that id goes on the wire. Positions are local NED, metres; time is seconds since boot.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stt_offboard.core.types import ObstacleSet
from stt_offboard.sim.obstacles import ObstacleField, ObstacleSpec


@dataclass(frozen=True, slots=True)
class ScenarioObstacle:
    obstacle_id: int  # 0..65535, the STT_OBSTACLE.obstacle_id
    spec: ObstacleSpec


class ObstacleScript:
    """``at(t_s)``: the true :class:`ObstacleSet` of all scripted obstacles, with wire ids."""

    def __init__(self, obstacles: Sequence[ScenarioObstacle]) -> None:
        self.obstacles = tuple(obstacles)
        self._ids = np.array([o.obstacle_id for o in self.obstacles], dtype=np.int64)
        self._field = ObstacleField([o.spec for o in self.obstacles], dim=3)

    def __len__(self) -> int:
        return len(self.obstacles)

    def at(self, t_s: float) -> ObstacleSet:
        s = self._field.at(t_s)
        return ObstacleSet(t_s=s.t_s, ids=self._ids, centres_m=s.centres_m,
                           velocities_mps=s.velocities_mps, radii_m=s.radii_m,
                           radius_rates_mps=s.radius_rates_mps)
