"""The stiffness cap on the tube's sub-step (T15, docs/tube.md).

Near an obstacle the repulsion of eq. (6), m_j = (σ − o_j)/gap_j³, is stiff: one explicit
Euler step per tick overshoots the balance of the terms and σ̇ reverses tick after tick (a
chatter the vehicle cannot follow). With ``stiffness_step_factor`` c > 0 a sub-step is at
most c/L long, L a bound on the Jacobian norm of the avoidance sum (tube_dynamics._active);
where the sub-step budget cannot get there, the avoidance velocity is scaled so that
h·L_eff = c.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from stt_offboard.core import tube_kernel as tk
from stt_offboard.core.profiles import VEHICLE_TUBE
from stt_offboard.core.tube import SpatiotemporalTube
from stt_offboard.core.tube_dynamics import _active
from stt_offboard.core.tube_geometry import _pass
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask, TubeParams

DT_S = 0.02
# A channel: two static obstacles either side of the x axis, the centre starting in it a
# little off the axis, the goal straight through. The balance of the two repulsions is the
# axis, and they are stiff there (gap 0.25 m).
CHANNEL = ObstacleSet(
    t_s=0.0, ids=np.array([1, 2]), centres_m=np.array([[2.0, 0.6], [2.0, -0.6]]),
    velocities_mps=np.zeros((2, 2)), radii_m=np.array([0.25, 0.25]),
    radius_rates_mps=np.zeros(2),
)
TASK = ReachAvoidTask(start_m=(2.0, 0.08), target_m=(6.0, 0.0), start_radius_m=1.0,
                      target_radius_m=1.0, t_c_s=12.0)


def _params(factor: float) -> TubeParams:
    return replace(VEHICLE_TUBE, stiffness_step_factor=factor, centre_accel_max_mps2=None,
                   tangent_relative_weight=0.0)


def _fly_channel(factor: float, ticks: int = 60) -> tuple[np.ndarray, np.ndarray, list[int]]:
    tube = SpatiotemporalTube(TASK, _params(factor))
    vy, y, subs = [], [], []
    for k in range(1, ticks + 1):
        s = tube.step(k * DT_S, replace(CHANNEL, t_s=k * DT_S))
        assert s.certificate.tube_clear and s.certificate.centre_margin_ok
        vy.append(float(s.centre_velocity_mps[1]))
        y.append(float(s.centre_m[1]))
        subs.append(s.certificate.substeps)
    return np.array(vy), np.array(y), subs


def _reversals(v: np.ndarray, floor_mps: float = 0.1) -> int:
    """Sign changes of a tick velocity between ticks where both are above ``floor_mps``."""
    big = np.abs(v) > floor_mps
    flips = np.sign(v[1:]) * np.sign(v[:-1]) < 0
    return int(np.sum(flips & big[1:] & big[:-1]))


def test_explicit_euler_chatters_in_a_stiff_channel() -> None:
    """The defect T15 removes, shown on the old integration (c = 0): σ̇_y reverses across
    the channel's axis tick after tick, at up to ~40 m/s² of tick-to-tick change."""
    vy, _, subs = _fly_channel(0.0)
    assert _reversals(vy[2:]) >= 3
    assert float(np.max(np.abs(np.diff(vy[2:])))) / DT_S > 20.0
    assert max(subs) == 1  # the gap rule alone sees nothing to sub-step


def test_the_cap_settles_the_centre_on_the_balance_without_reversals() -> None:
    vy, y, subs = _fly_channel(1.0)
    assert _reversals(vy) == 0
    # |y| shrinks monotonically to the axis (no overshoot) and stays there
    assert np.all(np.diff(np.abs(y)) <= 1e-12)
    assert abs(y[-1]) < 1e-6
    assert max(subs) > 1  # it did sub-step
    assert max(subs) <= VEHICLE_TUBE.max_substeps // 4  # at most a quarter of the budget


def test_both_reach_the_same_place_along_the_channel() -> None:
    """The cap changes how eq. (6) is integrated, not where it goes: the centre's progress
    along the channel agrees to a few cm after 1.2 s."""
    tube_a = SpatiotemporalTube(TASK, _params(0.0))
    tube_b = SpatiotemporalTube(TASK, _params(1.0))
    for k in range(1, 61):
        obs = replace(CHANNEL, t_s=k * DT_S)
        a, b = tube_a.step(k * DT_S, obs), tube_b.step(k * DT_S, obs)
    assert abs(a.centre_m[0] - b.centre_m[0]) < 0.05


