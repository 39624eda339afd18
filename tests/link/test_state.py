"""TelemetryTracker and ObstacleTable: latest values, staleness from passed-in time, expiry,
OBSTACLE_DISTANCE scans replacing each other, extrapolation into the ObstacleSet."""

from __future__ import annotations

import math

import numpy as np
import pytest
from link_fakes import Pair

from stt_offboard.link.events import LocalPosition, ObstacleBall, ObstacleReport
from stt_offboard.link.state import ObstacleTable, TelemetryTracker, is_stale


def test_staleness_boundary() -> None:
    assert is_stale(None, 10.0, 1.0)
    assert not is_stale(9.0, 10.0, 1.0)  # exactly max age: fresh
    assert is_stale(9.0, 10.000001, 1.0)


def test_non_finite_position_does_not_overwrite() -> None:
    t = TelemetryTracker()
    t.apply(LocalPosition(1.0, 10, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0)))
    t.apply(LocalPosition(2.0, 20, (math.nan, 2.0, 3.0), (0.0, 0.0, 0.0)))
    t.apply(LocalPosition(2.5, 25, (3e38, 2.0, 3.0), (0.0, 0.0, 0.0)))  # finite, not plausible
    t.apply(LocalPosition(2.6, 26, (1.0, 2.0, 3.0), (0.0, 600.0, 0.0)))
    assert t.rejected == 3
    assert t.state.pos_ned_m == (1.0, 2.0, 3.0) and t.state.position_t_s == 1.0
    assert t.state.position_fresh(1.5, 0.5) and not t.state.position_fresh(1.51, 0.5)


def test_session_state_heartbeat_freshness(pair: Pair) -> None:
    s = pair.session.state
    assert s.heartbeat_fresh(0.5, 1.0) and not s.heartbeat_fresh(1.5, 1.0)
    assert not s.attitude_fresh(0.0, 1.0)  # never received


def _ball(oid: int, x: float, vx: float = 0.0, r: float = 0.5, rr: float = 0.0) -> ObstacleBall:
    return ObstacleBall(oid, (x, 0.0, -1.0), (vx, 0.0, 0.0), r, rr)


def test_obstacle_table_snapshot_extrapolates_and_expires() -> None:
    table = ObstacleTable()
    table.apply(ObstacleReport(1.0, "STT_OBSTACLE", 0, (_ball(2, 0.0, vx=1.0, rr=-0.1),)))
    table.apply(ObstacleReport(1.5, "STT_OBSTACLE", 0, (_ball(1, 5.0),)))
    snap = table.snapshot(2.0, max_age_s=1.0)  # ball 2 is exactly 1.0 s old: still fresh
    assert snap.t_s == 2.0 and list(snap.ids) == [1, 2]
    np.testing.assert_allclose(snap.centres_m, [[5.0, 0.0, -1.0], [1.0, 0.0, -1.0]])
    np.testing.assert_allclose(snap.radii_m, [0.5, 0.4])
    snap = table.snapshot(2.2, max_age_s=1.0)  # ball 2 (t = 1.0) is now 1.2 s old
    assert list(snap.ids) == [1]
    table.apply(ObstacleReport(2.3, "STT_OBSTACLE", 0, (), removed_ids=(1,)))
    assert table.snapshot(2.3, 1.0).count == 0
    assert table.snapshot(2.3, 1.0).centres_m.shape == (0, 3)


def test_obstacle_distance_scan_replaces_previous_scan() -> None:
    table = ObstacleTable()
    table.apply(ObstacleReport(0.0, "STT_OBSTACLE", 0, (_ball(7, 1.0),)))
    table.apply(
        ObstacleReport(0.0, "OBSTACLE_DISTANCE", 0, (_ball(200_000, 2.0), _ball(200_005, 3.0)))
    )
    table.apply(ObstacleReport(0.1, "OBSTACLE_DISTANCE", 0, (_ball(200_001, 2.5),)))
    assert list(table.snapshot(0.1, 1.0).ids) == [7, 200_001]


def test_two_dimensional_snapshot() -> None:
    table = ObstacleTable(dim=2)
    table.apply(ObstacleReport(0.0, "STT_OBSTACLE", 0, (_ball(1, 3.0),)))
    snap = table.snapshot(0.0, 1.0)
    assert snap.centres_m.shape == (1, 2)
    assert snap.centres_m[0].tolist() == pytest.approx([3.0, 0.0])


