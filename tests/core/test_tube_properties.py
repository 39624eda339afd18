"""Property tests: random scenes, every tick checked against exact distances.

Two properties, both at every 50 Hz tick:
* honesty (any mode, any speeds): certificate.ok ⇔ ρ ≤ min_j d̂_j ∧ ρ > 0 ∧ min_j d̂_j > ρ_min,
  computed here independently from the reported centre and obstacles; Γ ∩ U = ∅ always
  (closed-form radius); values finite; sub-steps within budget;
* safety under realistic conditions (vehicle mode, obstacles slower than half the centre
  speed limit, clear start): the certificate is always ok;
* with the centre acceleration limit (VEHICLE_TUBE has one): tick-to-tick ‖Δσ̇‖/dt ≤ a_c
  (2·a_c when a tick took sub-steps) except on ticks flagged accel_limit_overridden.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from stt_offboard.core.profiles import VEHICLE_TUBE
from stt_offboard.core.tube import PAPER_PARAMS_3D, SpatiotemporalTube
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask, TubeParams

DT = 0.02
SETTINGS = settings(max_examples=100, deadline=None, derandomize=True)


def random_scene(
    seed: int, dim: int, m: int, speed_max_mps: float, params: TubeParams
) -> tuple[ReachAvoidTask, ObstacleSet]:
    """Start/target in [0, 10]^n at least 4 m apart; obstacles anywhere in the box with
    radii U[0.1, 0.5] m and speeds ≤ speed_max_mps; those not clear of Γ(0) are moved away."""
    rng = np.random.default_rng(seed)
    while True:
        start = rng.uniform(0.0, 10.0, dim)
        target = rng.uniform(0.0, 10.0, dim)
        if np.linalg.norm(target - start) >= 4.0:
            break
    task = ReachAvoidTask(tuple(start), 1.0, tuple(target), 1.0, 16.0)
    centres = rng.uniform(0.0, 10.0, (m, dim))
    radii = rng.uniform(0.1, 0.5, m)
    direction = rng.normal(size=(m, dim))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    velocities = direction * rng.uniform(0.0, speed_max_mps, m)[:, None]
    # Clear start: push every obstacle to at least ρ_max + 0.3 m (+ inflation) from s.
    inflate = params.vehicle_radius_m if params.mode == "vehicle" else 0.0
    off = centres - start
    dist = np.linalg.norm(off, axis=1)
    need = radii + inflate + params.rho_max_m + 0.3
    close = dist < need
    off[close] = off[close] / np.maximum(dist[close], 1e-9)[:, None] * need[close][:, None]
    centres = start + off
    field = ObstacleSet(0.0, np.arange(m, dtype=np.int64) * 3 + 1, centres, velocities, radii,
                        np.zeros(m))
    return task, field


def check_run(task: ReachAvoidTask, field: ObstacleSet, params: TubeParams,
              duration_s: float) -> int:
    """Step the tube; assert honesty at every tick; return the number of not-ok ticks."""
    tube = SpatiotemporalTube(task, params)
    inflate = params.vehicle_radius_m if params.mode == "vehicle" else 0.0
    not_ok = 0
    a_c = params.centre_accel_max_mps2 if params.mode == "vehicle" else None
    prev_v = np.zeros(task.dim)
    prev_subs, prev_over = 1, False
    for k in range(1, round(duration_s / DT) + 1):
        t = k * DT
        obs = field.extrapolated(t)
        s = tube.step(t, obs)
        c = s.certificate
        assert np.all(np.isfinite(s.centre_m)) and math.isfinite(s.radius_m)
        assert np.all(np.isfinite(s.centre_velocity_mps)) and math.isfinite(s.radius_rate_mps)
        assert 1 <= c.substeps <= params.max_substeps
        dhat = np.linalg.norm(obs.centres_m - s.centre_m, axis=1) - (obs.radii_m + inflate)
        d_min = float(dhat.min())
        assert s.radius_m <= d_min  # Γ ∩ U = ∅, whatever else happened
        assert c.tube_clear == (s.radius_m <= d_min)
        assert c.radius_positive == (s.radius_m > 0.0)
        assert c.centre_margin_ok == (d_min - params.rho_min_m > 0.0)
        assert abs(c.centre_margin_m - (d_min - params.rho_min_m)) < 1e-9
        assert s.radius_m <= params.rho_max_m
        if a_c is not None and not (c.accel_limit_overridden or prev_over):
            bound = a_c if c.substeps == 1 and prev_subs == 1 else 2.0 * a_c
            acc = float(np.linalg.norm(s.centre_velocity_mps - prev_v)) / DT
            assert acc <= bound * (1 + 1e-9) + 1e-9
        prev_v, prev_subs, prev_over = s.centre_velocity_mps, c.substeps, c.accel_limit_overridden
        not_ok += not c.ok
    return not_ok


@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    dim=st.sampled_from([2, 3]),
    m=st.integers(1, 30),
    speed=st.floats(0.0, 0.99),
)
def test_realistic_scenes_are_always_certified_ok(seed: int, dim: int, m: int,
                                                  speed: float) -> None:
    params = VEHICLE_TUBE
    assert speed < params.centre_speed_max_mps / 2
    task, field = random_scene(seed, dim, m, speed, params)
    assert check_run(task, field, params, 5.0) == 0


@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    dim=st.sampled_from([2, 3]),
    m=st.integers(1, 30),
    speed=st.floats(0.0, 3.0),
    mode=st.sampled_from(["vehicle", "paper", "vehicle-weak"]),
)
def test_certificate_is_honest_in_any_scene(seed: int, dim: int, m: int, speed: float,
                                            mode: str) -> None:
    if mode == "paper":
        params = PAPER_PARAMS_3D
    elif mode == "vehicle-weak":  # lets the centre graze the margins
        params = dataclasses.replace(VEHICLE_TUBE, k2=0.0002, k3=0.05, vehicle_radius_m=0.1)
    else:
        params = VEHICLE_TUBE
    task, field = random_scene(seed, dim, m, speed, params)
    check_run(task, field, params, 3.0)
