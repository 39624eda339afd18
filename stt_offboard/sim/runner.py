"""The lock-step closed-loop runner shared by the STT stack and every baseline.

One run, ticks k = 0 … K at t_k = k·dt (dt = ``config.control_dt_s``, 50 Hz):

1. read the true vehicle state at t_k, add seeded measurement noise;
2. report the obstacles' true state at t_k (what a perfect tracker would publish);
3. ``method.step(t_k, measured state, obstacles)`` (timed with ``time.perf_counter``);
4. hold that command for dt (zero-order hold) while the vehicle physics runs at
   ``config.physics_dt_s``; obstacles are analytic in t, so they "advance" by being evaluated
   at the next tick.

Clearance ‖x − o_j‖ − ρ_o,j − vehicle radius is evaluated with the true geometry at every tick
(50 Hz): the sampled minimum of a smooth distance is exact to second order in dt, and a
penetration is seen at the next tick at the latest.

The runner never hides a failure: a method exception ends the run with ``failure="error"``
(:class:`InfeasibleMission` from ``reset`` or ``step`` gives ``"infeasible"``); a non-finite
or mis-shaped command is an error too.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Literal

import numpy as np

from stt_offboard.core.types import FloatArray
from stt_offboard.sim.types import Method, SimConfig, SimResult
from stt_offboard.sim.vehicle import (
    DisturbanceParams,
    FirstOrderRobot,
    PointMassQuad,
    QuadModelParams,
    RobotModelParams,
)

if TYPE_CHECKING:
    from stt_offboard.sim.scenarios import Scenario

Failure = Literal["", "collision", "timeout", "infeasible", "error"]


class InfeasibleMission(RuntimeError):
    """Raised by a method's ``reset`` or ``step`` when it refuses the task (assumptions fail)."""


def build_vehicle(scenario: Scenario, config: SimConfig) -> FirstOrderRobot | PointMassQuad:
    """The vehicle the runner flies, from the scenario's limits and the run's config."""
    dim = scenario.task.dim
    seq = np.random.SeedSequence(config.seed)
    dist_seed = int(seq.spawn(2)[0].generate_state(1)[0])
    dist = DisturbanceParams(
        max_norm=config.disturbance_max_mps2 if config.disturbed else 0.0, seed=dist_seed
    )
    lim = scenario.limits
    if config.vehicle == "first_order":
        return FirstOrderRobot(RobotModelParams(
            dim=dim, speed_max_xy_mps=lim.speed_max_xy_mps, speed_max_z_mps=lim.speed_max_z_mps,
            lag_s=config.actuator_lag_s, bias_mps=config.accel_bias_mps2, disturbance=dist,
            physics_dt_s=config.physics_dt_s,
        ))
    return PointMassQuad(QuadModelParams.from_limits(
        lim, dim=dim, lag_s=config.actuator_lag_s, bias_mps2=config.accel_bias_mps2,
        disturbance=dist, physics_dt_s=config.physics_dt_s,
    ))


