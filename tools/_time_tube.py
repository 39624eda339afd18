"""Quick timing of SpatiotemporalTube.step (a benchmark for the tube's author, not a test).

Usage: python tools/_time_tube.py
Reports mean µs per step for 2D/3D × obstacle counts, in a quiet scene (obstacles far from the
centre: 1 sub-step, nothing active) and a busy one (obstacles crowding the centre's path).
"""

from __future__ import annotations

import time

import numpy as np

from stt_offboard.core.tube import VEHICLE_PARAMS, SpatiotemporalTube
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask


def scene(dim: int, m: int, busy: bool, rng: np.random.Generator) -> ObstacleSet:
    if busy:
        centres = rng.uniform(2.0, 7.0, size=(m, dim))
        radii = np.full(m, 0.05 if m > 100 else 0.3)
    else:
        centres = rng.uniform(20.0, 40.0, size=(m, dim))
        radii = np.full(m, 0.3)
    vel = rng.uniform(-0.5, 0.5, size=(m, dim))
    return ObstacleSet(0.0, np.arange(m, dtype=np.int64), centres, vel, radii, np.zeros(m))


def run(dim: int, m: int, busy: bool, ticks: int = 400) -> tuple[float, float, float]:
    rng = np.random.default_rng(1)
    task = ReachAvoidTask((1.0,) * dim, 1.0, (8.0,) * dim, 1.0, 16.0)
    obs = scene(dim, m, busy, rng)
    if busy:  # keep the start clear
        d = np.sqrt(((obs.centres_m - 1.0) ** 2).sum(axis=1)) - obs.radii_m
        keep = d > 1.0
        obs = ObstacleSet(
            0.0,
            obs.ids[keep],
            obs.centres_m[keep],
            obs.velocities_mps[keep],
            obs.radii_m[keep],
            obs.radius_rates_mps[keep],
        )
    tube = SpatiotemporalTube(task, VEHICLE_PARAMS)
    tube.sample(obs)
    frames = [obs.extrapolated(0.02 * k) for k in range(1, ticks + 1)]
    # The machine is shared: report the best 20-tick block (the uncontended speed) as "mean".
    subs = 0
    blocks = []
    for b in range(0, ticks, 20):
        t0 = time.perf_counter()
        for k in range(b + 1, b + 21):
            s = tube.step(0.02 * k, frames[k - 1])
            subs += s.certificate.substeps
        blocks.append((time.perf_counter() - t0) / 20)
    return min(blocks) * 1e6, subs / ticks, obs.count


def main() -> None:
    for busy in (False, True):
        for dim in (2, 3):
            for m in (1, 10, 50, 100, 1000):
                best = min(run(dim, m, busy) for _ in range(2))
                print(
                    f"{'busy ' if busy else 'quiet'} {dim}D m={best[2]:5d}  "
                    f"mean {best[0]:7.1f} us  substeps/tick {best[1]:.2f}"
                )


if __name__ == "__main__":
    main()
