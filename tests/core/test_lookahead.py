"""Look-ahead side selection (core/lookahead.py, docs/tube.md T14).

The side of each tangential term v_j is free in the paper's theory (its proofs use only
v_j ⟂ m_j); the look-ahead chooses it by flying the tube ahead per side label. Tested: the
side label really moves the tube to that side, a rollout predicts without touching the tube,
the selector picks the open side of a blocked scene and stays put in free space. (The
plain-Python kernels fly the selector as the compiled ones do, bit for bit:
test_tube_python.py.)
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from stt_offboard.core.lookahead import LookaheadParams, SideSelector, validate_lookahead
from stt_offboard.core.profiles import VEHICLE_TUBE
from stt_offboard.core.tube import (
    PAPER_PARAMS_2D,
    SpatiotemporalTube,
    side_direction,
)
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask
from stt_offboard.sim.scenarios import random_scenario

DT = 0.02
TASK = ReachAvoidTask(start_m=(1.0, 1.0), start_radius_m=1.0, target_m=(8.0, 1.0),
                      target_radius_m=1.0, t_c_s=12.0)
PARAMS = replace(VEHICLE_TUBE, centre_accel_max_mps2=None)


def _obstacles(t_s: float, centres: list[tuple[float, ...]], radius: float = 0.4,
               velocities: list[tuple[float, ...]] | None = None) -> ObstacleSet:
    c = np.array(centres, dtype=np.float64)
    v = np.zeros_like(c) if velocities is None else np.array(velocities, dtype=np.float64)
    return ObstacleSet(t_s=t_s, ids=np.arange(c.shape[0], dtype=np.int64), centres_m=c,
                       velocities_mps=v, radii_m=np.full(c.shape[0], radius),
                       radius_rates_mps=np.zeros(c.shape[0]))


@pytest.mark.parametrize("dim", [2, 3])
def test_side_directions_are_unit_orthogonal_to_the_goal_and_distinct(dim: int) -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        g = rng.normal(size=dim)
        g /= np.linalg.norm(g)
        labels = range(1, 3 if dim == 2 else 5)
        dirs = np.array([side_direction(g, k) for k in labels])
        assert np.allclose(np.linalg.norm(dirs, axis=1), 1.0)
        assert np.allclose(dirs @ g, 0.0, atol=1e-12)
        assert np.allclose(dirs[0], -dirs[1])
        if dim == 3:
            assert np.allclose(dirs[2], -dirs[3])
            assert abs(float(dirs[0] @ dirs[2])) < 1e-12


def _fly_past_one_obstacle(label: int) -> float:
    """A static obstacle straight on the way to η; the most lateral y the centre reaches."""
    tube = SpatiotemporalTube(TASK, PARAMS)
    tube.set_side(label, 1.0)
    t, ys = 0.0, []
    for _ in range(400):
        t += DT
        tube.step(t, _obstacles(t, [(4.5, 1.0)]))
        ys.append(tube.centre_m[1] - 1.0)
    return max(ys, key=abs)


def test_the_side_label_chooses_the_side_the_tube_passes_on() -> None:
    left, right = _fly_past_one_obstacle(1), _fly_past_one_obstacle(2)
    # label 1 = +R90 ĝ = +y for a goal along +x; label 2 the other side
    assert left > 0.3
    assert right < -0.3


def test_rollout_predicts_without_changing_the_tube() -> None:
    tube = SpatiotemporalTube(TASK, PARAMS)
    t = 0.0
    for _ in range(60):
        t += DT
        tube.step(t, _obstacles(t, [(4.0, 1.2)]))
    before = tube._export_state()
    scores = [tube.rollout(_obstacles(t, [(4.0, 1.2)]), k, 1.0, 10, 0.1)
              for k in tube.side_labels()]
    after = tube._export_state()
    for key in ("sigma", "cvel", "velocity", "mem_ids", "mem_v"):
        assert np.array_equal(before[key], after[key]), key
    assert tube.side_label == 0
    assert all(np.isfinite(r) and 0.0 < r <= PARAMS.rho_max_m and d > 0 for r, d in scores)


def test_a_rollout_into_an_unescapable_obstacle_scores_minus_infinity() -> None:
    tube = SpatiotemporalTube(TASK, PARAMS)
    t = DT
    tube.step(t, _obstacles(t, [(6.0, 1.0)], radius=0.3))
    # a big obstacle at 6 m/s head-on: a centre limited to 2 m/s cannot get out of its way
    rmin, _ = tube.rollout(_obstacles(t, [(4.0, 1.0)], radius=1.5, velocities=[(-6.0, 0.0)]),
                           0, 1.0, 10, 0.1)
    assert rmin == -np.inf


def test_the_selector_switches_to_the_best_label_only_by_more_than_the_margin() -> None:
    """In a dense random scene: at every decision the label in force afterwards is the
    old one unless the best-scoring label beats it by more than switch_margin_m."""
    sc = random_scenario(46, 2, 40)
    params = LookaheadParams()
    sel = SideSelector(params)
    tube = SpatiotemporalTube(sc.task, sc.tube_params)
    switches, decisions = 0, 0
    for k in range(1, 800):
        t = k * DT
        ob = sc.obstacles.at(t)
        old, n_before = sel.label, sel.decisions
        sel.before_step(tube, ob)
        if sel.decisions > n_before:
            decisions += 1
            sc_ = sel.last_scores
            best = max(sc_, key=lambda j: sc_[j])
            if sc_[best] > sc_[old] + params.switch_margin_m:
                assert sel.label == best
                switches += sel.label != old
            else:
                assert sel.label == old
        assert tube.side_label == sel.label
        tube.step(t, ob)
    assert decisions > 20
    assert switches >= 1  # the scene makes it choose


def test_the_selector_does_not_decide_in_free_space() -> None:
    sel = SideSelector(LookaheadParams())
    tube = SpatiotemporalTube(TASK, PARAMS)
    t = 0.0
    far = [(8.0, 7.0)]
    for _ in range(100):
        t += DT
        ob = _obstacles(t, far)
        sel.before_step(tube, ob)
        tube.step(t, ob)
    assert sel.decisions == 1  # only the first tick (no radius yet)
    assert sel.label == 0 and tube.side_label == 0


@pytest.mark.parametrize(
    ("change", "match"),
    [({"period_ticks": 0}, "period_ticks"), ({"horizon_steps": 1.5}, "horizon_steps"),
     ({"step_s": 0.5}, "step_s"), ({"bias": -1.0}, "bias"),
     ({"progress_weight": float("nan")}, "progress_weight")],
)
def test_bad_lookahead_parameters_name_the_field(change: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        validate_lookahead(replace(LookaheadParams(), **change))


def test_bad_side_labels_are_refused() -> None:
    tube = SpatiotemporalTube(TASK, PARAMS)
    with pytest.raises(ValueError, match="side label"):
        tube.set_side(3, 1.0)  # 2D has 0-2
    with pytest.raises(ValueError, match="side bias"):
        tube.set_side(1, -0.5)
    with pytest.raises(ValueError, match="side label"):
        tube.rollouts(_obstacles(0.0, [(4.0, 1.0)]), (0, 5), 1.0, 5, 0.2)


def test_a_rollout_reports_bad_obstacles_like_the_step() -> None:
    task = replace(TASK, workspace=random_scenario(0, 2, 1).task.workspace)
    tube = SpatiotemporalTube(task, PARAMS)
    tube.step(DT, _obstacles(DT, [(4.0, 1.0)]))
    bad = _obstacles(DT, [(4.0, float("nan"))])
    with pytest.raises(ValueError) as from_step:
        SpatiotemporalTube(task, PARAMS).step(DT, bad)
    with pytest.raises(ValueError) as from_rollout:
        tube.rollouts(bad, tube.side_labels(), 1.0, 5, 0.2)
    # the same located error (the message also lists the faces' virtual rows, which sit
    # where each tube's centre is)
    head = "obstacles.centres_m contains non-finite values"
    assert str(from_step.value).startswith(head)
    assert str(from_rollout.value).startswith(head)
    negative = replace(_obstacles(DT, [(4.0, 1.0)]), ids=np.array([-3], dtype=np.int64))
    with pytest.raises(ValueError, match="id"):
        tube.rollouts(negative, (0,), 1.0, 5, 0.2)


def _reachable(tube: SpatiotemporalTube, ob: ObstacleSet, horizon_s: float) -> ObstacleSet:
    """The rows rollouts' docstring says a prediction must see (vehicle mode): d̂_j now ≤
    d_act + (v_max + ‖ȯ_j‖ + max(ρ̇_j, 0))·(horizon + report age)."""
    p = tube.params
    span = horizon_s + abs(tube.t_s - ob.t_s)
    dhat = np.linalg.norm(ob.centres_m - tube.centre_m, axis=1) - ob.radii_m - p.vehicle_radius_m
    speed = np.linalg.norm(ob.velocities_mps, axis=1)
    reach = p.activation_distance_m + (p.centre_speed_max_mps + speed
                                       + np.maximum(ob.radius_rates_mps, 0.0)) * span
    idx = np.flatnonzero(dhat <= reach)
    return ObstacleSet(t_s=ob.t_s, ids=ob.ids[idx], centres_m=ob.centres_m[idx],
                       velocities_mps=ob.velocities_mps[idx], radii_m=ob.radii_m[idx],
                       radius_rates_mps=ob.radius_rates_mps[idx])


def test_leaving_out_unreachable_obstacles_does_not_change_the_prediction() -> None:
    """The filter runs inside tube_rollouts: the full report gives bit for bit the
    prediction of the rows the documented rule keeps (so the kernel leaves out no row that
    could come within reach), and those rows are a real subset."""
    sc = random_scenario(5, 2, 200)  # dense: many obstacles far from the centre too
    tube = SpatiotemporalTube(sc.task, sc.tube_params)
    for k in range(1, 200):
        tube.step(k * DT, sc.obstacles.at(k * DT))
    ob = sc.obstacles.at(199 * DT)
    assert sc.tube_params.mode == "vehicle"
    kept = _reachable(tube, ob, 1.0)
    assert 0 < kept.ids.shape[0] < ob.ids.shape[0]
    filtered = tube.rollouts(ob, tube.side_labels(), 2.0, 5, 0.2)
    assert filtered == tube.rollouts(kept, tube.side_labels(), 2.0, 5, 0.2)


def _decide(scores: dict[int, float], current: int, margin: float) -> int:
    """SideSelector's rule: the best label (ties: the lowest), only past the margin."""
    best = max(sorted(scores), key=lambda k: scores[k])
    return best if scores[best] > scores[current] + margin else current


