#!/usr/bin/env python3
"""Record the tube's golden tick-by-tick regressions (tests/core/golden/, checked by
tests/core/test_golden.py).

Why: until issue 20 the compiled tube kernel was checked tick by tick against a numpy twin in
core/tube.py. The twin is gone; the independent oracle tests/core/_tube_reference.py predates
the stiffness cap (T15), the workspace walls (T13), the look-ahead (T14) and its detours (T16),
and does not fly the closed loop. These recordings pin what the verified tree did there.

What it records: a small fixed set of scenes (SCENES, 50 Hz, <= 300 ticks each but the
detour scene's 650), per tick the tube's sample (σ, σ̇, ρ, ρ̇, phase, active rows), every
TubeCertificate field, the side label and goal in force, the look-ahead's scores on the ticks
it decided, and for the three closed loops (the paper's case studies through
sim.runner.simulate, cut to their first 300 ticks: the crossing at t ≈ 3 s and the head-on
meeting at t ≈ 5 s are in them, t_c and the target approach are not) the flight stack's
command, the funnel's output, the tracked ball, the guard and the vehicle's true state. One
``<scene>.npz`` of float64 arrays (booleans as 0/1) per scene and a ``<scene>.json`` sidecar:
the scene, its parameters (repr), the git commit and tree it was recorded from, versions.

From which tree: /work/wt_base, the worktree at e014144 where the numpy twin and the numba
kernel were proven equal (its default kernel, numba):

    cd /work/wt_base && PYTHONPATH=/work/wt_base /work/venv/bin/python \\
        /work/main/tools/record_golden.py --out /work/main/tests/core/golden

(it prints the stt_offboard it imported and refuses a tree other than the one --tree names).
The scene builders here use only API that both that tree and today's have, and the test flies
the same builders (``fly``) with today's code.

Re-recording after an INTENDED behaviour change: first show the change is intended (the test
names scene, tick, field and values of the first differences), then record from the tree that
has the change, e.g. ``cd /work/main && /work/venv/bin/python tools/record_golden.py --tree
/work/main`` and commit the new files with the change; the sidecars then name that commit
(with ``dirty: true`` if stt_offboard/ had uncommitted edits). ``--scenes a b`` records a
subset. About 10 s of CPU after the kernels are compiled.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

import stt_offboard
from stt_offboard.core.lookahead import LookaheadParams, SideSelector
from stt_offboard.core.profiles import VEHICLE_TUBE
from stt_offboard.core.tube import SpatiotemporalTube
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask, TubeSample, Workspace
from stt_offboard.sim.runner import simulate
from stt_offboard.sim.scenarios import (
    LOOKAHEAD_DEFAULTS,
    TUBE_DEFAULTS,
    TUBE_ROBOT,
    paper_case_2d,
    paper_case_3d,
    random_scenario,
)
from stt_offboard.sim.stt_method import SttMethod, stt_for

DT_S = 0.02
TICKS = 300
GOLDEN_DIR = Path(__file__).resolve().parents[1] / "tests" / "core" / "golden"
CERT_FIELDS = ("tube_clear", "radius_positive", "centre_margin_ok", "clearance_m",
               "centre_margin_m", "substeps", "substep_budget_exhausted", "speed_limited",
               "fallback_step", "accel_limited", "accel_limit_overridden", "in_workspace",
               "workspace_clearance_m")
Rows = dict[str, list[Any]]


def _add(rows: Rows, key: str, value: Any) -> None:
    rows.setdefault(key, []).append(value)


def _sample(rows: Rows, s: TubeSample, prefix: str = "") -> None:
    _add(rows, prefix + "t_s", s.t_s)
    _add(rows, prefix + "centre_m", s.centre_m.copy())
    _add(rows, prefix + "centre_velocity_mps", s.centre_velocity_mps.copy())
    _add(rows, prefix + "radius_m", s.radius_m)
    _add(rows, prefix + "radius_rate_mps", s.radius_rate_mps)
    _add(rows, prefix + "stay_phase", float(s.phase == "stay"))
    _add(rows, prefix + "active_obstacles", float(s.active_obstacles))
    for f in CERT_FIELDS:
        _add(rows, prefix + "cert_" + f, float(getattr(s.certificate, f)))


def _selector(rows: Rows, tube: SpatiotemporalTube, sel: SideSelector | None,
              decisions_before: int) -> None:
    _add(rows, "side_label", float(tube.side_label))
    _add(rows, "goal_m", tube.goal_m.copy())
    if sel is None:
        return
    scores = np.full(1 + 2 * (tube.task.dim - 1), math.nan)  # labels 0..2 (2D), 0..4 (3D)
    if sel.decisions > decisions_before:
        for label, score in sel.last_scores.items():
            scores[label] = score
    _add(rows, "lookahead_scores", scores)
    _add(rows, "detour_active", float(sel.detour_m is not None))


def _arrays(rows: Rows) -> dict[str, np.ndarray]:
    return {k: np.asarray(v, dtype=np.float64) for k, v in rows.items()}


@dataclass(frozen=True)
class OpenLoop:
    """The tube alone (optionally with a SideSelector) stepped on scripted obstacle reports."""

    task: ReachAvoidTask
    params: Any  # TubeParams
    reports: Callable[[float], ObstacleSet]
    lookahead: LookaheadParams | None = None
    ticks: int = TICKS

    def fly(self) -> dict[str, np.ndarray]:
        tube = SpatiotemporalTube(self.task, self.params)
        sel = None if self.lookahead is None else SideSelector(self.lookahead)
        rows: Rows = {}
        for k in range(1, self.ticks + 1):
            t = k * DT_S
            ob = self.reports(t)
            before = 0 if sel is None else sel.decisions
            if sel is not None:
                sel.before_step(tube, ob)
            _sample(rows, tube.step(t, ob))
            _selector(rows, tube, sel, before)
        return _arrays(rows)

    def describe(self) -> dict[str, str]:
        return {"task": repr(self.task), "tube": repr(self.params),
                "lookahead": repr(self.lookahead)}


class _Recorder:
    """The simulator's Method protocol around an SttMethod: records each tick's StackTick."""

    def __init__(self, method: SttMethod) -> None:
        self.method, self.name = method, method.name
        self.rows: Rows = {}

    def reset(self, task: ReachAvoidTask, position_m: np.ndarray, velocity_mps: np.ndarray
              ) -> None:
        self.method.reset(task, position_m, velocity_mps)

    def step(self, t_s: float, position_m: np.ndarray, velocity_mps: np.ndarray,
             obstacles: ObstacleSet) -> np.ndarray:
        before = 0 if self.method.selector is None else self.method.selector.decisions
        u = self.method.step(t_s, position_m, velocity_mps, obstacles)
        tick, r = self.method.last_tick, self.rows
        tube = None if self.method.stack is None else self.method.stack.tube
        assert tick is not None and tube is not None
        _sample(r, tick.sample)
        _selector(r, tube, self.method.selector, before)
        _add(r, "command", np.array(tick.command, dtype=np.float64))
        f = tick.funnel
        _add(r, "funnel_command", np.array(f.command, dtype=np.float64))
        for name in ("e1", "e2_max", "outside_tube", "velocity_funnel_violated",
                     "reference_saturated", "command_saturated"):
            _add(r, "funnel_" + name, float(getattr(f, name)))
        _add(r, "tracked_centre_m", tick.tracked.centre_m.copy())
        _add(r, "tracked_radius_m", tick.tracked.radius_m)
        _add(r, "reference_mps", np.array(tick.reference_mps, dtype=np.float64))
        _add(r, "guard_active", float(tick.guard_active))
        _add(r, "guard_min_gap_m", tick.guard_min_gap_m)
        _add(r, "target_shift_m", tick.target_shift_m)
        _add(r, "tube_exit_m", tick.tube_exit_m)
        return u


@dataclass(frozen=True)
class ClosedLoop:
    """A simulator scenario flown by the flight stack (stt_for) under its own conditions."""

    scenario: Callable[[], Any]  # () -> Scenario
    ticks: int = TICKS

    def fly(self) -> dict[str, np.ndarray]:
        sc = self.scenario()
        rec = _Recorder(stt_for(sc))
        cfg = replace(sc.sim_config, duration_s=(self.ticks - 1) * DT_S)
        result = simulate(sc, rec, cfg)
        if result.failure not in ("", "timeout"):  # cut before t_c: "timeout" is expected
            raise RuntimeError(f"{sc.name}: {result.failure} {result.detail}")
        out = _arrays(rec.rows)
        out["position_m"] = result.position_m
        out["velocity_mps"] = result.velocity_mps
        out["sim_command"] = result.command
        return out

    def describe(self) -> dict[str, str]:
        sc = self.scenario()
        return {"scenario": sc.name, "task": repr(sc.task), "tube": repr(sc.tube_params),
                "funnel": repr(sc.funnel_params), "limits": repr(sc.limits),
                "lookahead": repr(sc.lookahead), "guard": repr(sc.guard),
                "target_approach": repr(sc.target_approach),
                "sim_config": repr(sc.sim_config)}


def _static(t_s: float, centres: list[tuple[float, ...]], radii: list[float]) -> ObstacleSet:
    c = np.array(centres, dtype=np.float64)
    return ObstacleSet(t_s=t_s, ids=np.arange(c.shape[0], dtype=np.int64), centres_m=c,
                       velocities_mps=np.zeros_like(c), radii_m=np.array(radii, dtype=float),
                       radius_rates_mps=np.zeros(c.shape[0]))


# test_tube_stiffness.py's channel: two static balls either side of the x axis, gap 0.25 m
_CHANNEL_TASK = ReachAvoidTask(start_m=(2.0, 0.08), target_m=(6.0, 0.0), start_radius_m=1.0,
                               target_radius_m=1.0, t_c_s=12.0)
# test_workspace.py's scene: a ball just above the path, X = [0, 9] x [0, 4]; the tube
# passes it on the wall's side and presses on the wall
_WALL_TASK = ReachAvoidTask((1.0, 1.0), 1.0, (8.0, 1.0), 1.0, 10.0,
                            workspace=Workspace((0.0, 0.0), (9.0, 4.0)))
_SIDE_SCENE = random_scenario(46, 2, 30)  # test_lookahead.py's selector scenes
_SIDE_SCENE_3D = random_scenario(46, 3, 150)
_DETOUR_SCENE = random_scenario(300008, 2, 100, vehicle="first_order")  # test_detour.py's

SCENES: dict[str, OpenLoop | ClosedLoop] = {
    # the paper's §5.2 / §5.1 case studies as tests/sim/test_sim_stt_e2e.py flies them
    "paper_3d_closed_loop": ClosedLoop(paper_case_3d),
    "paper_2d_closed_loop": ClosedLoop(lambda: paper_case_2d("first_order")),
    "paper_2d_quad_closed_loop": ClosedLoop(lambda: paper_case_2d("second_order")),
    # T15 on (c = 1) in the stiff channel, tangent_relative_weight 0 as the test has it, and the
    # flight preset itself (acceleration limit and relative side choice on)
    "stiffness_channel": OpenLoop(
        _CHANNEL_TASK, replace(VEHICLE_TUBE, stiffness_step_factor=1.0,
                               centre_accel_max_mps2=None, tangent_relative_weight=0.0),
        lambda t: _static(t, [(2.0, 0.6), (2.0, -0.6)], [0.25, 0.25]), ticks=150),
    "stiffness_channel_flight_preset": OpenLoop(
        _CHANNEL_TASK, VEHICLE_TUBE,
        lambda t: _static(t, [(2.0, 0.6), (2.0, -0.6)], [0.25, 0.25]), ticks=150),
    # T13: the walls hold the tube in X
    "workspace_wall": OpenLoop(_WALL_TASK, TUBE_DEFAULTS,
                               lambda t: _static(t, [(4.5, 1.45)], [0.5])),
    # T14: the selector chooses sides in a dense random scene (it does switch in it)
    "lookahead_sides": OpenLoop(_SIDE_SCENE.task, _SIDE_SCENE.tube_params,
                                _SIDE_SCENE.obstacles.at, LookaheadParams()),
    "lookahead_sides_3d": OpenLoop(_SIDE_SCENE_3D.task, _SIDE_SCENE_3D.tube_params,
                                   _SIDE_SCENE_3D.obstacles.at, LookaheadParams()),
    # T16: the 2D preset's detours in a crowd of 100 (the robot's tube, TUBE_ROBOT); its
    # first detour is at tick 366, so this one scene flies 650 ticks (25 of them detoured)
    "detour_crowd": OpenLoop(_DETOUR_SCENE.task, TUBE_ROBOT, _DETOUR_SCENE.obstacles.at,
                             LOOKAHEAD_DEFAULTS, ticks=650),
}


def _git(tree: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(tree), *args], capture_output=True, text=True,
                          check=True).stdout.strip()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=GOLDEN_DIR)
    ap.add_argument("--tree", type=Path, default=Path("/work/wt_base"),
                    help="the tree whose stt_offboard must be the one imported")
    ap.add_argument("--scenes", nargs="*", default=list(SCENES))
    args = ap.parse_args(argv)
    tree = Path(stt_offboard.__file__).resolve().parents[1]
    print(f"stt_offboard from {tree}", file=sys.stderr)
    if tree != args.tree.resolve():
        print(f"refusing: expected the tree {args.tree} (set PYTHONPATH)", file=sys.stderr)
        return 2
    commit = _git(tree, "rev-parse", "HEAD")
    dirty = bool(_git(tree, "status", "--porcelain", "--", "stt_offboard"))
    import numba  # the recording tree's default kernel is numba: say which

    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.scenes:
        scene = SCENES[name]
        arrays = scene.fly()
        np.savez_compressed(args.out / f"{name}.npz", **arrays)  # type: ignore[arg-type]
        kernel = SpatiotemporalTube(_CHANNEL_TASK, VEHICLE_TUBE).kernel
        meta = {"scene": name, "kind": type(scene).__name__, "ticks": scene.ticks,
                "dt_s": DT_S, "commit": commit, "dirty": dirty, "tree": str(tree),
                "kernel": kernel, "numpy": np.__version__, "numba": numba.__version__,
                "python": sys.version.split()[0], "parameters": scene.describe(),
                "fields": {k: "x".join(map(str, v.shape)) for k, v in arrays.items()}}
        (args.out / f"{name}.json").write_text(json.dumps(meta, indent=1) + "\n")
        print(f"{name}: {scene.ticks} ticks, {len(arrays)} fields", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