def test_obstacle_table_ages_report_each_ball_before_expiry() -> None:
    from stt_offboard.link.events import ObstacleBall, ObstacleReport
    from stt_offboard.link.state import ObstacleTable

    table = ObstacleTable(dim=3)
    ball = ObstacleBall(7, (1.0, 2.0, -3.0), (0.0, 0.0, 0.0), 0.5, 0.0)
    table.apply(ObstacleReport(10.0, "STT_OBSTACLE", 0, (ball,)))
    assert table.ages_s(10.25) == [0.25]
    assert table.snapshot(10.6, 0.5).count == 0  # older than the limit: dropped
    assert table.ages_s(10.6) == []


class _ReferenceTable:
    """The dict-of-balls ObstacleTable the row-matrix one replaced (the semantics to keep)."""

    def __init__(self, dim: int) -> None:
        self.dim = dim
        self.entries: dict[int, tuple[ObstacleBall, float, str]] = {}

    def apply(self, r: ObstacleReport) -> None:
        if r.source == "OBSTACLE_DISTANCE":
            self.entries = {k: e for k, e in self.entries.items() if e[2] != r.source}
        for oid in r.removed_ids:
            self.entries.pop(oid, None)
        for b in r.balls:
            self.entries[b.obstacle_id] = (b, r.t_s, r.source)

    def snapshot(self, now: float, max_age: float) -> dict[int, tuple[list[float], float]]:
        self.entries = {k: e for k, e in self.entries.items() if not is_stale(e[1], now, max_age)}
        d = self.dim
        return {
            k: (
                [c + (now - t) * v for c, v in zip(b.centre_ned_m[:d], b.velocity_ned_mps[:d],
                                                   strict=True)],
                max(b.radius_m + (now - t) * b.radius_rate_mps, 0.0),
            )
            for k, (b, t, _s) in self.entries.items()
        }


@pytest.mark.parametrize("dim", [2, 3])
def test_obstacle_table_matches_reference_on_random_operations(dim: int) -> None:
    """Adds, updates, removals, scans and expiry in random order (seeded), growth past the
    initial capacity included: same ids, centres, radii and ages as the reference."""
    rng = np.random.default_rng(7 + dim)
    table, ref = ObstacleTable(dim=dim, capacity=2), _ReferenceTable(dim)
    t = 0.0
    for _ in range(400):
        t += float(rng.uniform(0.0, 0.05))
        kind = rng.integers(0, 10)
        if kind < 6:
            balls = tuple(
                ObstacleBall(int(rng.integers(0, 60)), tuple(rng.normal(size=3)),
                             tuple(rng.normal(size=3)), float(rng.uniform(0.1, 1.0)),
                             float(rng.normal() * 0.1))
                for _ in range(int(rng.integers(0, 8))))
            removed = tuple(int(i) for i in rng.integers(0, 60, size=int(rng.integers(0, 3))))
            rep = ObstacleReport(t, "STT_OBSTACLE", 0, balls, removed)
        elif kind < 8:
            balls = tuple(ObstacleBall(200_000 + int(i), (float(i), 0.0, -1.0), (0.0, 0.0, 0.0),
                                       0.3) for i in rng.integers(0, 20, size=3))
            rep = ObstacleReport(t, "OBSTACLE_DISTANCE", 0, balls)
        else:
            snap = table.snapshot(t, 0.4)
            want = ref.snapshot(t, 0.4)
            assert snap.ids.tolist() == sorted(want)
            assert snap.centres_m.shape == (len(want), dim)
            for j, oid in enumerate(snap.ids.tolist()):
                np.testing.assert_allclose(snap.centres_m[j], want[oid][0], atol=1e-12)
                assert snap.radii_m[j] == pytest.approx(want[oid][1], abs=1e-12)
            assert sorted(table.ages_s(t)) == pytest.approx(
                sorted(t - e[1] for e in ref.entries.values()))
            assert len(table) == len(ref.entries)
            continue
        table.apply(rep)
        ref.apply(rep)
    assert len(table) == len(ref.entries)


def test_obstacle_table_oldest_age_and_snapshot_is_a_copy() -> None:
    table = ObstacleTable()
    assert table.oldest_age_s(1.0) is None
    table.apply(ObstacleReport(1.0, "STT_OBSTACLE", 0, (_ball(1, 0.0),)))
    table.apply(ObstacleReport(1.5, "STT_OBSTACLE", 0, (_ball(2, 1.0),)))
    assert table.oldest_age_s(2.0) == pytest.approx(1.0)
    snap = table.snapshot(2.0, 5.0)
    table.apply(ObstacleReport(2.1, "STT_OBSTACLE", 0, (_ball(1, 9.0),)))  # in place
    assert snap.centres_m[0, 0] == 0.0  # the earlier snapshot is not aliased to the rows
