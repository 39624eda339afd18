"""Wall reflections for the look-ahead's predictions (deviation T17; core/wall_images.py).

Tested: a twin's constant-velocity prediction is the simulator's bouncing obstacle after the
bounce; before it the twin is never nearer than the obstacle to any point inside the box;
only obstacles inside the box, moving toward a face and meeting it within the horizon get
one; ids never collide; bad input is named; the kernel (compiled, and its source uncompiled:
what runs without numba) returns the numpy oracle's arrays (tests/core/_wall_images_reference.py)
to the bit; the selector flies its rollouts against the twins only when
``wall_images`` is set and the task has a workspace.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from _plain_kernel import uncompiled
from _wall_images_reference import with_wall_images_reference  # test-only numpy oracle

from stt_offboard.core import wall_images
from stt_offboard.core.lookahead import LookaheadParams, SideSelector, validate_lookahead
from stt_offboard.core.profiles import VEHICLE_TUBE
from stt_offboard.core.tube import SpatiotemporalTube
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask, Workspace
from stt_offboard.core.wall_images import IMAGE_ID_STRIDE, with_wall_images
from stt_offboard.sim.obstacles import Bouncing, ObstacleField, ObstacleSpec

BOX = Workspace(lo_m=(0.0, 0.0), hi_m=(9.0, 9.0))
# the one implementation as it runs (compiled when numba imports), its source uncompiled
# (what STT_OFFBOARD_NO_NUMBA=1 runs), and the independent numpy oracle
IMPLEMENTATIONS = {"kernel": with_wall_images,
                   "plain": uncompiled(wall_images).with_wall_images,
                   "oracle": with_wall_images_reference}


def _set(centres, velocities, radii=None, ids=None) -> ObstacleSet:
    c = np.asarray(centres, dtype=float)
    m = c.shape[0]
    return ObstacleSet(t_s=0.0, ids=np.arange(m, dtype=np.int64) if ids is None else
                       np.asarray(ids, dtype=np.int64), centres_m=c,
                       velocities_mps=np.asarray(velocities, dtype=float),
                       radii_m=np.full(m, 0.3) if radii is None else np.asarray(radii, float),
                       radius_rates_mps=np.zeros(m))


def test_twin_predicts_the_bounce() -> None:
    """Past the bounce the simulator's obstacle is where the twin's straight line is."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        c = rng.uniform(0.5, 8.5, 2)
        v = rng.uniform(-1.0, 1.0, 2)
        horizon = 4.0
        field = ObstacleField([ObstacleSpec(Bouncing(tuple(c), tuple(v), BOX.lo_m, BOX.hi_m),
                                            radius_m=0.3)], 2)
        now = field.at(0.0)
        out = with_wall_images(now, BOX, horizon)
        for axis in range(2):
            wall = BOX.hi_m[axis] if v[axis] > 0 else BOX.lo_m[axis]
            t_hit = (wall - c[axis]) / v[axis] if abs(v[axis]) > 1e-6 else np.inf
            faces = (2 * axis + 1, 2 * axis + 2)
            twins = [k for k in range(1, out.count)
                     if (out.ids[k] - out.ids[0]) // IMAGE_ID_STRIDE in faces]
            if not t_hit < horizon:
                assert not twins
                continue
            assert len(twins) == 1
            k = twins[0]
            other = 1 - axis
            t_other = ((BOX.hi_m[other] if v[other] > 0 else BOX.lo_m[other]) - c[other]) / (
                v[other] if abs(v[other]) > 1e-6 else np.inf)
            for t in np.linspace(t_hit + 1e-3, horizon, 7):
                if t >= t_other or t >= t_hit + 9.0 / max(abs(v[axis]), 1e-6):
                    break  # a second bounce (the other axis, or this axis' far face)
                twin_now = out.centres_m[k] + t * out.velocities_mps[k]
                np.testing.assert_allclose(twin_now, field.at(float(t)).centres_m[0], atol=1e-9)
            assert out.radii_m[k] == now.radii_m[0]


def test_twin_never_nearer_than_its_obstacle_inside_the_box() -> None:
    rng = np.random.default_rng(3)
    obs = _set(rng.uniform(0.0, 9.0, (40, 2)), rng.uniform(-1.0, 1.0, (40, 2)))
    out = with_wall_images(obs, BOX, 9.0)
    assert out.count > obs.count
    points = rng.uniform(0.0, 9.0, (500, 2))
    for k in range(obs.count, out.count):
        j = int(np.flatnonzero(obs.ids == out.ids[k] % IMAGE_ID_STRIDE)[0])
        d_twin = np.linalg.norm(points - out.centres_m[k], axis=1)
        d_obs = np.linalg.norm(points - obs.centres_m[j], axis=1)
        assert np.all(d_twin >= d_obs - 1e-12)


@pytest.mark.parametrize("impl", IMPLEMENTATIONS)
def test_which_obstacles_get_a_twin(impl: str) -> None:
    images = IMPLEMENTATIONS[impl]
    obs = _set(
        [[8.0, 4.5],   # toward x = 9, meets it in 1 s: twin
         [8.0, 4.5],   # away from x = 9, toward x = 0 in 8 s: none at 4 s
         [5.0, 4.5],   # toward x = 9 in 4.0 s + : none
         [9.5, 4.5],   # outside the box, moving out: none (would mirror inward)
         [4.5, 0.5],   # toward y = 0 in 1 s: twin
         [4.5, 4.5],   # still: none
         [np.nan, np.nan]],  # NaN: none
        [[1.0, 0.0], [-1.0, 0.0], [0.99, 0.0], [1.0, 0.0], [0.0, -0.5], [0.0, 0.0],
         [1.0, -1.0]])
    out = images(obs, BOX, 4.0)
    assert out.count == obs.count + 2
    np.testing.assert_array_equal(out.ids[:obs.count], obs.ids)
    assert out.ids[-2] == 0 + 2 * IMAGE_ID_STRIDE  # x's hi face: 2·0 + 1 + 1
    np.testing.assert_allclose(out.centres_m[-2], [10.0, 4.5])
    np.testing.assert_allclose(out.velocities_mps[-2], [-1.0, 0.0])
    assert out.ids[-1] == 4 + 3 * IMAGE_ID_STRIDE  # y's lo face: 2·1 + 1
    np.testing.assert_allclose(out.centres_m[-1], [4.5, -0.5])
    np.testing.assert_allclose(out.velocities_mps[-1], [0.0, 0.5])
    # nothing reaches a face: the very same object back (no allocation on quiet ticks)
    quiet = _set([[4.5, 4.5]], [[0.1, 0.1]])
    assert images(quiet, BOX, 4.0) is quiet
    empty = ObstacleSet.empty(2)
    assert images(empty, BOX, 4.0) is empty


@pytest.mark.parametrize("impl", ["kernel", "plain"])
def test_kernel_returns_the_oracles_arrays_to_the_bit(impl: str) -> None:
    """2000 random sets, 2D and 3D, inside and outside the box, NaN rows, still obstacles,
    radius rates, horizons 0 to 20 s: the same twins, in the same order, the same bits."""
    images = IMPLEMENTATIONS[impl]
    rng = np.random.default_rng(11)
    for trial in range(2000):
        dim = 2 + trial % 2
        box = Workspace(lo_m=(0.0,) * dim, hi_m=(9.0,) * dim)
        m = int(rng.integers(0, 20))
        c = rng.uniform(-1.0, 10.0, (m, dim))
        v = rng.uniform(-1.0, 1.0, (m, dim))
        if m and trial % 7 == 0:
            c[0, 0] = np.nan
        if m and trial % 5 == 0:
            v[-1] = 0.0
        obs = ObstacleSet(t_s=0.0, ids=rng.integers(0, 1000, m), centres_m=c, velocities_mps=v,
                          radii_m=rng.uniform(0.1, 0.5, m),
                          radius_rates_mps=rng.uniform(-0.1, 0.1, m))
        horizon = float(rng.choice([0.0, 1.0, 4.0, 20.0]))
        ref = with_wall_images_reference(obs, box, horizon)
        out = images(obs, box, horizon)
        assert (out is obs) == (ref is obs)
        for name in ("ids", "centres_m", "velocities_mps", "radii_m", "radius_rates_mps"):
            a, b = getattr(ref, name), getattr(out, name)
            assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), (trial, name)
        assert out.t_s == ref.t_s


