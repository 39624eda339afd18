"""The optimised tube against a verbatim copy of the previous implementation.

tests/core/_tube_reference.py is tube.py as it was before the active-tick performance pass
(numpy n-vectors throughout). The pass changed floating-point rounding only (Python floats
for σ, σ̇, η; fused dot products; reused distances), never the math, so over recorded busy
scenes the centre and radius must agree to 1e-9 m and every certificate flag must agree.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np
import pytest
from _tube_reference import SpatiotemporalTube as ReferenceTube  # test-only copy

from stt_offboard.core.tube import (
    PAPER_PARAMS_2D,
    PAPER_PARAMS_3D,
    VEHICLE_PARAMS,
    SpatiotemporalTube,
)
from stt_offboard.core.types import ObstacleSet, TubeCertificate, TubeParams
from stt_offboard.sim.scenarios import random_scenario

TOL_M = 1e-9
TICKS = 200
DT_S = 0.02

_FLAGS = tuple(f.name for f in fields(TubeCertificate) if f.type in ("bool", bool))


def _recorded(dim: int, n_obstacles: int, seed: int, t_c_s: float) -> list[ObstacleSet]:
    """Obstacle sets of a seeded random scene at the 50 Hz ticks, radius rates on some."""
    sc = random_scenario(seed=seed, dim=dim, n_obstacles=n_obstacles, t_c_s=t_c_s)
    rates = np.where(np.arange(n_obstacles) % 4 == 0, 0.02, 0.0)
    out = []
    for k in range(1, TICKS + 1):
        # report time lags the tick by up to 15 ms: the tube extrapolates both ways
        t = k * DT_S
        obs = sc.obstacles.at(t - 0.015 * ((k * 7) % 3) / 2.0)
        out.append(replace(obs, radius_rates_mps=obs.radius_rates_mps + rates))
    return out


def _params(kind: str, dim: int) -> TubeParams:
    if kind == "vehicle":
        return VEHICLE_PARAMS
    if kind == "vehicle_unlimited":
        return replace(VEHICLE_PARAMS, centre_accel_max_mps2=None)
    if kind == "vehicle_inflated":
        return replace(VEHICLE_PARAMS, vehicle_radius_m=0.15)
    if kind == "paper_moderate":  # eqs. (6)-(9) literally, gains that do not jump to η
        return replace(PAPER_PARAMS_2D if dim == 2 else PAPER_PARAMS_3D, k1=0.25, k2=1.0,
                       k3=1.5)
    return PAPER_PARAMS_2D if dim == 2 else PAPER_PARAMS_3D  # Table I: stiff, many sub-steps


# Seeds chosen so every scene has ≥ 20 active ticks; paper Table I (stiff) also sub-steps.
SCENES = [
    (dim, n, 15 if kind != "paper" or dim == 2 else 18, t_c, kind)
    for dim in (2, 3)
    for n in (10, 30, 50)
    for t_c, kind in ((4.0, "vehicle"), (3.0, "vehicle_unlimited"), (4.0, "vehicle_inflated"),
                      (4.0, "paper_moderate"), (4.0, "paper"))
]


@pytest.mark.parametrize(("dim", "n_obstacles", "seed", "t_c_s", "kind"), SCENES)
def test_matches_the_reference_over_busy_scenes(
    dim: int, n_obstacles: int, seed: int, t_c_s: float, kind: str
) -> None:
    sc = random_scenario(seed=seed, dim=dim, n_obstacles=n_obstacles, t_c_s=t_c_s)
    params = _params(kind, dim)
    new = SpatiotemporalTube(sc.task, params)
    ref = ReferenceTube(sc.task, params)
    active_ticks = 0
    multi_substep_ticks = 0
    for k, obs in enumerate(_recorded(dim, n_obstacles, seed, t_c_s), start=1):
        t = k * DT_S
        a = new.step(t, obs)
        b = ref.step(t, obs)
        where = f"tick {k} (t={t:.2f} s)"
        assert np.max(np.abs(a.centre_m - b.centre_m)) <= TOL_M, where
        assert abs(a.radius_m - b.radius_m) <= TOL_M, where
        assert np.max(np.abs(a.centre_velocity_mps - b.centre_velocity_mps)) <= TOL_M / DT_S, where
        assert a.phase == b.phase and a.active_obstacles == b.active_obstacles, where
        for name in _FLAGS:
            assert getattr(a.certificate, name) == getattr(b.certificate, name), (where, name)
        assert a.certificate.substeps == b.certificate.substeps, where
        assert len(_FLAGS) >= 7
        ca, cb = a.certificate.centre_margin_m, b.certificate.centre_margin_m
        assert (math.isinf(ca) and ca == cb) or abs(ca - cb) <= TOL_M, where
        active_ticks += a.active_obstacles > 0
        multi_substep_ticks += a.certificate.substeps > 1
    # the scenes must actually exercise the active path (else this test could not fail)
    assert active_ticks >= TICKS // 10
    if kind == "paper":
        assert multi_substep_ticks >= TICKS // 10