@pytest.mark.parametrize("dim", [2, 3])
def test_pruned_rollouts_decide_exactly_as_the_full_ones(dim: int) -> None:
    """Branch and bound (rollouts(prune=...)): the incumbent is flown in full, a pruned label
    really could not win, every other label is predicted exactly as without pruning, and the
    selector's decision is the same at every decision of a dense run."""
    p = LookaheadParams(horizon_steps=20)
    w, margin = p.progress_weight, p.switch_margin_m
    sc = random_scenario(46, dim, 30 if dim == 2 else 150)
    tube = SpatiotemporalTube(sc.task, sc.tube_params)
    current, pruned_labels, checked = 0, 0, 0
    for k in range(1, 400):
        t = k * DT
        ob = sc.obstacles.at(t)
        if k % 10 == 0:
            order = (current, *(x for x in tube.side_labels() if x != current))
            full = tube.rollouts(ob, order, p.bias, p.horizon_steps, p.step_s)
            cut = tube.rollouts(ob, order, p.bias, p.horizon_steps, p.step_s,
                                prune=(w, margin))
            assert cut[0] == full[0]
            s_full = [r - w * d for r, d in full]
            s_cut = [r - w * d for r, d in cut]
            for q in range(1, len(order)):
                if cut[q] == full[q]:
                    continue
                assert cut[q][0] == -np.inf  # pruned: its full score could not win
                bound = max(s_cut[0] + margin, *s_cut[:q])
                assert s_full[q] < bound
                pruned_labels += 1
            decided = _decide(dict(zip(order, s_full, strict=True)), current, margin)
            assert _decide(dict(zip(order, s_cut, strict=True)), current, margin) == decided
            current = decided
            tube.set_side(current, p.bias)
            checked += 1
        tube.step(t, ob)
    assert checked == 39
    assert pruned_labels > 0  # the pruning did happen in this dense scene