@pytest.mark.parametrize("impl", ["kernel", "plain"])
def test_bad_input_is_named(impl: str) -> None:
    images = IMPLEMENTATIONS[impl]
    obs = _set([[8.0, 4.5]], [[1.0, 0.0]])
    with pytest.raises(ValueError, match="horizon_s"):
        images(obs, BOX, float("nan"))
    with pytest.raises(ValueError, match="horizon_s"):
        images(obs, BOX, -1.0)
    with pytest.raises(ValueError, match=r"ids must be in \[0, 2\*\*40\), got \[1099511627776\]"):
        images(_set([[8.0, 4.5]], [[1.0, 0.0]], ids=[IMAGE_ID_STRIDE]), BOX, 4.0)
    # arrays that disagree in shape (a set not built by ObstacleSet.validated): named, and
    # never read out of bounds by the kernel
    with pytest.raises(ValueError, match="shapes disagree"):
        images(replace(obs, radii_m=np.zeros(3)), BOX, 4.0)
    with pytest.raises(ValueError, match="shapes disagree"):
        images(obs, Workspace(lo_m=(0.0,) * 3, hi_m=(9.0,) * 3), 4.0)
    with pytest.raises(ValueError, match="wall_images"):
        validate_lookahead(LookaheadParams(wall_images=1))  # type: ignore[arg-type]


