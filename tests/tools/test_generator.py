"""The shared scene generator, as the benchmark uses it: deterministic, honouring Assumption 3.1."""

from __future__ import annotations

import numpy as np
import pytest

from stt_offboard.sim.scenarios import TUBE_DEFAULTS, random_scenario
from tools.benchmark import env_obstacle_count


@pytest.mark.parametrize("dim", [2, 3])
def test_same_seed_same_scene(dim: int) -> None:
    a = random_scenario(seed=5, dim=dim, n_obstacles=20).obstacles
    b = random_scenario(seed=5, dim=dim, n_obstacles=20).obstacles
    c = random_scenario(seed=6, dim=dim, n_obstacles=20).obstacles
    for t in (0.0, 3.3, 16.0):
        np.testing.assert_array_equal(a.at(t).centres_m, b.at(t).centres_m)
        np.testing.assert_array_equal(a.at(t).radii_m, b.at(t).radii_m)
    assert not np.array_equal(a.at(0.0).centres_m, c.at(0.0).centres_m)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", range(6))
def test_start_clear_at_zero_and_target_clear_at_tc(dim: int, seed: int) -> None:
    sc = random_scenario(seed=seed, dim=dim, n_obstacles=env_obstacle_count(seed))
    task = sc.task
    rho_max = TUBE_DEFAULTS.rho_max_m
    at0 = sc.obstacles.at(0.0)
    atc = sc.obstacles.at(task.t_c_s)
    gap0 = np.linalg.norm(at0.centres_m - np.asarray(task.start_m), axis=1) - at0.radii_m
    gapc = np.linalg.norm(atc.centres_m - np.asarray(task.target_m), axis=1) - atc.radii_m
    assert gap0.min() > rho_max
    assert gapc.min() > rho_max
    speeds = np.linalg.norm(at0.velocities_mps, axis=1)
    assert speeds.max() <= 1.0 + 1e-12


def test_env_obstacle_count_in_paper_range() -> None:
    counts = [env_obstacle_count(s) for s in range(200)]
    assert min(counts) >= 5 and max(counts) <= 50
    assert len(set(counts)) > 20  # actually spread over the range
    assert counts == [env_obstacle_count(s) for s in range(200)]
