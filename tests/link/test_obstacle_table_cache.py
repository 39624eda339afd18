"""ObstacleTable.snapshot reuses its id-ordered columns between reports (docs/benchmark.md,
"Per-tick and per-datagram CPU"): after any sequence of reports, removals, OBSTACLE_DISTANCE
scans and expiries, a snapshot equals the one gathered afresh from the rows, bit for bit."""

from __future__ import annotations

import numpy as np

from stt_offboard.core.types import ObstacleSet
from stt_offboard.link.events import ObstacleBall, ObstacleReport
from stt_offboard.link.state import ObstacleTable


def _assert_same(a: ObstacleSet, b: ObstacleSet) -> None:
    assert a.t_s == b.t_s
    for name in ("ids", "centres_m", "velocities_mps", "radii_m", "radius_rates_mps"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape and x.flags.c_contiguous
        np.testing.assert_array_equal(x, y, err_msg=name)


def test_cached_snapshot_equals_a_fresh_gather() -> None:
    rng = np.random.default_rng(11)
    table = ObstacleTable(dim=3, capacity=4)  # small: the sequence also grows it
    now = 100.0
    snapshots = 0
    for step in range(400):
        now += 0.02
        if step % 5 == 0:  # a report: some balls new or moved, maybe a removal
            ids = rng.choice(300, size=int(rng.integers(1, 40)), replace=False)
            balls = tuple(ObstacleBall(int(i), tuple(rng.normal(0, 5, 3)),
                                       tuple(rng.normal(0, 0.5, 3)),
                                       float(rng.uniform(0.1, 0.5)),
                                       float(rng.uniform(-0.05, 0.05))) for i in ids)
            removed = tuple(int(i) for i in rng.choice(300, size=3)) if step % 3 == 0 else ()
            source = "OBSTACLE_DISTANCE" if step % 35 == 0 else "STT_OBSTACLE"
            table.apply(ObstacleReport(now - float(rng.uniform(0, 0.3)), source, 0, balls,
                                       removed))
        max_age = 0.5 if step % 50 else 0.1  # sometimes expire many at once
        got = table.snapshot(now, max_age)
        table._cols = None  # what the snapshot computes without its columns cache
        want = table.snapshot(now, max_age)
        _assert_same(got, want)
        snapshots += got.count > 0
        assert np.all(np.diff(got.ids) > 0)
    assert snapshots > 300


def test_snapshot_between_reports_extrapolates_from_the_receive_time() -> None:
    table = ObstacleTable(dim=3)
    table.apply(ObstacleReport(10.0, "STT_OBSTACLE", 0, (
        ObstacleBall(5, (1.0, 2.0, 3.0), (1.0, 0.0, -1.0), 0.5, -0.1),
        ObstacleBall(2, (0.0, 0.0, 0.0), (0.0, 2.0, 0.0), 0.2, 0.0))))
    first = table.snapshot(10.5, 1.0)
    later = table.snapshot(11.0, 1.5)
    np.testing.assert_array_equal(later.ids, [2, 5])
    np.testing.assert_allclose(later.centres_m, [[0.0, 2.0, 0.0], [2.0, 2.0, 2.0]])
    np.testing.assert_allclose(later.radii_m, [0.2, 0.4])
    np.testing.assert_allclose(first.centres_m, [[0.0, 1.0, 0.0], [1.5, 2.0, 2.5]])
    table.apply(ObstacleReport(11.0, "STT_OBSTACLE", 0, (), (5,)))  # removal invalidates
    np.testing.assert_array_equal(table.snapshot(11.0, 1.5).ids, [2])
    assert table.snapshot(12.5, 1.0).count == 0  # expired
