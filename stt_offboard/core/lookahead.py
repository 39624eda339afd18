"""Look-ahead side selection for the tube (vehicle mode; deviation T14, docs/tube.md).

The tube of paper §3 is reactive: each obstacle's tangential term v_j (eq. (6)) steers the
centre round it on the side the goal (and, T12, the relative velocity) prefers *now*. In a
crowd that choice can be wrong a second later: an obstacle that chases the centre into a
corner of the workspace, two obstacles closing from both sides, a head-on pass that makes
the centre reverse. The paper's guarantees do not depend on the side: its proofs use only
v_j ⟂ m_j, so any unit tangent keeps them. This module chooses the side by prediction:

every ``period_ticks`` ticks (while the tube is narrower than ``trigger_radius_fraction``·ρ_max,
i.e. by default whenever anything bounds its radius, or a side is already chosen) the tube is
flown ahead ``horizon_steps`` steps of ``step_s`` once per side label L (0 = the plain reactive
choice, then left/right of the way to the goal in 2D, four sides in 3D;
``SpatiotemporalTube.side_direction``) against the obstacles as reported, at constant velocity
(``SpatiotemporalTube.rollout``: no future knowledge). Each label scores min_k ρ_k −
``progress_weight`` · ‖σ_H − η‖ (−∞ if a predicted step's certificate fails). The best label
replaces the current one only if it scores more than ``switch_margin_m`` higher (hysteresis: no
side flipping on noise). The chosen label adds λ·e_L (λ = ``bias``) to every tangent preference
of the real tube (``set_side``).

Detours (deviation T16, ``detour_distance_m`` > 0; off by default): when the best label's
predicted min ρ is below ``detour_trigger_m`` (every side is tight) the tube is also flown
toward points ``detour_distance_m`` from its centre (``SpatiotemporalTube.detour_points``),
scored the same way (progress measured to η); a detour that beats the best label by the
margin becomes the goal of the centre dynamics (``set_goal``) until a label toward η or a
fresh detour beats it, or t reaches t_c (then η again).

Wall twins (deviation T17, ``wall_images``; off by default): the rollouts also fly against
each obstacle's mirror image in a workspace face it meets within the horizon
(``core/wall_images.py``: the obstacle after a specular bounce), built only on the ticks that
predict. Only where X's faces are walls obstacles reflect off (the simulator's arena).

Pure: no clock, no I/O; the caller passes ticks and obstacles. A decision is one call of
``SpatiotemporalTube.rollouts`` (one compiled call for all labels): the label in force is
flown in full, the others under an exact branch and bound (a label stops once its score can
no longer beat the incumbent by the margin nor the best so far: the decision is the same as
with every label flown in full, tested), and obstacles that cannot reach the activation
distance within the horizon are left out. Cost: ~95 µs for the three 2D labels, 5 steps
each, 40 obstacles; ~220 µs with 20 steps and ~25 obstacles (the simulator's 2D preset,
``sim.scenarios.LOOKAHEAD_DEFAULTS``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stt_offboard.core.tube import SpatiotemporalTube
from stt_offboard.core.types import FloatArray, ObstacleSet
from stt_offboard.core.wall_images import warm_up as _warm_wall_images
from stt_offboard.core.wall_images import with_wall_images

__all__ = ["LookaheadParams", "SideSelector", "validate_lookahead"]


@dataclass(frozen=True, slots=True)
class LookaheadParams:
    """Tuning of the side selection (values: docs/tube.md T14; tuned on the benchmark's
    tuning seeds 1000-1199, not on its evaluation seeds)."""

    period_ticks: int = 5  # a decision every this many ticks (10 Hz at 50 Hz)
    horizon_steps: int = 5  # predicted steps per label
    step_s: float = 0.2  # their length: horizon 1 s (2D simulator preset: 20 steps, 4 s)
    bias: float = 2.0  # λ: weight of e_L in the tangent preference (ĝ has weight 1)
    progress_weight: float = 0.5  # score: min ρ − this · final ‖σ − η‖ (m per m)
    switch_margin_m: float = 0.02  # a new label must score this much higher
    trigger_radius_fraction: float = 1.0  # decide only while ρ < this · ρ_max (or L ≠ 0)
    # Detours (T16): when the best side label's predicted min ρ is below detour_trigger_m
    # (or a detour is in force), also predict the tube pulled toward points this far from
    # the centre (SpatiotemporalTube.detour_points); 0 = off (the side labels alone)
    detour_distance_m: float = 0.0
    detour_trigger_m: float = 0.3
    # Wall reflections (T17, core/wall_images.py): predict obstacles heading for a face of the
    # task's workspace as bouncing off it (a mirrored twin). Only where the faces are physical
    # walls obstacles reflect off (the simulator's arena); a geofence: keep False
    wall_images: bool = False


def validate_lookahead(params: LookaheadParams) -> None:
    """ValueError naming the field and value of anything out of range."""
    ints = {"period_ticks": params.period_ticks, "horizon_steps": params.horizon_steps}
    for name, value in ints.items():
        if not isinstance(value, int) or value < 1:
            raise ValueError(f"LookaheadParams.{name} must be an integer >= 1, got {value!r}")
    floats = {
        "step_s": params.step_s, "bias": params.bias,
        "progress_weight": params.progress_weight, "switch_margin_m": params.switch_margin_m,
        "trigger_radius_fraction": params.trigger_radius_fraction,
        "detour_distance_m": params.detour_distance_m,
        "detour_trigger_m": params.detour_trigger_m,
    }
    for name, x in floats.items():
        if not (isinstance(x, int | float) and math.isfinite(x) and x >= 0.0):
            raise ValueError(f"LookaheadParams.{name} must be finite and >= 0, got {x!r}")
    if not isinstance(params.wall_images, bool):
        raise ValueError(f"LookaheadParams.wall_images must be a bool, got {params.wall_images!r}")
    if params.step_s <= 0.0 or params.step_s > 0.2:
        # the workspace faces' discrete-time construction covers steps up to ~0.2 s
        raise ValueError(f"LookaheadParams.step_s must be in (0, 0.2] s, got {params.step_s!r}")


class SideSelector:
    """Chooses the tube's side label by look-ahead; call ``before_step`` once per tick,
    before ``tube.step``."""

    __slots__ = ("_detour", "_label", "_params", "_tick", "decisions", "detours",
                 "last_scores")

    def __init__(self, params: LookaheadParams) -> None:
        validate_lookahead(params)
        if params.wall_images:
            _warm_wall_images()  # compiled (or loaded from the disk cache) here, not mid-flight
        self._params = params
        self._label = 0
        self._detour: FloatArray | None = None
        self._tick = 0
        self.decisions = 0  # how many times the labels were scored
        self.detours = 0  # how many times a detour was chosen
        self.last_scores: dict[int, float] = {}

    @property
    def label(self) -> int:
        return self._label

    @property
    def detour_m(self) -> FloatArray | None:
        """The detour goal in force (T16), or None (the tube pulls toward η)."""
        return None if self._detour is None else self._detour.copy()

    def before_step(self, tube: SpatiotemporalTube, obstacles: ObstacleSet) -> int:
        """Decide (on decision ticks, from the tube's last radius) and set the tube's side;
        returns the label in force."""
        p = self._params
        tp = tube.params
        if tp.mode != "vehicle" or tp.tangent_relative_weight <= 0.0:
            return 0  # no relative side choice: a label would change nothing, predict nothing
        due = self._tick % p.period_ticks == 0
        self._tick += 1
        last = tube.last_radius_m
        narrow = last is None or last < p.trigger_radius_fraction * tp.rho_max_m
        detours_on = p.detour_distance_m > 0.0 and tube.t_s < tube.task.t_c_s
        if self._detour is not None and not detours_on:
            self._set_detour(tube, None)  # at t_c the tube converges to η again
        if due and self._detour is not None:
            self._decide_in_detour(tube, self._predicted(tube, obstacles))
        elif due and (narrow or self._label != 0):
            obstacles = self._predicted(tube, obstacles)  # only on ticks that predict
            labels = tube.side_labels()
            # the label in force first: later labels are pruned against it (branch and
            # bound, exact: tube.rollouts); scores in label order for the tie rule below
            order = (self._label, *(k for k in labels if k != self._label))
            predicted = dict(zip(order, tube.rollouts(
                obstacles, order, p.bias, p.horizon_steps, p.step_s,
                prune=(p.progress_weight, p.switch_margin_m)), strict=True))
            scores = {label: self._score(predicted[label]) for label in labels}
            best = max(scores, key=lambda k: scores[k])  # ties: the lowest label
            if scores[best] > scores[self._label] + p.switch_margin_m:
                self._label = best
            self.decisions += 1
            self.last_scores = scores
            if detours_on and predicted[best][0] < p.detour_trigger_m:
                # every side is tight: try the detours against the best side (flown again,
                # first, so that the branch and bound prunes against it); a detour must beat
                # it by the switch margin
                points = tube.detour_points(p.detour_distance_m)
                goals = np.vstack([tube.task.target_m, points])
                out = tube.rollouts(obstacles, (best,) + (0,) * points.shape[0], p.bias,
                                    p.horizon_steps, p.step_s,
                                    prune=(p.progress_weight, p.switch_margin_m), goals=goals)
                dscores = [self._score(x) for x in out]
                k = max(range(1, len(dscores)), key=lambda q: dscores[q])
                if dscores[k] > dscores[0] + p.switch_margin_m:
                    self._label = 0
                    self._set_detour(tube, points[k - 1])
        if tube.side_label != self._label:
            tube.set_side(self._label, p.bias)
        return self._label

    def _decide_in_detour(self, tube: SpatiotemporalTube, obstacles: ObstacleSet) -> None:
        """A detour is in force (label 0): predict it first (the incumbent), then every side
        label toward η, then fresh detours from the current centre; the best replaces it if
        it scores more than the switch margin higher."""
        p = self._params
        assert self._detour is not None
        labels = tube.side_labels()
        points = tube.detour_points(p.detour_distance_m)
        eta = np.asarray(tube.task.target_m, dtype=np.float64)
        goals = np.vstack([self._detour[None, :], np.tile(eta, (len(labels), 1)), points])
        cand_labels = (0, *labels) + (0,) * points.shape[0]
        out = tube.rollouts(obstacles, cand_labels, p.bias, p.horizon_steps, p.step_s,
                            prune=(p.progress_weight, p.switch_margin_m), goals=goals)
        scores = [self._score(x) for x in out]
        self.decisions += 1
        self.last_scores = {label: scores[1 + i] for i, label in enumerate(labels)}
        best = max(range(len(scores)), key=lambda q: scores[q])  # ties: the earliest
        if scores[best] > scores[0] + p.switch_margin_m:
            self._label = cand_labels[best]
            if 1 <= best <= len(labels):
                self._set_detour(tube, None)
            else:
                self._set_detour(tube, goals[best])

    def _predicted(self, tube: SpatiotemporalTube, obstacles: ObstacleSet) -> ObstacleSet:
        """The obstacles the rollouts fly against: as reported, plus their wall twins (T17)
        when ``wall_images`` is set and the task has a workspace."""
        p = self._params
        ws = tube.task.workspace
        if not p.wall_images or ws is None:
            return obstacles
        return with_wall_images(obstacles, ws, p.horizon_steps * p.step_s)

    def _score(self, predicted: tuple[float, float]) -> float:
        """A prediction's score: min ρ − progress_weight · ‖σ_H − η‖."""
        return predicted[0] - self._params.progress_weight * predicted[1]

    def _set_detour(self, tube: SpatiotemporalTube, point: FloatArray | None) -> None:
        self._detour = None if point is None else np.array(point, dtype=np.float64)
        if point is not None:
            self.detours += 1
        tube.set_goal(self._detour)
