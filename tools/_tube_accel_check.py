"""End-to-end effect of the tube's centre acceleration limit (tube helper's check, not a test).

Usage: python tools/_tube_accel_check.py [--accel 2.0,2.5] [--seeds 60] [--jobs 2]
           [--kinds rand2d,rand3d,case2d,case3d] [--tube activation_distance_m=2.5,...]

Runs, through the shared simulator with `stt_for(scenario)` and the scenario's own conditions,
the 2D quad and 3D quad random batches (seeds 0..N-1, `random_scenario(seed, dim, n)` with
n = 5 + (45*(seed % 20))//19) and both case studies (2D quad, 3D quad; noise seeds 0-9), once
with the simulator's tube defaults (no limit) and once per value of `centre_accel_max_mps2`
(set with dataclasses.replace on the scenario's tube params; nothing else changes). Prints
success on time / collisions / timeouts / runs with e1 >= 1 / max e1 / tube certificate
failures / min clearance / ticks with the limit overridden / max tick-to-tick ‖Δσ̇‖/dt.
"""

from __future__ import annotations

import argparse
import dataclasses
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

from stt_offboard.core.types import FloatArray, ObstacleSet
from stt_offboard.sim.runner import simulate
from stt_offboard.sim.scenarios import Scenario, paper_case_2d, paper_case_3d, random_scenario
from stt_offboard.sim.stt_method import SttMethod


class _Recording(SttMethod):
    """SttMethod that also records the certificate's acceleration-limit flags."""

    def __init__(self, sc: Scenario) -> None:
        super().__init__(sc.tube_params, sc.funnel_params, sc.limits)
        self.overridden = 0
        self.limited = 0

    def step(self, t_s: float, position_m: FloatArray, velocity_mps: FloatArray,
             obstacles: ObstacleSet) -> FloatArray:
        out = super().step(t_s, position_m, velocity_mps, obstacles)
        assert self.last_sample is not None
        cert = self.last_sample.certificate
        self.overridden += cert.accel_limit_overridden
        self.limited += cert.accel_limited
        return out


def _run(job: tuple[str, int, float | None, dict[str, float]]) -> dict[str, Any]:
    kind, seed, accel, extra = job
    if kind == "case2d":
        sc, cfg_seed = paper_case_2d("second_order"), seed
    elif kind == "case3d":
        sc, cfg_seed = paper_case_3d(), seed
    else:
        dim = 2 if kind == "rand2d" else 3
        sc = random_scenario(seed, dim, 5 + (45 * (seed % 20)) // 19)
        cfg_seed = sc.sim_config.seed
    changes: dict[str, Any] = {"centre_accel_max_mps2": accel}
    if accel is not None:
        changes.update(extra)
    sc = dataclasses.replace(sc, tube_params=dataclasses.replace(sc.tube_params, **changes))
    method = _Recording(sc)
    r = simulate(sc, method, dataclasses.replace(sc.sim_config, seed=cfg_seed))
    tr = r.traces
    e1 = tr["e1"] if "e1" in tr and tr["e1"].size else np.zeros(1)
    cv = tr.get("centre_velocity_mps")
    acc = 0.0
    if cv is not None and cv.shape[0] > 1:
        acc = float(np.max(np.linalg.norm(np.diff(cv, axis=0), axis=1)) / 0.02)
    cert = tr.get("certificate_ok", np.ones(1))
    return {
        "kind": kind, "seed": seed, "accel": accel, "failure": r.failure,
        "on_time": bool(r.reached_on_time and not r.collided and r.failure == ""),
        "collided": bool(r.collided), "timeout": r.failure == "timeout",
        "max_e1": float(e1.max()), "cert_fail": bool(np.any(cert < 1.0)),
        "min_clear": float(r.min_clearance_m), "overridden": method.overridden,
        "limited": method.limited, "max_acc": acc,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--accel", default="2.0", help="comma-separated centre_accel_max_mps2 values")
    ap.add_argument("--seeds", type=int, default=60)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--kinds", default="rand2d,rand3d,case2d,case3d")
    ap.add_argument("--tube", default="",
                    help="extra TubeParams for the limited runs, e.g. activation_distance_m=2.5")
    args = ap.parse_args()
    extra = {k: float(v) for k, v in (kv.split("=") for kv in args.tube.split(",") if kv)}
    accels: list[float | None] = [None] + [float(a) for a in args.accel.split(",") if a]
    kinds = args.kinds.split(",")
    jobs = []
    for kind in kinds:
        seeds = range(10) if kind.startswith("case") else range(args.seeds)
        jobs += [(kind, s, a, extra) for a in accels for s in seeds]
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(_run, jobs, chunksize=4))
    if extra:
        print(f"limited runs also use {extra}")
    print(f"{'batch':7s} {'a_c':>5s} {'runs':>4s} {'ok':>4s} {'coll':>4s} {'tout':>4s} "
          f"{'e1>=1':>5s} {'maxe1':>6s} {'cert':>4s} {'minclr':>7s} {'ovr ticks':>9s} "
          f"{'ovr runs':>8s} {'max|dv|/dt':>10s}  failing seeds")
    for kind in kinds:
        for a in accels:
            rs = [r for r in rows if r["kind"] == kind and r["accel"] == a]
            bad = [r["seed"] for r in rs if not r["on_time"]]
            print(f"{kind:7s} {('none' if a is None else f'{a:.2f}'):>5s} {len(rs):4d} "
                  f"{sum(r['on_time'] for r in rs):4d} {sum(r['collided'] for r in rs):4d} "
                  f"{sum(r['timeout'] for r in rs):4d} "
                  f"{sum(r['max_e1'] >= 1.0 for r in rs):5d} "
                  f"{max(r['max_e1'] for r in rs):6.2f} {sum(r['cert_fail'] for r in rs):4d} "
                  f"{min(r['min_clear'] for r in rs):7.3f} "
                  f"{sum(r['overridden'] for r in rs):9d} "
                  f"{sum(r['overridden'] > 0 for r in rs):8d} "
                  f"{max(r['max_acc'] for r in rs):10.1f}  {bad}")


if __name__ == "__main__":
    main()
