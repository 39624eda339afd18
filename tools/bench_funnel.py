#!/usr/bin/env python3
"""Micro-benchmark of FunnelController.update, compiled and as plain Python (a tool for the
funnel's author).

    python3 tools/bench_funnel.py [--repeats 7] [--json] [--parts]

A few seconds of CPU either way; results and how to read them: docs/funnel.md ("Performance").

Inputs are recorded from flown missions: the paper's case studies (``paper_case_2d`` /
``paper_case_3d``) flown in closed loop by the STT (tube + reference funnel, the scenario's
own conditions: lag, bias, disturbance, seed 0), once per vehicle kind, so that each
(dim, order) pair gets its own real sequence of (t, x, v, Γ(t)): 2D/3D × order 1 (first-order
robot, velocity command) and order 2 (quad, acceleration command), ~900-1000 ticks each.
Timing replays a recorded sequence through a fresh controller of each kind, end to end
(``update(...)`` returning its ``FunnelOutput``; the arrays are the recorded float64 ones),
``--repeats`` times; the garbage collector is off while timing. Reported per update:
``best`` = the fastest replay's mean, ``median`` = the median replay's mean (wall clock,
``time.perf_counter_ns`` around the whole replay, divided by the tick count). ``loop`` is
the same replay loop with no update call (its overhead is included in the figures above).
Kinds: ``numba`` = the compiled kernel (funnel_kernel.py), ``python`` = the same source run
uncompiled (``tests/core/_plain_kernel.uncompiled``: what a tick costs without numba). Their
outputs are compared on every replayed tick (max |Δcommand|, flags and e equal; expected bit
for bit). The first controller built compiles the kernel (or loads numba's disk cache): that
time is printed as ``warm-up``.

``--parts``: where a numba update's time goes (3D order 2, one fixed input): each part alone,
``timeit`` of 20 000 calls, min and median of 15 rounds with the parts interleaved, the cost
of an empty lambda subtracted.
"""

from __future__ import annotations

import argparse
import gc
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "core"))  # _plain_kernel (test/tool helper)

import numpy as np  # noqa: E402
from _plain_kernel import uncompiled  # noqa: E402

from stt_offboard.core import funnel as funnel_module  # noqa: E402
from stt_offboard.core import funnel_kernel  # noqa: E402
from stt_offboard.core.funnel import FunnelController  # noqa: E402
from stt_offboard.core.tube import SpatiotemporalTube  # noqa: E402
from stt_offboard.core.types import (  # noqa: E402
    FloatArray,
    FunnelOutput,
    FunnelParams,
    TubeSample,
    VehicleLimits,
)
from stt_offboard.sim.runner import build_vehicle  # noqa: E402
from stt_offboard.sim.scenarios import Scenario, paper_case_2d, paper_case_3d  # noqa: E402

Ticks = list[tuple[float, FloatArray, FloatArray, TubeSample]]
KERNELS = ("python", "numba")
_PLAIN = uncompiled(funnel_kernel)


def controller(kernel: str, params: FunnelParams, limits: VehicleLimits,
               dim: int) -> FunnelController:
    """A fresh controller; ``kernel="python"``: on the uncompiled kernel source."""
    f = FunnelController(params, limits, dim)
    if kernel == "python":
        f._entry = _PLAIN.funnel_update
    return f


def record(sc: Scenario) -> Ticks:
    """(t, x, v, Γ(t)) of every tick of one closed-loop mission."""
    cfg = sc.sim_config
    dt = cfg.control_dt_s
    n = round((sc.task.t_c_s + 2.0) / dt)
    vehicle = build_vehicle(sc, cfg)
    vehicle.reset(np.asarray(sc.task.start_m, float), np.zeros(sc.task.dim))
    tube = SpatiotemporalTube(sc.task, sc.tube_params)
    funnel = FunnelController(sc.funnel_params, sc.limits, sc.task.dim)
    ticks: Ticks = []
    for k in range(n):
        t = k * dt
        x, v = vehicle.position_m.copy(), vehicle.velocity_mps.copy()
        sample = tube.step(t, sc.obstacles.at(t))
        ticks.append((t, x, v, sample))
        vehicle.step(funnel.update(t, x, v, sample).command, dt)
    return ticks


def replay(f: FunnelController, ticks: Ticks) -> tuple[int, list[FunnelOutput]]:
    update = f.update
    outs: list[FunnelOutput] = []
    append = outs.append
    t0 = time.perf_counter_ns()
    for t, x, v, s in ticks:
        append(update(t, x, v, s))
    return time.perf_counter_ns() - t0, outs


def empty_loop(ticks: Ticks) -> int:
    outs: list[object] = []
    append = outs.append
    t0 = time.perf_counter_ns()
    for t, _x, _v, _s in ticks:
        append(t)
    return time.perf_counter_ns() - t0


