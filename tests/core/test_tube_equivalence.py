"""The optimised tube against a verbatim copy of the previous implementation.

tests/core/_tube_reference.py is tube.py as it was before the active-tick performance pass
(numpy n-vectors throughout). The pass changed floating-point rounding only (Python floats
for σ, σ̇, η; fused dot products; reused distances), never the math, so over recorded busy
scenes the centre and radius must agree to 1e-9 m and every certificate flag must agree.
The reference predates the workspace (T13): the scenes are flown without one (``_task``);
the workspace's own tests are in test_workspace.py. It also predates the stiffness cap on
the sub-step (T15), which changes the integration on purpose: these scenes run with it off
(``_params``); test_tube_stiffness.py tests the cap.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace

import numpy as np
import pytest
from _tube_reference import SpatiotemporalTube as ReferenceTube  # test-only copy

from stt_offboard.core.profiles import VEHICLE_TUBE
from stt_offboard.core.tube import (
    PAPER_PARAMS_2D,
    PAPER_PARAMS_3D,
    SpatiotemporalTube,
)
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask, TubeCertificate, TubeParams
from stt_offboard.sim.scenarios import Scenario, random_scenario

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


def _task(sc: Scenario) -> ReachAvoidTask:
    return replace(sc.task, workspace=None)


def _params(kind: str, dim: int) -> TubeParams:
    return replace(_params_t15(kind, dim), stiffness_step_factor=0.0)


def _params_t15(kind: str, dim: int) -> TubeParams:
    if kind == "vehicle":
        return VEHICLE_TUBE
    if kind == "vehicle_unlimited":
        return replace(VEHICLE_TUBE, centre_accel_max_mps2=None)
    if kind == "vehicle_inflated":
        return replace(VEHICLE_TUBE, vehicle_radius_m=0.15)
    if kind == "paper_moderate":  # eqs. (6)-(9) literally, gains that do not jump to η
        return replace(PAPER_PARAMS_2D if dim == 2 else PAPER_PARAMS_3D, k1=0.25, k2=1.0,
                       k3=1.5)
    return PAPER_PARAMS_2D if dim == 2 else PAPER_PARAMS_3D  # Table I: stiff, many sub-steps


# Seeds chosen so every scene has ≥ 20 active ticks. Paper mode with Table I gains is not
# here: it is ill-conditioned (see test_paper_table_gains_are_ill_conditioned below).
SCENES = [
    (dim, n, 15, t_c, kind)
    for dim in (2, 3)
    for n in (10, 30, 50)
    for t_c, kind in ((4.0, "vehicle"), (3.0, "vehicle_unlimited"), (4.0, "vehicle_inflated"),
                      (4.0, "paper_moderate"))
]


def test_compares_every_certificate_flag() -> None:
    assert {"tube_clear", "radius_positive", "centre_margin_ok", "fallback_step",
            "accel_limit_overridden"} <= set(_FLAGS)


@pytest.mark.parametrize(("dim", "n_obstacles", "seed", "t_c_s", "kind"), SCENES)
def test_matches_the_reference_over_busy_scenes(
    dim: int, n_obstacles: int, seed: int, t_c_s: float, kind: str
) -> None:
    sc = random_scenario(seed=seed, dim=dim, n_obstacles=n_obstacles, t_c_s=t_c_s)
    params = _params(kind, dim)
    new = SpatiotemporalTube(_task(sc), params)
    ref = ReferenceTube(_task(sc), params)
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
        ca, cb = a.certificate.centre_margin_m, b.certificate.centre_margin_m
        assert (math.isinf(ca) and ca == cb) or abs(ca - cb) <= TOL_M, where
        active_ticks += a.active_obstacles > 0
        multi_substep_ticks += a.certificate.substeps > 1
    # the scenes must actually exercise the active path (else this test could not fail)
    assert active_ticks >= TICKS // 10
    if kind == "paper_moderate" and dim == 2 and n_obstacles == 50:  # sub-steps there
        assert multi_substep_ticks > 0


@pytest.mark.parametrize(("dim", "seed"), [(2, 15), (3, 18)])
def test_paper_table_gains_are_ill_conditioned(dim: int, seed: int) -> None:
    """Why Table I is not in SCENES: with k2 = 600-1000 and m_j ~ 1/gap³ the *reference*
    moves its centre by > 1 cm when every obstacle centre moves by one ulp, so agreement to
    1e-9 m after a change of rounding is not a meaningful requirement there. What must hold
    instead is checked: every tick of the new tube certifies exact facts (its clearance and
    centre margin are the independently recomputed distances)."""
    n_obstacles = 30
    sc = random_scenario(seed=seed, dim=dim, n_obstacles=n_obstacles, t_c_s=4.0)
    params = _params("paper", dim)
    ref = ReferenceTube(_task(sc), params)
    ref_ulp = ReferenceTube(_task(sc), params)
    new = SpatiotemporalTube(_task(sc), params)
    spread = 0.0
    for k, obs in enumerate(_recorded(dim, n_obstacles, seed, 4.0), start=1):
        t = k * DT_S
        a = ref.step(t, obs)
        b = ref_ulp.step(t, replace(obs, centres_m=np.nextafter(obs.centres_m, 100.0)))
        spread = max(spread, float(np.max(np.abs(a.centre_m - b.centre_m))))
        s = new.step(t, obs)
        now = obs.extrapolated(t)
        dhat = (np.linalg.norm(s.centre_m - now.centres_m, axis=1) - now.radii_m)
        assert s.certificate.centre_margin_m == pytest.approx(
            float(dhat.min()) - params.rho_min_m, abs=1e-12)
        assert s.certificate.clearance_m == pytest.approx(
            float(dhat.min()) - s.radius_m, abs=1e-12)
        assert s.certificate.tube_clear == (s.radius_m <= float(dhat.min()))
    assert spread > 1e-2