def test_pruning_needs_vehicle_mode_and_non_negative_weights() -> None:
    paper = SpatiotemporalTube(TASK, PAPER_PARAMS_2D)
    paper.step(DT, _obstacles(DT, [(4.0, 1.0)]))
    with pytest.raises(ValueError, match="prune"):
        paper.rollouts(_obstacles(DT, [(4.0, 1.0)]), (0, 1), 1.0, 5, 0.2, prune=(0.5, 0.0))
    tube = SpatiotemporalTube(TASK, PARAMS)
    tube.step(DT, _obstacles(DT, [(4.0, 1.0)]))
    for bad in [(-0.5, 0.0), (0.5, -0.1), (float("nan"), 0.0)]:
        with pytest.raises(ValueError, match="prune"):
            tube.rollouts(_obstacles(DT, [(4.0, 1.0)]), (0, 1), 1.0, 5, 0.2, prune=bad)


@pytest.mark.parametrize("params", [PAPER_PARAMS_2D, replace(PARAMS, tangent_relative_weight=0.0)])
def test_the_selector_predicts_nothing_without_a_relative_side_choice(params: object) -> None:
    sel = SideSelector(LookaheadParams())
    tube = SpatiotemporalTube(TASK, params)  # type: ignore[arg-type]
    t = 0.0
    for _ in range(100):
        t += DT
        ob = _obstacles(t, [(2.5, 1.2)])
        assert sel.before_step(tube, ob) == 0
        tube.step(t, ob)
    assert sel.decisions == 0 and tube.side_label == 0