def _avoidance(sigma: np.ndarray, obs: ObstacleSet, task: ReachAvoidTask, params: TubeParams
               ) -> tuple[np.ndarray, float]:
    """The kernel's avoidance velocity Σ_j θ_j (k2 m_j + k3 v_j) at ``sigma`` (no side memory)
    and its stiffness bound L (tube_dynamics._active, after tube_geometry._pass, its distance
    pass)."""
    prm = tk.param_vector(params, task.t_c_s)
    inflate = float(prm[tk.P_INFLATE])
    r0, n = obs.radii_m, sigma.shape[0]
    diff, dist, dhat, dmin = _pass(sigma, 0.0, obs.t_s, obs.centres_m, obs.velocities_mps,
                                   r0, obs.radius_rates_mps, r0 + inflate, False, inflate)
    goal = np.array(task.target_m) - sigma
    out = _active(sigma, goal, diff, dist, dhat, dmin, obs.ids, obs.velocities_mps,
                  np.zeros(0, dtype=np.int64), np.zeros((0, n)), prm)
    assert out[0] == obs.count  # every obstacle active
    return out[4], float(out[7])


@pytest.mark.parametrize("seed", range(6))
def test_stiffness_bounds_the_jacobian_of_the_avoidance_sum(seed: int) -> None:
    """The kernel's L ≥ the spectral norm of the finite-difference Jacobian of its
    Σ_j θ_j (k2 m_j + k3 v_j) (goal-projection tangents, no side memory) at random centres
    near 1-4 obstacles."""
    rng = np.random.default_rng(seed)
    params = replace(VEHICLE_TUBE, tangent_relative_weight=0.0)
    task = ReachAvoidTask(start_m=(0.0, 0.0, 0.0), target_m=(9.0, 9.0, 9.0),
                          start_radius_m=1.0, target_radius_m=1.0, t_c_s=20.0)
    checked = 0
    for _ in range(40):
        m = int(rng.integers(1, 5))
        sigma = rng.uniform(3.0, 6.0, size=3)
        radii = rng.uniform(0.1, 0.4, size=m)
        dirs = rng.normal(size=(m, 3))
        dirs /= np.linalg.norm(dirs, axis=1)[:, None]
        # d̂ between 0.15 m and the activation distance: active, outside the ρ_min margin
        dhat = rng.uniform(params.rho_min_m + 0.05, params.activation_distance_m, size=m)
        centres = sigma + dirs * (dhat + radii)[:, None]
        obs = ObstacleSet(t_s=0.0, ids=np.arange(m), centres_m=centres,
                          velocities_mps=np.zeros((m, 3)), radii_m=radii,
                          radius_rates_mps=np.zeros(m))
        velocity, bound = _avoidance(sigma, obs, task, params)
        assert bound > 0.0
        eps = 1e-7
        jac = np.empty((3, 3))
        for i in range(3):
            e = np.zeros(3)
            e[i] = eps
            hi = _avoidance(sigma + e, obs, task, params)[0]
            lo = _avoidance(sigma - e, obs, task, params)[0]
            jac[:, i] = (hi - lo) / (2 * eps)
        assert velocity.shape == (3,)
        assert float(np.linalg.norm(jac, 2)) <= bound * (1.0 + 1e-6)
        checked += 1
    assert checked == 40


def test_factor_is_validated() -> None:
    with pytest.raises(ValueError, match="stiffness_step_factor"):
        SpatiotemporalTube(TASK, replace(VEHICLE_TUBE, stiffness_step_factor=-1.0))
    with pytest.raises(ValueError, match="stiffness_step_factor"):
        SpatiotemporalTube(TASK, replace(VEHICLE_TUBE, stiffness_step_factor=float("nan")))


def test_paper_mode_and_flight_defaults() -> None:
    """Off by default in TubeParams (the integration as before T15); on in the flight
    defaults and in every simulator scenario."""
    from stt_offboard.sim.scenarios import TUBE_DEFAULTS

    assert TubeParams().stiffness_step_factor == 0.0
    assert VEHICLE_TUBE.stiffness_step_factor == 1.0
    assert TUBE_DEFAULTS.stiffness_step_factor == 1.0


def test_predictions_integrate_without_the_cap() -> None:
    """The look-ahead's rollouts (T14) leave the cap out (its cost per 0.2 s prediction
    step): from the same state, a tube with and one without the cap predict the same."""
    with_cap = SpatiotemporalTube(TASK, VEHICLE_TUBE)  # relative side choice on (T12)
    without = SpatiotemporalTube(TASK, replace(VEHICLE_TUBE, stiffness_step_factor=0.0))
    obs = replace(CHANNEL, t_s=0.0)
    labels = with_cap.side_labels()
    assert len(labels) == 3
    assert with_cap.rollouts(obs, labels, 2.0, 5, 0.2) == without.rollouts(
        obs, labels, 2.0, 5, 0.2)
    # while the tubes themselves, stepped once, differ (the cap is on in one)
    a = with_cap.step(DT_S, replace(CHANNEL, t_s=DT_S))
    b = without.step(DT_S, replace(CHANNEL, t_s=DT_S))
    assert a.certificate.substeps > b.certificate.substeps