@pytest.mark.parametrize("wall_images", [False, True])
@pytest.mark.parametrize("workspace", [None, BOX])
def test_selector_flies_against_the_twins_only_when_asked(
        monkeypatch: pytest.MonkeyPatch, wall_images: bool, workspace: Workspace | None) -> None:
    seen: list[ObstacleSet] = []
    real = SpatiotemporalTube.rollouts

    def spy(self, obstacles, *args, **kwargs):  # type: ignore[no-untyped-def]
        seen.append(obstacles)
        return real(self, obstacles, *args, **kwargs)

    monkeypatch.setattr(SpatiotemporalTube, "rollouts", spy)
    task = ReachAvoidTask(start_m=(1.0, 4.5), start_radius_m=1.0, target_m=(8.0, 4.5),
                          target_radius_m=1.0, t_c_s=12.0, workspace=workspace)
    tube = SpatiotemporalTube(task, replace(VEHICLE_TUBE, centre_accel_max_mps2=None))
    params = LookaheadParams(horizon_steps=10, step_s=0.2, wall_images=wall_images)
    selector = SideSelector(params)
    # one obstacle 0.5 m below the way, heading for y = 0 (twin at 1 s), one in the way
    obs = _set([[4.0, 0.5], [3.0, 4.5]], [[0.0, -0.5], [-0.5, 0.0]])
    for k in range(6):
        selector.before_step(tube, obs)
        tube.step(k * 0.02, obs)
    assert seen, "the selector never predicted"
    for predicted in seen:
        if wall_images and workspace is not None:
            assert predicted.count == 3
            assert predicted.ids[-1] == 0 + 3 * IMAGE_ID_STRIDE
            np.testing.assert_allclose(predicted.centres_m[-1], [4.0, -0.5])
        else:
            assert predicted is obs
