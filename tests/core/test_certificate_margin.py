"""The certificate's centre margin (Theorem 3.1's proof: min_j d̂_j − ρ_min > 0) pinned at the
boundary, on every path that builds a TubeCertificate.

A tolerance of even 1 mm in ``margin > 0`` went through the rest of the suite: nothing put the
centre exactly at the ρ_min margin. Here the centre sits still (start = target, so the exact
goal term is 0, and an activation distance below ρ_min, so no avoidance acts outside the
margin) and one static obstacle is placed so that the margin is exactly 0 or ±δ with δ well
below 1 mm. Every value is a dyadic rational, so d̂ − ρ_min is computed without rounding and
the expected sign is exact. Paths: ``sample()`` and ``step()`` of the tube (tube.py's two
certificate builders, after tube_kernel's tube_sample / tube_step), the tests' reference tube
and flight_stack.certify_all_obstacles.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from _tube_reference import SpatiotemporalTube as ReferenceTube

from stt_offboard.core.flight_stack import certify_all_obstacles
from stt_offboard.core.profiles import VEHICLE_TUBE
from stt_offboard.core.tube import SpatiotemporalTube
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask, TubeParams, TubeSample

RHO_MIN_M = 0.125  # 2^-3
OBSTACLE_RADIUS_M = 0.5
# margins: exactly 0, and ±2^-12 m (0.24 mm) and ±2^-20 m (~1 µm): all below the 1 mm a
# loosened check (margin > -1e-3) would let through
MARGINS_M = [0.0, 2.0**-12, -(2.0**-12), 2.0**-20, -(2.0**-20)]
PARAMS = dataclasses.replace(
    VEHICLE_TUBE, rho_min_m=RHO_MIN_M, activation_distance_m=2.0**-6,
    wall_activation_distance_m=2.0**-6, centre_accel_max_mps2=None)
START_M = (1.0, 2.0)
TASK = ReachAvoidTask(START_M, 1.0, START_M, 1.0, 4.0)  # start = target: σ does not move


def _obstacle(margin_m: float, t_s: float = 0.0) -> ObstacleSet:
    """One static ball on the +x side of the start with d̂ − ρ_min = ``margin_m`` exactly."""
    x = START_M[0] + (OBSTACLE_RADIUS_M + RHO_MIN_M + margin_m)
    return ObstacleSet(t_s, np.array([7], dtype=np.int64), np.array([[x, START_M[1]]]),
                       np.zeros((1, 2)), np.array([OBSTACLE_RADIUS_M]), np.zeros(1))


def _assert_margin(s: TubeSample, margin_m: float) -> None:
    cert = s.certificate
    assert s.centre_m.tolist() == list(START_M)  # the scene did what it was built for
    assert cert.centre_margin_m == margin_m  # exact: dyadic inputs
    assert cert.centre_margin_ok is (margin_m > 0.0), (margin_m, cert)
    if margin_m <= 0.0:
        assert not cert.ok
    else:
        # ρ ≤ d̂_min holds here too, so the margin is the only fact that could flip ok
        assert cert.tube_clear and cert.radius_positive and cert.ok, cert


def _params(margin_m: float) -> TubeParams:
    assert 0.0 < PARAMS.activation_distance_m < RHO_MIN_M - abs(margin_m)
    return PARAMS


@pytest.mark.parametrize("margin_m", MARGINS_M)
def test_sample_certifies_the_margin_exactly(margin_m: float) -> None:
    tube = SpatiotemporalTube(TASK, _params(margin_m))
    _assert_margin(tube.sample(_obstacle(margin_m)), margin_m)


@pytest.mark.parametrize("margin_m", MARGINS_M)
def test_step_certifies_the_margin_exactly(margin_m: float) -> None:
    """Several ticks (the first from t = 0, then the general sub-stepping path: inside or at
    the margin the gap rule floors the step; the fast path when the margin is positive)."""
    tube = SpatiotemporalTube(TASK, _params(margin_m))
    for k in range(1, 4):
        t_s = 0.02 * k
        s = tube.step(t_s, _obstacle(margin_m, t_s))
        assert s.t_s == t_s
        _assert_margin(s, margin_m)


@pytest.mark.parametrize("margin_m", MARGINS_M)
def test_reference_tube_certifies_the_margin_exactly(margin_m: float) -> None:
    """The oracle the kernels are compared with must not drift with them."""
    tube = ReferenceTube(TASK, _params(margin_m))
    _assert_margin(tube.sample(_obstacle(margin_m)), margin_m)
    _assert_margin(tube.step(0.02, _obstacle(margin_m, 0.02)), margin_m)


@pytest.mark.parametrize("margin_m", MARGINS_M)
def test_certify_all_obstacles_recomputes_the_margin_exactly(margin_m: float) -> None:
    """T18: the certificate against every obstacle (the tube saw a subset: here none)."""
    tube = SpatiotemporalTube(TASK, PARAMS)
    clear = tube.sample(ObstacleSet.empty(2))
    assert clear.certificate.ok and math.isinf(clear.certificate.centre_margin_m)
    fixed = certify_all_obstacles(clear, _obstacle(margin_m), PARAMS)
    cert = fixed.certificate
    assert cert.centre_margin_m == margin_m
    assert cert.centre_margin_ok is (margin_m > 0.0)
    if margin_m <= 0.0:
        assert not cert.ok
