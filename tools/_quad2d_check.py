"""Why the STT's 2D second-order quad collides, and what helps (funnel helper's check, not a test).

Usage: python tools/_quad2d_check.py [--variant NAME:k=v,k=v ...] [--jobs 2]
           [--kinds rand2d,t2nom,t2dist,case2d,case3d,rand3d] [--seeds 60] [--envs 100]
           [--only-seeds 19,46,...]

Batches (all through the shared simulator, `stt_for(scenario)` plus the variant's changes):
  rand2d / rand3d  `random_scenario(seed, dim, 5 + (45*(seed % 20))//19)`, seeds 0..N-1, the
                   scenario's own (disturbed) conditions — the docs/funnel.md batches;
  t2nom / t2dist   Table 2: `random_scenario(seed, 2, env_obstacle_count(seed))`, seeds 0..99,
                   `config_for(sc, disturbed)` from tools/benchmark.py (exactly its scenes);
  case2d / case3d  the case studies (2D quad, 3D quad), noise seeds 0-9.
Variant keys: funnel.<field>=v (FunnelParams), tube.<field>=v (TubeParams, via the scenario,
never inside tube.py), tube2d.<field>=v (TubeParams in 2D second-order scenes only),
accff=<clip m/s²> (prototype: u += clip(Δσ̇/dt) after the funnel, then re-saturated; 0 = off),
vrho=<a m/s²>[,vrho_margin=m][,vrho_floor=m/s] (prototype, 2D second-order scenes only:
centre speed ≤ √(a (ρ − margin)/2), defaults margin 0.1 m, floor 0.5 m/s).
The baseline variant "base" (no changes) is always run first. Prints, per batch and variant:
runs, success on time, collisions, timeouts, runs with e1 ≥ 1, max e1, tube-certificate
failures, min clearance, failing seeds.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from stt_offboard.core.types import FloatArray, ObstacleSet  # noqa: E402
from stt_offboard.sim.runner import simulate  # noqa: E402
from stt_offboard.sim.scenarios import (  # noqa: E402
    Scenario,
    paper_case_2d,
    paper_case_3d,
    random_scenario,
)
from stt_offboard.sim.stt_method import SttMethod  # noqa: E402
from tools.benchmark import config_for, env_obstacle_count  # noqa: E402

KINDS = ("rand2d", "t2nom", "t2dist", "case2d", "case3d", "rand3d")
DT_S = 0.02


class _AccFeedforward(SttMethod):
    """Prototype of hypothesis 1: u += clip(σ̈ estimate) after the funnel, then re-saturated."""

    def __init__(self, sc: Scenario, clip_mps2: float) -> None:
        super().__init__(sc.tube_params, sc.funnel_params, sc.limits)
        self._clip = clip_mps2
        self._prev_cv: FloatArray | None = None

    def step(self, t_s: float, position_m: FloatArray, velocity_mps: FloatArray,
             obstacles: ObstacleSet) -> FloatArray:
        u = super().step(t_s, position_m, velocity_mps, obstacles)
        assert self.last_sample is not None
        cv = np.array(self.last_sample.centre_velocity_mps, dtype=np.float64)
        if self._prev_cv is not None and self.funnel_params.order == 2:
            acc = (cv - self._prev_cv) / DT_S
            n = float(np.linalg.norm(acc))
            if n > self._clip:
                acc *= self._clip / n
            u = u + acc
            lim = self.limits
            nxy = float(np.hypot(u[0], u[1]))
            if nxy > lim.accel_max_xy_mps2:
                u[:2] *= lim.accel_max_xy_mps2 / nxy
            if u.shape[0] == 3:
                u[2] = min(max(u[2], -lim.accel_max_up_mps2), lim.accel_max_down_mps2)
        self._prev_cv = cv
        return u


class _RadiusSpeedLimit(SttMethod):
    """Prototype of hypothesis 3: centre speed ≤ √(a (ρ − margin) / 2) from the last tick's ρ.

    A centre reversal needs a relative Δv of 2v; (2v)²/(2a) ≤ ρ − margin keeps its stopping
    distance inside the tube. Measurement only: it sets the tube's private per-run speed limit
    (tube.py has no per-tick limit), clipped to [floor, the scenario's limit].
    """

    def __init__(self, sc: Scenario, accel_mps2: float, margin_m: float, floor_mps: float) -> None:
        super().__init__(sc.tube_params, sc.funnel_params, sc.limits)
        self._a, self._margin, self._floor = accel_mps2, margin_m, floor_mps
        self._v_base = sc.tube_params.centre_speed_max_mps

    def step(self, t_s: float, position_m: FloatArray, velocity_mps: FloatArray,
             obstacles: ObstacleSet) -> FloatArray:
        if self.last_sample is not None and self._tube is not None:
            if self._tube.kernel != "numpy":  # the compiled kernel reads its own copy
                raise RuntimeError("vrho needs the numpy tube: STT_OFFBOARD_NO_NUMBA=1")
            gap = max(self.last_sample.radius_m - self._margin, 0.0)
            v = min(self._v_base, max(self._floor, math.sqrt(0.5 * self._a * gap)))
            self._tube._vmax = v  # prototype, see the docstring
        return super().step(t_s, position_m, velocity_mps, obstacles)


def _parse_variant(text: str) -> tuple[str, dict[str, float]]:
    name, _, spec = text.partition(":")
    changes = {k: float(v) for k, v in (kv.split("=") for kv in spec.split(",") if kv)}
    return name, changes


def _scene(kind: str, seed: int) -> tuple[Scenario, Any]:
    if kind == "case2d":
        sc = paper_case_2d("second_order")
        return sc, dataclasses.replace(sc.sim_config, seed=seed)
    if kind == "case3d":
        sc = paper_case_3d()
        return sc, dataclasses.replace(sc.sim_config, seed=seed)
    if kind in ("t2nom", "t2dist"):
        sc = random_scenario(seed, 2, env_obstacle_count(seed))
        return sc, config_for(sc, kind == "t2dist")
    dim = 2 if kind == "rand2d" else 3
    sc = random_scenario(seed, dim, 5 + (45 * (seed % 20)) // 19)
    return sc, sc.sim_config


def _apply(sc: Scenario, changes: dict[str, float]
           ) -> tuple[Scenario, float, dict[str, float]]:
    funnel: dict[str, Any] = {}
    tube: dict[str, Any] = {}
    accff = 0.0
    vrho: dict[str, float] = {}
    quad2d = sc.task.dim == 2 and sc.funnel_params.order == 2
    for key, value in changes.items():
        if key == "accff":
            accff = value
        elif key.startswith("vrho"):
            if quad2d:
                vrho[key] = value
        elif key.startswith("funnel."):
            funnel[key[7:]] = value
        elif key.startswith("tube."):
            tube[key[5:]] = value
        elif key.startswith("tube2d."):
            if quad2d:
                tube[key[7:]] = value
        else:
            raise ValueError(f"unknown variant key {key!r}")
    sc = dataclasses.replace(sc, funnel_params=dataclasses.replace(sc.funnel_params, **funnel),
                             tube_params=dataclasses.replace(sc.tube_params, **tube))
    return sc, accff, vrho


def _run(job: tuple[str, int, str, dict[str, float]]) -> dict[str, Any]:
    kind, seed, vname, changes = job
    sc, cfg = _scene(kind, seed)
    sc, accff, vrho = _apply(sc, changes)
    method: SttMethod
    if accff > 0.0:
        method = _AccFeedforward(sc, accff)
    elif "vrho" in vrho:
        method = _RadiusSpeedLimit(sc, vrho["vrho"], vrho.get("vrho_margin", 0.1),
                                   vrho.get("vrho_floor", 0.5))
    else:
        method = SttMethod(sc.tube_params, sc.funnel_params, sc.limits)
    r = simulate(sc, method, cfg)
    tr = r.traces
    e1 = tr["e1"] if "e1" in tr and tr["e1"].size else np.zeros(1)
    cert = tr.get("certificate_ok", np.ones(1))
    return {
        "kind": kind, "seed": seed, "variant": vname, "failure": r.failure,
        "on_time": bool(r.reached_on_time and not r.collided and r.failure == ""),
        "collided": bool(r.collided), "timeout": r.failure == "timeout",
        "max_e1": float(e1.max()), "cert_fail": bool(np.any(cert < 1.0)),
        "min_clear": float(r.min_clearance_m),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--variant", action="append", default=[],
                    help="NAME:key=value,... (see the module docstring)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--kinds", default=",".join(KINDS))
    ap.add_argument("--seeds", type=int, default=60, help="rand2d/rand3d seeds 0..N-1")
    ap.add_argument("--envs", type=int, default=100, help="Table-2 seeds 0..N-1")
    ap.add_argument("--only-seeds", default="", help="restrict random batches to these seeds")
    ap.add_argument("--no-base", action="store_true", help="skip the unchanged baseline")
    args = ap.parse_args()
    variants: list[tuple[str, dict[str, float]]] = [] if args.no_base else [("base", {})]
    variants += [_parse_variant(v) for v in args.variant]
    only = {int(s) for s in args.only_seeds.split(",") if s}
    kinds = args.kinds.split(",")
    jobs = []
    for kind in kinds:
        if kind not in KINDS:
            raise SystemExit(f"unknown kind {kind!r}; choose from {KINDS}")
        n = 10 if kind.startswith("case") else (args.envs if kind.startswith("t2") else args.seeds)
        seeds = [s for s in range(n) if kind.startswith("case") or not only or s in only]
        jobs += [(kind, s, name, ch) for name, ch in variants for s in seeds]
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(_run, jobs, chunksize=2))
    for name, ch in variants:
        print(f"{name}: {ch or 'project defaults'}")
    print(f"{'batch':7s} {'variant':12s} {'runs':>4s} {'ok':>4s} {'coll':>4s} {'tout':>4s} "
          f"{'e1>=1':>5s} {'maxe1':>6s} {'cert':>4s} {'minclr':>7s}  failing seeds (c = collision)")
    for kind in kinds:
        for name, _ in variants:
            rs = [r for r in rows if r["kind"] == kind and r["variant"] == name]
            if not rs:
                continue
            bad = [f"{r['seed']}{'c' if r['collided'] else ''}" for r in rs if not r["on_time"]]
            min_clear = min(r["min_clear"] for r in rs)
            print(f"{kind:7s} {name:12s} {len(rs):4d} "
                  f"{sum(r['on_time'] for r in rs):4d} {sum(r['collided'] for r in rs):4d} "
                  f"{sum(r['timeout'] for r in rs):4d} "
                  f"{sum(r['max_e1'] >= 1.0 for r in rs):5d} "
                  f"{max(r['max_e1'] for r in rs):6.2f} {sum(r['cert_fail'] for r in rs):4d} "
                  f"{(min_clear if math.isfinite(min_clear) else float('nan')):7.3f}  "
                  f"{' '.join(bad)}")


if __name__ == "__main__":
    main()
