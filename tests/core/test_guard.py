"""The vehicle-level collision guard (deviation C7, core/guard.py).

What must hold: far from everything (or moving away) the command passes through unchanged; a
vehicle whose own controller ignores the obstacles is stopped short of a static obstacle, a
wall of the workspace, and escapes a slow chaser; the command stays within the vehicle limits;
the guard's one implementation (the kernel, compiled or plain Python) and the numpy oracle
(tests/core/_guard_reference.py) agree, and the hand-computed cases hold for both; bad
parameters name the field.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from _guard_reference import ReferenceGuard  # test-only numpy oracle

from stt_offboard.core._jit import HAVE_NUMBA
from stt_offboard.core.guard import CollisionGuard, warm_up
from stt_offboard.core.types import (
    GuardParams,
    ObstacleSet,
    ReachAvoidTask,
    VehicleLimits,
    Workspace,
)
from stt_offboard.sim.obstacles import ConstantVelocity, ObstacleField, ObstacleSpec
from stt_offboard.sim.runner import simulate
from stt_offboard.sim.scenarios import QUAD_LIMITS, ROBOT_LIMITS, paper_case_2d, paper_case_3d

# the hand-computed tests run on the guard and on the oracle (so a disagreement between them
# in test_kernel_matches_reference cannot be the oracle's fault unnoticed)
IMPLS = {"guard": CollisionGuard, "oracle": ReferenceGuard}


def _obstacles(centres: list[tuple[float, ...]], radii: list[float],
               velocities: list[tuple[float, ...]] | None = None,
               rates: list[float] | None = None) -> ObstacleSet:
    c = np.asarray(centres, float)
    m, dim = c.shape
    return ObstacleSet(
        t_s=0.0, ids=np.arange(m, dtype=np.int64), centres_m=c,
        velocities_mps=np.zeros((m, dim)) if velocities is None else np.asarray(velocities, float),
        radii_m=np.asarray(radii, float),
        radius_rates_mps=np.zeros(m) if rates is None else np.asarray(rates, float))


@pytest.mark.parametrize("impl", IMPLS)
def test_passes_through_when_nothing_is_near_or_closing(impl: str) -> None:
    g = IMPLS[impl](GuardParams(), QUAD_LIMITS, 2, 2, workspace=Workspace((0.0, 0.0), (9.0, 9.0)))
    obs = _obstacles([(6.0, 4.5)], [0.5])
    u = np.array([0.7, -1.3])
    # 4 m from the obstacle's surface, flying at it at 2.5 m/s: the envelope is far
    out = g.filter(u, np.array([1.5, 4.5]), np.array([2.5, 0.0]), obs)
    assert out.active_constraints == 0
    assert np.array_equal(out.command, u)
    assert out.min_gap_m == pytest.approx(1.5 - 0.0 - 0.05)  # the lower x face is nearest
    # 0.2 m from it but flying away at 2 m/s: nothing to do
    out = g.filter(u, np.array([5.3, 4.5]), np.array([-2.0, 0.0]), obs)
    assert out.active_constraints == 0 and np.array_equal(out.command, u)
    assert out.max_required_mps2 == 0.0


@pytest.mark.parametrize("impl", IMPLS)
def test_pushes_away_along_the_normal_when_the_envelope_is_violated(impl: str) -> None:
    p = GuardParams()
    g = IMPLS[impl](p, QUAD_LIMITS, 2, 2)
    obs = _obstacles([(5.0, 4.5)], [0.5])
    x, v = np.array([4.0, 4.5]), np.array([1.5, 0.0])  # gap 0.45 m, closing 1.5 m/s
    out = g.filter(np.array([0.0, 1.0]), x, v, obs)
    gap = 0.5 - p.margin_m
    need = 1.5**2 / (2 * (gap - 1.5 * p.lag_s))  # the command (0, 1) has no part toward it
    assert p.trigger_fraction * p.brake_accel_mps2 < need < p.brake_accel_mps2
    assert out.max_required_mps2 == pytest.approx(need)
    assert out.active_constraints == 1
    # the normal points from the obstacle to the vehicle (−x): its component is raised to need
    assert out.command[0] == pytest.approx(-need)
    assert out.command[1] == pytest.approx(1.0)  # the tangential part is kept (within limits)
    # a command accelerating at the obstacle asks for more: the lag passes with it acting
    toward = 2.0
    after, gap_after = 1.5 + toward * p.lag_s, gap - 1.5 * p.lag_s - 0.5 * toward * p.lag_s**2
    out = g.filter(np.array([toward, 1.0]), x, v, obs)
    assert out.max_required_mps2 == pytest.approx(after**2 / (2 * gap_after))
    # closing at 2 m/s: need > a_b; the limit keeps the braking and drops the tangential part
    out = g.filter(np.array([1.0, 1.0]), x, np.array([2.0, 0.0]), obs)
    assert out.max_required_mps2 > p.brake_accel_mps2 == QUAD_LIMITS.accel_max_xy_mps2
    np.testing.assert_allclose(out.command, [-p.brake_accel_mps2, 0.0], atol=1e-12)
    # the limit shortens only the tangential part when braking leaves room
    out = g.filter(np.array([0.0, 4.9]), x, v, obs)
    assert out.command[0] == pytest.approx(-need)
    assert np.hypot(*out.command) == pytest.approx(QUAD_LIMITS.accel_max_xy_mps2)
    assert 0.0 < out.command[1] < 4.9


def _blind_method(guard: GuardParams | None, target: tuple[float, ...], limits: VehicleLimits,
                  order: int, workspace: Workspace | None):
    """A controller that flies at the target and ignores every obstacle, behind the guard."""

    class Blind:
        name = "blind"

        def reset(self, task, position_m, velocity_mps):  # type: ignore[no-untyped-def]
            dim = task.dim
            self.g = None if guard is None else CollisionGuard(
                guard, limits, dim, order, workspace=workspace)  # type: ignore[arg-type]
            self.active_ticks = 0

        def step(self, t_s, x, v, obstacles):  # type: ignore[no-untyped-def]
            err = np.asarray(target) - x
            n = np.linalg.norm(err)
            v_ref = err if n <= 2.0 else err * 2.0 / n  # ≤ 2 m/s, like the funnel's r₂
            if order == 1:
                u = v_ref
            else:
                u = 4.0 * (v_ref - v)
                n = np.linalg.norm(u)
                u = u if n <= 5.0 else u * 5.0 / n
            if self.g is None:
                return u
            out = self.g.filter(u, x, v, obstacles)
            self.active_ticks += out.active_constraints > 0
            return out.command

    return Blind()


def _scene(dim: int, vehicle: str, specs: list[ObstacleSpec], start: tuple[float, ...],
           target: tuple[float, ...]):
    base = (paper_case_3d() if dim == 3 else paper_case_2d()).with_vehicle(vehicle)  # type: ignore[arg-type]
    task = ReachAvoidTask(start_m=start, start_radius_m=0.5, target_m=target,
                          target_radius_m=0.5, t_c_s=8.0)
    cfg = replace(base.sim_config, disturbed=False, accel_bias_mps2=None,
                  position_noise_std_m=0.0, velocity_noise_std_mps=0.0)
    return replace(base, name="guard", task=task, obstacles=ObstacleField(specs, dim),
                   sim_config=cfg)


@pytest.mark.parametrize(("dim", "vehicle"), [(2, "second_order"), (3, "second_order"),
                                              (2, "first_order")])
def test_blind_vehicle_is_stopped_short_of_a_static_obstacle(dim: int, vehicle: str) -> None:
    rest = (4.0,) * (dim - 2)
    start, target = (1.0, 4.0, *rest), (8.0, 4.0, *rest)
    spec = ObstacleSpec(ConstantVelocity((4.5, 4.0, *rest), (0.0,) * dim), radius_m=0.6)
    sc = _scene(dim, vehicle, [spec], start, target)
    order = 2 if vehicle == "second_order" else 1
    limits = QUAD_LIMITS if order == 2 else ROBOT_LIMITS
    blind = simulate(sc, _blind_method(None, target, limits, order, None))
    assert blind.collided  # the scene is a real test: without the guard it hits
    m = _blind_method(GuardParams(), target, limits, order, None)
    guarded = simulate(sc, m)
    assert not guarded.collided
    assert 0.0 < guarded.min_clearance_m < 0.3  # it came close: the guard acts late, not early
    assert m.active_ticks > 0


def test_blind_quad_stops_at_the_workspace_face_and_escapes_a_chaser() -> None:
    ws = Workspace((0.0, 0.0), (9.0, 9.0))
    target = (12.0, 4.5)  # outside X: a blind controller flies through the face
    sc = _scene(2, "second_order", [], (2.0, 4.5), target)
    m = _blind_method(GuardParams(), target, QUAD_LIMITS, 2, ws)
    res = simulate(sc, m)
    assert res.position_m[:, 0].max() < 9.0  # never through the face x = 9
    assert res.position_m[:, 0].max() > 8.5  # but it got close (the target pulls it there)
    # a 1 m/s obstacle chasing a quad that holds its position: the guard backs it off, ahead
    # of the obstacle (no workspace here: the chaser would pin it against a face)
    chaser = ObstacleSpec(ConstantVelocity((2.0, 4.5), (1.0, 0.0)), radius_m=0.4)
    sc = _scene(2, "second_order", [chaser], (3.5, 4.5), (3.5, 4.5))
    assert simulate(sc, _blind_method(None, (3.5, 4.5), QUAD_LIMITS, 2, None)).collided
    res = simulate(sc, _blind_method(GuardParams(), (3.5, 4.5), QUAD_LIMITS, 2, None))
    assert not res.collided
    assert res.position_m[-1, 0] > 3.5 + 5.0  # pushed ahead of the chaser the whole way


@pytest.mark.parametrize("impl", IMPLS)
def test_order1_caps_the_commanded_closing_speed(impl: str) -> None:
    p = GuardParams()
    g = IMPLS[impl](p, ROBOT_LIMITS, 2, 1)
    obs = _obstacles([(5.0, 4.5)], [0.5], velocities=[(-0.5, 0.0)])
    x = np.array([4.3, 4.5])  # gap 0.2 − margin
    out = g.filter(np.array([2.0, 0.5]), x, np.zeros(2), obs)
    gap = 0.2 - p.margin_m
    # closing speed of the command relative to the obstacle: u_x − w_x ≤ gap / t_h
    assert out.command[0] - (-0.5) == pytest.approx(gap / p.contact_time_s)
    assert out.command[1] == pytest.approx(0.5)
    assert out.active_constraints == 1


@pytest.mark.parametrize("impl", IMPLS)
def test_3d_command_stays_within_up_down_limits(impl: str) -> None:
    g = IMPLS[impl](GuardParams(brake_accel_mps2=8.0), QUAD_LIMITS, 3, 2)
    # an obstacle right below, the vehicle falling onto it fast (NED: +z is down)
    obs = _obstacles([(4.0, 4.0, 5.0)], [0.5])
    out = g.filter(np.array([0.0, 0.0, 2.0]), np.array([4.0, 4.0, 4.3]),
                   np.array([0.0, 0.0, 2.0]), obs)
    assert out.active_constraints == 1
    assert out.command[2] == pytest.approx(-QUAD_LIMITS.accel_max_up_mps2)  # full climb


@pytest.mark.parametrize("impl", IMPLS)
def test_finite_at_an_obstacle_centre_and_without_obstacles(impl: str) -> None:
    g = IMPLS[impl](GuardParams(), QUAD_LIMITS, 2, 2)
    out = g.filter(np.zeros(2), np.array([5.0, 5.0]), np.array([0.0, 1.0]),
                   _obstacles([(5.0, 5.0)], [0.5]))
    assert np.all(np.isfinite(out.command)) and out.min_gap_m < 0.0
    out = g.filter(np.ones(2), np.ones(2), np.ones(2), ObstacleSet.empty(2))
    assert out.active_constraints == 0 and math.isinf(out.min_gap_m)
    assert np.array_equal(out.command, np.ones(2))


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("with_ws", [False, True])
def test_kernel_matches_reference(dim: int, order: int, with_ws: bool) -> None:
    rng = np.random.default_rng([dim, order, with_ws])
    ws = Workspace((0.0,) * dim, (9.0,) * dim) if with_ws else None
    limits = QUAD_LIMITS if order == 2 else ROBOT_LIMITS
    params = GuardParams(trigger_fraction=0.3)
    ref = ReferenceGuard(params, limits, dim, order, workspace=ws,  # type: ignore[arg-type]
                         vehicle_radius_m=0.1)
    jit = CollisionGuard(params, limits, dim, order, workspace=ws,  # type: ignore[arg-type]
                         vehicle_radius_m=0.1)
    acted = 0
    for _ in range(1000):
        m = int(rng.integers(0, 30))
        obs = ObstacleSet(0.0, np.arange(m, dtype=np.int64), rng.uniform(0, 9, (m, dim)),
                          rng.uniform(-1, 1, (m, dim)), rng.uniform(0.3, 1.5, m),
                          rng.uniform(-0.1, 0.1, m))
        x, v = rng.uniform(0, 9, dim), rng.uniform(-2.5, 2.5, dim)
        u = rng.uniform(-4, 4, dim)
        a, b = ref.filter(u, x, v, obs), jit.filter(u, x, v, obs)
        assert a.active_constraints == b.active_constraints
        np.testing.assert_allclose(b.command, a.command, rtol=1e-12, atol=1e-12)
        assert b.min_gap_m == pytest.approx(a.min_gap_m, rel=1e-12, abs=1e-12)
        assert b.max_required_mps2 == pytest.approx(a.max_required_mps2, rel=1e-12)
        acted += a.active_constraints > 0
    assert acted > 60  # the comparison covered the guard acting, not only pass-through


@pytest.mark.parametrize(("field", "value"), [
    ("brake_accel_mps2", 0.0), ("brake_accel_mps2", math.nan), ("lag_s", -0.1),
    ("trigger_fraction", 1.5), ("margin_m", -1.0), ("contact_time_s", 0.0),
    ("range_m", math.inf)])
def test_bad_parameters_name_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"GuardParams.{field}"):
        CollisionGuard(replace(GuardParams(), **{field: value}), QUAD_LIMITS, 2, 2)


def test_bad_shapes_are_rejected() -> None:
    with pytest.raises(ValueError, match="dim"):
        CollisionGuard(GuardParams(), QUAD_LIMITS, 4, 2)
    with pytest.raises(ValueError, match="order"):
        CollisionGuard(GuardParams(), QUAD_LIMITS, 2, 3)  # type: ignore[arg-type]
    for bad_radius in (-0.1, math.nan):
        with pytest.raises(ValueError, match="vehicle_radius_m"):
            CollisionGuard(GuardParams(), QUAD_LIMITS, 2, 2, vehicle_radius_m=bad_radius)
    with pytest.raises(ValueError, match="workspace"):
        CollisionGuard(GuardParams(), QUAD_LIMITS, 2, 2,
                       workspace=Workspace((0.0,) * 3, (1.0,) * 3))
    g = CollisionGuard(GuardParams(), QUAD_LIMITS, 2, 2)
    with pytest.raises(ValueError, match=r"\(2,\)"):
        g.filter(np.zeros(3), np.zeros(2), np.zeros(2), ObstacleSet.empty(2))


def test_warm_up_runs() -> None:
    """warm_up compiles (or loads from the cache) the one specialisation and freezes the
    dispatcher: the same guard outputs before and after, equal to the numpy oracle's, a
    second call changes nothing, and no later call compiles another signature."""
    from stt_offboard.core import guard as guard_mod

    obs = _obstacles([(5.0, 4.5), (3.0, 3.0)], [0.5, 0.4], velocities=[(-0.5, 0.0), (0.2, 0.1)])
    x, v, u = np.array([4.0, 4.5]), np.array([1.5, 0.0]), np.array([0.5, 1.0])

    def outputs() -> list[tuple[list[float], int, float, float]]:
        out = []
        for make in (ReferenceGuard, CollisionGuard):
            g = make(GuardParams(), QUAD_LIMITS, 2, 2)
            r = g.filter(u, x, v, obs)
            out.append((r.command.tolist(), r.active_constraints, r.min_gap_m, r.max_required_mps2))
        return out

    before = outputs()
    warm_up()
    kern = guard_mod._guard_kernel
    if HAVE_NUMBA:
        sigs = list(kern.signatures)
        assert len(sigs) >= 1 and not kern._can_compile  # frozen: no compiling in the loop
    warm_up()  # idempotent
    after = outputs()
    assert after == before  # bit for bit
    assert before[0][1] == 1  # the scene is not trivial: one constraint acts
    np.testing.assert_allclose(before[1][0], before[0][0], rtol=1e-12, atol=1e-12)
    assert before[1][1:] == pytest.approx(before[0][1:], rel=1e-12)
    if HAVE_NUMBA:
        g = CollisionGuard(GuardParams(), QUAD_LIMITS, 2, 2)
        g.filter(list(u), x.astype(np.float32), v, obs)  # converted, not compiled
        assert list(kern.signatures) == sigs


def test_other_input_types_are_converted_not_compiled() -> None:
    """Lists, float32, strided and read-only arrays give the float64 result (on the compiled
    path through the converting branch: the dispatcher is frozen after warm-up)."""
    g = CollisionGuard(GuardParams(), QUAD_LIMITS, 2, 2,
                       workspace=Workspace((0.0, 0.0), (9.0, 9.0)))
    obs = _obstacles([(5.0, 4.5), (3.0, 3.0)], [0.5, 0.4], velocities=[(-0.5, 0.0), (0.2, 0.1)])
    x, v, u = np.array([4.0, 4.5]), np.array([1.5, 0.0]), np.array([0.5, 1.0])
    want = g.filter(u, x, v, obs)
    assert want.active_constraints == 1
    wide = np.zeros((2, 4))
    wide[:, ::2] = obs.centres_m
    ro = obs.radii_m.copy()
    ro.flags.writeable = False
    odd = ObstacleSet(0.0, obs.ids, wide[:, ::2], obs.velocities_mps.astype(np.float32), ro,
                      obs.radius_rates_mps)
    for args in ((list(u), list(x), list(v), obs), (u.astype(np.float32), x, v, obs),
                 (u, x, v, odd)):
        got = g.filter(*args)
        np.testing.assert_allclose(got.command, want.command, rtol=1e-6)
        assert got.active_constraints == want.active_constraints
    with pytest.raises(ValueError, match="obstacle"):
        g.filter(u, x, v, replace(obs, radii_m=np.ones(3)))