def parts() -> None:
    """Per-part cost of one numba update (see the module docstring)."""
    import timeit

    from stt_offboard.core.types import TubeCertificate
    from stt_offboard.sim.scenarios import FUNNEL_ORDER2, QUAD_LIMITS

    cert = TubeCertificate(True, True, True, 1.0, 1.0, 1, False, False)
    s = TubeSample(0.0, np.zeros(3), np.array([0.3, 0.1, 0.0]), 0.9, 0.0, "reach", 0, cert)
    x, v = np.array([0.2, -0.1, 0.3]), np.array([0.5, 0.0, -0.2])
    c, cv = s.centre_m, s.centre_velocity_mps
    f = controller("numba", FUNNEL_ORDER2, QUAD_LIMITS, 3)
    fn = controller("python", FUNNEL_ORDER2, QUAD_LIMITS, 3)
    buf, cmd, entry, dispatcher = f._buf, np.empty(3), f._entry, funnel_kernel.funnel_update
    nd, f64 = np.ndarray, np.dtype(np.float64)
    fm = funnel_module

    def check() -> bool:  # as FunnelController.update
        return (type(x) is nd and type(v) is nd and type(c) is nd and type(cv) is nd
                and x.dtype is f64 and v.dtype is f64 and c.dtype is f64 and cv.dtype is f64
                and x.ndim == 1 and v.ndim == 1 and c.ndim == 1 and cv.ndim == 1)

    def slots() -> FunnelOutput:  # as FunnelController.update
        o: FunnelOutput = fm._new_output(FunnelOutput)
        fm._set_command(o, cmd)
        fm._set_e1(o, 0.1)
        fm._set_e2_max(o, 0.2)
        fm._set_outside(o, False)
        fm._set_violated(o, False)
        fm._set_ref_sat(o, False)
        fm._set_cmd_sat(o, False)
        return o

    cases = {
        "update, numba kernel (total)": lambda: f.update(1.0, x, v, s),
        "kernel via its compiled entry point": lambda: entry(1.0, x, v, c, cv, 0.9, buf, cmd),
        "kernel via numba's dispatcher": lambda: dispatcher(1.0, x, v, c, cv, 0.9, buf, cmd),
        "float64 1-d check of the vectors": check,
        "np.empty(3)": lambda: np.empty(3),
        "FunnelOutput via its slots": slots,
        "FunnelOutput(...)": lambda: FunnelOutput(cmd, 0.1, 0.2, False, False, False, False),
        "update, plain-Python kernel": lambda: fn.update(1.0, x, v, s),
        "empty lambda": lambda: None,
    }
    n = 20000
    res: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(15):
        for k, fun in cases.items():
            res[k].append(timeit.timeit(fun, number=n) / n * 1e6)
    base = min(res.pop("empty lambda"))
    for k, r in res.items():
        print(f"{k:38s} min {min(r) - base:6.3f} µs  median {statistics.median(r) - base:6.3f} µs")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", action="store_true", help="one JSON list of rows")
    ap.add_argument("--parts", action="store_true", help="per-part cost of a numba update")
    args = ap.parse_args(argv)
    if args.parts:
        parts()
        return 0

    t0 = time.perf_counter()
    funnel_module.warm_up()
    warm_s = time.perf_counter() - t0
    scenes = [(2, paper_case_2d("first_order")), (2, paper_case_2d("second_order")),
              (3, paper_case_3d("first_order")), (3, paper_case_3d("second_order"))]
    rows: list[dict[str, Any]] = []
    for dim, sc in scenes:
        ticks = record(sc)
        n = len(ticks)
        results: dict[str, list[FunnelOutput]] = {}
        gc.collect()
        gc.disable()
        try:
            loop_ns = min(empty_loop(ticks) for _ in range(args.repeats))
            for kernel in KERNELS:
                times = []
                for _ in range(args.repeats):
                    f = controller(kernel, sc.funnel_params, sc.limits, dim)
                    ns, outs = replay(f, ticks)
                    times.append(ns / n / 1e3)
                results[kernel] = outs
                rows.append({"kernel": kernel, "dim": dim, "order": sc.funnel_params.order,
                             "ticks": n, "best_us": round(min(times), 3),
                             "median_us": round(statistics.median(times), 3),
                             "loop_us": round(loop_ns / n / 1e3, 3)})
        finally:
            gc.enable()
        a, b = results["python"], results["numba"]
        diff = max(float(np.max(np.abs(p.command - q.command))) for p, q in zip(a, b, strict=True))
        same_flags = all(
            (p.outside_tube, p.velocity_funnel_violated, p.reference_saturated,
             p.command_saturated) == (q.outside_tube, q.velocity_funnel_violated,
                                      q.reference_saturated, q.command_saturated)
            and p.e1 == q.e1 and p.e2_max == q.e2_max for p, q in zip(a, b, strict=True))
        for r in rows[-2:]:
            r["max_command_diff"] = diff
            r["flags_e_identical"] = same_flags
    if args.json:
        print(json.dumps({"warm_up_s": round(warm_s, 3), "rows": rows}))
        return 0
    print(f"warm-up (compile or cache load of the kernel): {warm_s:.2f} s")
    print("kernel dim order ticks   best µs  median µs  (loop µs)  max|Δcmd|  flags/e equal")
    for r in rows:
        print(f"{r['kernel']:6s} {r['dim']:3d} {r['order']:5d} {r['ticks']:5d}  "
              f"{r['best_us']:8.2f}  {r['median_us']:9.2f}  ({r['loop_us']:.2f})     "
              f"{r['max_command_diff']:.1e}   {r['flags_e_identical']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