def simulate(scenario: Scenario, method: Method, config: SimConfig | None = None) -> SimResult:
    """Fly ``method`` through ``scenario`` under ``config`` (default: the scenario's own)."""
    cfg = scenario.sim_config if config is None else config
    task = scenario.task
    dim = task.dim
    dt = cfg.control_dt_s
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"control_dt_s must be finite and > 0, got {dt}")
    if cfg.accel_bias_mps2 is not None and len(cfg.accel_bias_mps2) != dim:
        raise ValueError(f"accel_bias_mps2 must have {dim} components, got {cfg.accel_bias_mps2}")
    duration = task.t_c_s + 2.0 if cfg.duration_s is None else cfg.duration_s
    n = round(duration / dt)
    vehicle = build_vehicle(scenario, cfg)
    field = scenario.obstacles
    seq = np.random.SeedSequence(cfg.seed)
    noise_rng = np.random.default_rng(seq.spawn(2)[1])
    noise_p = noise_rng.normal(0.0, 1.0, (n + 1, dim)) * cfg.position_noise_std_m
    noise_v = noise_rng.normal(0.0, 1.0, (n + 1, dim)) * cfg.velocity_noise_std_mps

    t: FloatArray = np.arange(n + 1, dtype=np.float64) * dt
    pos = np.zeros((n + 1, dim))
    vel = np.zeros((n + 1, dim))
    cmd = np.zeros((n + 1, dim))
    compute = np.zeros(n + 1)
    clear = np.full(n + 1, math.inf)
    r_v = cfg.vehicle_radius_m

    start = np.asarray(task.start_m, float)
    vehicle.reset(start, np.zeros(dim))
    field.reset(0.0)
    failure: Failure = ""
    detail = ""
    k_end = n + 1
    try:
        method.reset(task, start + noise_p[0], noise_v[0].copy())
    except InfeasibleMission as exc:
        failure, k_end, detail = "infeasible", 1, f"reset: {exc}"
    except Exception as exc:  # a baseline's bug must not take the benchmark down
        failure, k_end, detail = "error", 1, f"reset: {type(exc).__name__}: {exc}"

    if failure == "":
        step: Callable[..., FloatArray] = method.step
        for k in range(n + 1):
            tk = float(t[k])
            x = vehicle.position_m
            v = vehicle.velocity_mps
            pos[k] = x
            vel[k] = v
            obs = field.at(tk)
            if obs.count:
                d = np.linalg.norm(obs.centres_m - x, axis=1) - obs.radii_m
                clear[k] = float(d.min()) - r_v
            try:
                t0 = time.perf_counter()
                u = step(tk, x + noise_p[k], v + noise_v[k], obs)
                compute[k] = time.perf_counter() - t0
                u = np.asarray(u, dtype=np.float64)
                if u.shape != (dim,) or not np.all(np.isfinite(u)):
                    raise ValueError(f"method {method.name} returned a bad command {u!r}")
            except InfeasibleMission as exc:  # a method may only learn it at t = 0 (obstacles)
                failure, k_end, detail = "infeasible", k + 1, f"t={tk:.2f} s: {exc}"
                break
            except Exception as exc:
                failure, k_end = "error", k + 1
                detail = f"t={tk:.2f} s: {type(exc).__name__}: {exc}"
                break
            cmd[k] = u
            if k < n:
                vehicle.step(u, dt)
    else:
        pos[0] = vehicle.position_m
        obs = field.at(0.0)
        if obs.count:
            clear[0] = float((np.linalg.norm(obs.centres_m - pos[0], axis=1)
                              - obs.radii_m).min()) - r_v

    sl = slice(0, k_end)
    min_clear = float(clear[sl].min())
    collided = min_clear <= 0.0
    target = np.asarray(task.target_m, float)
    k_c = round(task.t_c_s / dt)
    reached_on_time = (
        failure != "infeasible"
        and k_c < k_end
        and float(np.linalg.norm(pos[k_c] - target)) <= task.target_radius_m
    )
    reached = failure == "" and float(np.linalg.norm(pos[k_end - 1] - target)) <= \
        task.target_radius_m
    if collided:
        failure = "collision"
    elif failure == "" and not reached_on_time:
        failure = "timeout"
    traces: dict[str, FloatArray] = {}
    get_traces = getattr(method, "traces", None)
    if callable(get_traces):
        traces = dict(get_traces())
    return SimResult(
        method=method.name,
        t_s=t[sl].copy(),
        position_m=pos[sl].copy(),
        velocity_mps=vel[sl].copy(),
        command=cmd[sl].copy(),
        step_compute_s=compute[sl].copy(),
        min_clearance_m=min_clear,
        collided=collided,
        reached_on_time=bool(reached_on_time),
        reached=bool(reached),
        failure=failure,
        traces=traces,
        detail=detail,
    )
