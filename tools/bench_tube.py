#!/usr/bin/env python3
"""Timing of SpatiotemporalTube.step alone, per scene and obstacle count (for the tube's author).

    python3 tools/bench_tube.py [--dims 2 3] [--counts 1 10 50 100 1000]
                                [--kinds quiet near busy]
                                [--ticks 400] [--json]

What it measures: the CPU time of one ``tube.step`` (no funnel, no look-ahead, no app), with
the tube author's vehicle-mode preset ``VEHICLE_TUBE`` (centre acceleration limit on), 50 Hz,
``--ticks`` ticks from t = 0, in three synthetic scenes:
  quiet  obstacles 20-40 m away: 1 sub-step, nothing active, radius = ρ_max shortcut;
  near   obstacles 2.5-4 m off the path: inside the radius cutoff (smooth-min evaluated)
         but outside the activation distance: still the 1-sub-step fast path;
  busy   obstacles strewn over the path (radius 0.3 m, 0.05 m for m > 100): avoidance
         active on most ticks, general path, sub-steps when close.
Times are CPU time of this process (time.process_time: robust to other jobs on a shared
machine, though cache contention still inflates it). "mean" is over all ticks, "best" is the
best 20-tick block; each case runs twice and the run with the better best block is shown.
Seeded (numpy generator seed 1), so the sub-step and activity columns are reproducible; the
times are not. It times the tube's kernels as they run in this process: compiled (numba), or
plain Python with STT_OFFBOARD_NO_NUMBA=1 (every row says which, "kernel"). A few seconds of
CPU with the defaults (compiled).
The whole 50 Hz tick (tube + look-ahead + funnel + guard) is ``tools/bench_tick.py``.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

from stt_offboard.core.profiles import VEHICLE_TUBE
from stt_offboard.core.tube import SpatiotemporalTube
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask


def scene(dim: int, m: int, kind: str, rng: np.random.Generator) -> ObstacleSet:
    vel = rng.uniform(-0.5, 0.5, size=(m, dim))
    radii = np.full(m, 0.3)
    if kind == "quiet":
        centres = rng.uniform(20.0, 40.0, size=(m, dim))
    elif kind == "near":
        # Along the diagonal path, offset 2.5-4 m sideways, drifting slowly.
        along = rng.uniform(1.0, 8.0, size=(m, 1)) * np.ones((1, dim))
        side = rng.normal(size=(m, dim))
        side -= (side @ np.ones(dim))[:, None] / dim  # ⟂ the diagonal
        side /= np.linalg.norm(side, axis=1)[:, None]
        centres = along + side * rng.uniform(2.5 + 0.3, 4.0, size=(m, 1))
        vel *= 0.02
    else:
        centres = rng.uniform(2.0, 7.0, size=(m, dim))
        radii = np.full(m, 0.05 if m > 100 else 0.3)
    obs = ObstacleSet(0.0, np.arange(m, dtype=np.int64), centres, vel, radii, np.zeros(m))
    d = np.sqrt(((obs.centres_m - 1.0) ** 2).sum(axis=1)) - obs.radii_m
    keep = d > 1.2  # clear start
    return ObstacleSet(
        0.0,
        obs.ids[keep],
        obs.centres_m[keep],
        obs.velocities_mps[keep],
        obs.radii_m[keep],
        obs.radius_rates_mps[keep],
    )


def run(dim: int, m: int, kind: str, ticks: int = 400) -> dict[str, Any]:
    rng = np.random.default_rng(1)
    task = ReachAvoidTask((1.0,) * dim, 1.0, (8.0,) * dim, 1.0, 16.0)
    obs = scene(dim, m, kind, rng)
    tube = SpatiotemporalTube(task, VEHICLE_TUBE)
    tube.sample(obs)
    frames = [obs.extrapolated(0.02 * k) for k in range(1, ticks + 1)]
    subs = 0
    max_subs = 0
    active = 0
    blocks = []
    for b in range(0, ticks, 20):
        t0 = time.process_time()
        for k in range(b + 1, b + 21):
            s = tube.step(0.02 * k, frames[k - 1])
            subs += s.certificate.substeps
            max_subs = max(max_subs, s.certificate.substeps)
            active += s.active_obstacles > 0
        blocks.append((time.process_time() - t0) / 20)
    return {
        "best": min(blocks) * 1e6,
        "mean": sum(blocks) / len(blocks) * 1e6,
        "subs": subs / ticks,
        "max_subs": max_subs,
        "active": active / ticks,
        "m": obs.count,
        "kernel": tube.kernel,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--dims", type=int, nargs="+", default=[2, 3], choices=(2, 3))
    ap.add_argument("--counts", type=int, nargs="+", default=[1, 10, 50, 100, 1000])
    ap.add_argument("--kinds", nargs="+", default=["quiet", "near", "busy"],
                    choices=("quiet", "near", "busy"))
    ap.add_argument("--ticks", type=int, default=400, help="a multiple of 20")
    ap.add_argument("--json", action="store_true", help="one JSON list of rows")
    args = ap.parse_args(argv)
    if args.ticks <= 0 or args.ticks % 20:
        ap.error(f"--ticks must be a positive multiple of 20, got {args.ticks}")
    rows = []
    for kind in args.kinds:
        for dim in args.dims:
            for m in args.counts:
                r = min((run(dim, m, kind, args.ticks) for _ in range(2)),
                        key=lambda r: r["best"])
                rows.append({"kind": kind, "dim": dim, **r})
                if not args.json:
                    print(
                        f"{kind:5s} {dim}D m={r['m']:5d}  best {r['best']:7.1f} us  "
                        f"mean {r['mean']:7.1f} us  substeps/tick {r['subs']:.2f} "
                        f"(max {r['max_subs']})  active ticks {r['active']:.0%}"
                    )
    if args.json:
        print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
