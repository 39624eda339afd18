"""The compiled tube (kernel="numba", stt_offboard/core/tube_kernel.py) against the numpy
reference path (kernel="numpy") of the same SpatiotemporalTube.

1. one tick from random but identical states over random scenes (hypothesis): σ, ρ, σ̇, ρ̇,
   the certificate's numbers to 1e-9 (abs + rel), every flag, the sub-step and active
   counts and the next state (σ̇ state, fast-path flag, v_j memory) equal;
2. whole missions tick by tick (paper case studies through the simulator, random scenes
   with 5-50 obstacles in 2D and 3D, the order-2 quad);
3. the same errors with the same messages;
plus the kernel switch itself. The other tube test modules run on both kernels too
(tests/core/_tube_kernels.py).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stt_offboard.core import _jit
from stt_offboard.core import tube as tube_mod
from stt_offboard.core._jit import HAVE_NUMBA
from stt_offboard.core.profiles import VEHICLE_TUBE
from stt_offboard.core.tube import (
    PAPER_PARAMS_2D,
    PAPER_PARAMS_3D,
    SpatiotemporalTube,
)
from stt_offboard.core.types import (
    ObstacleSet,
    ReachAvoidTask,
    TubeCertificate,
    TubeParams,
    TubeSample,
    make_tube_sample,
)

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not importable")

TOL = 1e-9
_FLOATS = ("clearance_m", "centre_margin_m", "workspace_clearance_m")
_EXACT = tuple(f.name for f in dataclasses.fields(TubeCertificate) if f.name not in _FLOATS)

PARAMS: dict[str, TubeParams] = {
    "vehicle": VEHICLE_TUBE,  # centre acceleration limit 2 m/s²
    "vehicle_unlimited": dataclasses.replace(VEHICLE_TUBE, centre_accel_max_mps2=None),
    "vehicle_inflated": dataclasses.replace(VEHICLE_TUBE, vehicle_radius_m=0.15),
    "vehicle_tight": dataclasses.replace(VEHICLE_TUBE, max_substeps=3,
                                         centre_accel_max_mps2=0.5),
    "paper_moderate": dataclasses.replace(PAPER_PARAMS_3D, k1=0.25, k2=1.0, k3=1.5),
    "paper_2d_table": PAPER_PARAMS_2D,
    "paper_3d_table": PAPER_PARAMS_3D,
}


def _close(a: Any, b: Any, tol: float = TOL) -> bool:
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        return False
    same_inf = np.isinf(a) & (a == b)
    with np.errstate(invalid="ignore"):
        ok = same_inf | (np.abs(a - b) <= tol * (1.0 + np.abs(b)))
    return bool(ok.all())


def assert_samples_equal(a: TubeSample, b: TubeSample, where: str, tol: float = TOL,
                         rate_tol: float | None = None) -> None:
    """``a`` (numba) agrees with ``b`` (numpy): numbers to ``tol`` abs + rel (the tick rates
    σ̇, ρ̇ to ``rate_tol``, default ``tol``), the rest exactly."""
    rate_tol = tol if rate_tol is None else rate_tol
    assert a.t_s == b.t_s and a.phase == b.phase, where
    assert a.active_obstacles == b.active_obstacles, where
    assert _close(a.centre_m, b.centre_m, tol), (where, a.centre_m, b.centre_m)
    assert _close(a.centre_velocity_mps, b.centre_velocity_mps, rate_tol), (
        where, a.centre_velocity_mps, b.centre_velocity_mps)
    assert _close(a.radius_m, b.radius_m, tol), (where, a.radius_m, b.radius_m)
    assert _close(a.radius_rate_mps, b.radius_rate_mps, rate_tol), (
        where, a.radius_rate_mps, b.radius_rate_mps)
    for name in _FLOATS:
        x, y = getattr(a.certificate, name), getattr(b.certificate, name)
        assert _close(x, y, tol), (where, name, x, y)
    for name in _EXACT:
        x, y = getattr(a.certificate, name), getattr(b.certificate, name)
        assert x == y and type(x) is type(y), (where, name, x, y)


def _pair(task: ReachAvoidTask, params: TubeParams) -> tuple[SpatiotemporalTube,
                                                             SpatiotemporalTube]:
    fast = SpatiotemporalTube(task, params, kernel="numba")
    ref = SpatiotemporalTube(task, params, kernel="numpy")
    assert fast.kernel == "numba" and ref.kernel == "numpy"
    return fast, ref


# ---------------------------------------------------------------------------------------
# The switch
# ---------------------------------------------------------------------------------------


def test_kernel_choice() -> None:
    task = ReachAvoidTask((0.0, 0.0), 1.0, (5.0, 0.0), 1.0, 10.0)
    assert SpatiotemporalTube(task, VEHICLE_TUBE).kernel == "numba"  # auto, numba importable
    assert SpatiotemporalTube(task, VEHICLE_TUBE, kernel="auto").kernel == "numba"
    assert SpatiotemporalTube(task, VEHICLE_TUBE, kernel="numpy").kernel == "numpy"
    with pytest.raises(ValueError, match="kernel must be"):
        SpatiotemporalTube(task, VEHICLE_TUBE, kernel="cuda")  # type: ignore[arg-type]


def test_numba_kernel_without_numba_is_an_error(monkeypatch: pytest.MonkeyPatch) -> None:
    task = ReachAvoidTask((0.0, 0.0), 1.0, (5.0, 0.0), 1.0, 10.0)
    monkeypatch.setattr(_jit, "HAVE_NUMBA", False)  # resolve_kernel reads it
    with pytest.raises(ValueError, match="needs numba"):
        SpatiotemporalTube(task, VEHICLE_TUBE, kernel="numba")
    assert SpatiotemporalTube(task, VEHICLE_TUBE, kernel="auto").kernel == "numpy"


def test_fast_dataclass_builders_match_the_constructors() -> None:
    """tube.py builds TubeCertificate, types.make_tube_sample TubeSample (for the tube, the
    funnel's C6 filter and the target approach C8) through their slots: same objects."""
    for flags in range(32):
        c = tube_mod._certificate(0.3, 0.5, 0.1, 7, flags)
        ref = TubeCertificate(
            tube_clear=True, radius_positive=True, centre_margin_ok=True, clearance_m=0.5 - 0.3,
            centre_margin_m=0.5 - 0.1, substeps=7, substep_budget_exhausted=bool(flags & 1),
            speed_limited=bool(flags & 2), fallback_step=bool(flags & 4),
            accel_limited=bool(flags & 8), accel_limit_overridden=bool(flags & 16))
        assert c == ref and repr(c) == repr(ref)
    centre, vel = np.array([1.0, 2.0]), np.array([0.1, 0.0])
    s = make_tube_sample(1.5, centre, vel, 0.4, -0.2, "reach", 3, ref)
    s_ref = TubeSample(1.5, centre, vel, 0.4, -0.2, "reach", 3, ref)
    assert dataclasses.astuple(s)[0] == 1.5
    for f in dataclasses.fields(TubeSample):
        assert getattr(s, f.name) is getattr(s_ref, f.name), f.name
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.radius_m = 1.0  # type: ignore[misc]


# ---------------------------------------------------------------------------------------
# 1. One tick from identical random states
# ---------------------------------------------------------------------------------------


def _random_case(seed: int, dim: int, m: int, pname: str) -> tuple[
        ReachAvoidTask, TubeParams, dict[str, Any], float, ObstacleSet]:
    """A task, a random tube state, the next tick time and an obstacle report: obstacles
    near the centre's margin (some inside it), some moving, some with radius rates,
    duplicated / unsorted ids, a v_j memory that partly matches them."""
    rng = np.random.default_rng(seed)
    params = PARAMS[pname]
    start = rng.uniform(0.0, 10.0, dim)
    target = rng.uniform(0.0, 10.0, dim)
    if rng.uniform() < 0.05:
        target = start.copy()
    t_c = 16.0
    task = ReachAvoidTask(tuple(start), 1.0, tuple(target), 1.0, t_c)
    sigma = rng.uniform(-1.0, 11.0, dim)
    if rng.uniform() < 0.1:
        sigma = target + rng.normal(0.0, 1e-10, dim)  # goal direction degenerate
    kind = rng.uniform()
    if kind < 0.6:
        t0 = float(rng.uniform(0.0, t_c - 0.5))
    elif kind < 0.85:
        t0 = t_c - float(rng.choice([0.005, 0.01, 0.019, 0.2]))  # the tick may cross t_c
    else:
        t0 = t_c + float(rng.uniform(0.0, 2.0))
    dt = float(rng.choice([0.02, 0.02, 0.02, 0.013, 0.2, 1e-4]))
    t_s = t0 + dt
    vmax = params.centre_speed_max_mps if params.mode == "vehicle" else 3.0
    direction = rng.normal(size=dim)
    direction /= np.linalg.norm(direction)
    cvel = direction * rng.uniform(0.0, vmax)
    inflate = params.vehicle_radius_m if params.mode == "vehicle" else 0.0
    centres = rng.uniform(-1.0, 11.0, (m, dim))
    radii = rng.uniform(0.1, 0.6, m)
    near = rng.uniform(size=m) < 0.4
    for j in np.flatnonzero(near):  # at the centre's margin (± a few cm) or in activation
        u = rng.normal(size=dim)
        u /= np.linalg.norm(u)
        gap = float(rng.choice([rng.uniform(-0.05, 0.05), rng.uniform(0.0, 0.5),
                                rng.uniform(0.5, 2.0)]))
        centres[j] = sigma + u * (radii[j] + inflate + params.rho_min_m + gap)
    speeds = np.where(rng.uniform(size=m) < 0.5, 0.0, rng.uniform(0.0, 1.5, m))
    vdir = rng.normal(size=(m, dim))
    vdir /= np.linalg.norm(vdir, axis=1)[:, None]
    velocities = vdir * speeds[:, None]
    rates = np.where(rng.uniform(size=m) < 0.3, rng.uniform(-0.05, 0.05, m), 0.0)
    ids = rng.permutation(m).astype(np.int64) * 3 + 1
    if m > 2 and rng.uniform() < 0.2:
        ids[1] = ids[0]  # duplicated id
    t_obs = t_s + float(rng.uniform(-0.05, 0.05))
    obs = ObstacleSet(t_obs, ids, centres, velocities, radii, rates)
    # memory: some of these ids (sorted) plus strangers, rows unit but not ⟂ anything
    pool = np.concatenate([ids, rng.integers(0, 3 * m + 10, 3)])
    k = int(rng.integers(0, min(len(pool), 8) + 1))
    mem_ids = np.unique(rng.choice(pool, k, replace=False)).astype(np.int64) if k else \
        np.zeros(0, dtype=np.int64)
    mem_v = rng.normal(size=(mem_ids.shape[0], dim))
    if mem_v.shape[0]:
        mem_v /= np.linalg.norm(mem_v, axis=1)[:, None]
    state = {
        "sigma": sigma, "cvel": cvel, "t": t0, "near": bool(rng.uniform() < 0.5),
        "mem_ids": mem_ids, "mem_v": mem_v,
        "last_radius": None if rng.uniform() < 0.2 else float(rng.uniform(0.1, 0.9)),
        "velocity": rng.normal(size=dim), "radius_rate": float(rng.normal()),
    }
    return task, params, state, t_s, obs


ILL_CONDITIONED: list[float] = []  # ulp spreads of the ticks compared by conditioning


def _ulp_twins(task: ReachAvoidTask, params: TubeParams, state: dict[str, Any], t_s: float,
               obs: ObstacleSet) -> list[TubeSample]:
    """The numpy path's tick with every obstacle centre moved by one ulp (up, down)."""
    out = []
    for direction in (math.inf, -math.inf):
        twin = SpatiotemporalTube(task, params, kernel="numpy")
        twin._import_state(state)
        out.append(twin.step(t_s, dataclasses.replace(
            obs, centres_m=np.nextafter(obs.centres_m, direction))))
    return out


def _one_tick(seed: int, dim: int, m: int, pname: str) -> tuple[TubeSample, TubeSample]:
    task, params, state, t_s, obs = _random_case(seed, dim, m, pname)
    fast, ref = _pair(task, params)
    fast._import_state(state)
    ref._import_state(state)
    a = fast.step(t_s, obs)
    b = ref.step(t_s, obs)
    where = f"seed={seed} dim={dim} m={m} {pname}"
    # Conditioning: with a gap of millimetres m_j ~ 1/gap³ amplifies rounding (and Table I
    # gains k2 = 600-1000 more so, test_tube_equivalence.py), so a one-ulp change of the
    # input moves the numpy path's own result by far more than 1e-9. Only there the
    # kernels are compared to 10x that spread (flags: where the ulp twins agree on them),
    # with the kernel's certificate checked against exact distances.
    twins = _ulp_twins(task, params, state, t_s, obs) if m else []
    spread = max([0.0] + [max(float(np.max(np.abs(s.centre_m - b.centre_m))),
                              abs(s.radius_m - b.radius_m)) for s in twins])
    if spread > TOL / 10.0:
        ILL_CONDITIONED.append(spread)
        tol = 10.0 * spread + TOL
        assert float(np.max(np.abs(a.centre_m - b.centre_m))) <= tol, (where, spread)
        assert abs(a.radius_m - b.radius_m) <= tol, (where, spread)
        if all(s.certificate == b.certificate for s in twins if s.certificate.substeps):
            stable = [n for n in _EXACT
                      if all(getattr(s.certificate, n) == getattr(b.certificate, n)
                             for s in twins)]
            for name in stable:
                assert getattr(a.certificate, name) == getattr(b.certificate, name), (
                    where, name)
        now = obs.extrapolated(t_s)
        inflate = params.vehicle_radius_m if params.mode == "vehicle" else 0.0
        dhat = (np.linalg.norm(a.centre_m - now.centres_m, axis=1)
                - np.maximum(now.radii_m, 0.0) - inflate)
        assert a.certificate.centre_margin_m == pytest.approx(
            float(dhat.min()) - params.rho_min_m, rel=1e-9, abs=1e-9), where
        assert a.certificate.tube_clear == (a.radius_m <= a.certificate.centre_margin_m
                                            + params.rho_min_m), where
        return a, b
    assert_samples_equal(a, b, where)
    sa, sb = fast._export_state(), ref._export_state()
    assert sa["near"] == sb["near"] and sa["t"] == sb["t"], where
    assert _close(sa["cvel"], sb["cvel"]), where
    assert np.array_equal(sa["mem_ids"], sb["mem_ids"]), where
    assert _close(sa["mem_v"], sb["mem_v"]), where
    # and Γ at the new time without advancing
    assert_samples_equal(fast.sample(obs), ref.sample(obs), where + " sample")
    return a, b


@settings(max_examples=400, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), dim=st.sampled_from([2, 3]), m=st.integers(0, 60),
       pname=st.sampled_from(sorted(PARAMS)))
def test_one_tick_matches_the_numpy_path(seed: int, dim: int, m: int, pname: str) -> None:
    _one_tick(seed, dim, m, pname)


def test_one_tick_cases_exercise_every_branch() -> None:
    """The generator above reaches the paths a broken kernel would get wrong (else the
    equivalence could not fail there): sub-steps, exhausted budget, halving / last resort,
    speed and acceleration limits, overrides, the stay phase, active avoidance."""
    seen: dict[str, int] = dict.fromkeys(
        ("substeps>1", "exhausted", "fallback", "speed_limited", "accel_limited",
         "overridden", "stay", "active", "fast_path_no_obstacle_near"), 0)
    for seed in range(300):
        dim = 2 + seed % 2
        pname = sorted(PARAMS)[seed % len(PARAMS)]
        a, _ = _one_tick(seed, dim, (seed * 7) % 61, pname)
        c = a.certificate
        seen["substeps>1"] += c.substeps > 1
        seen["exhausted"] += c.substep_budget_exhausted
        seen["fallback"] += c.fallback_step
        seen["speed_limited"] += c.speed_limited
        seen["accel_limited"] += c.accel_limited
        seen["overridden"] += c.accel_limit_overridden
        seen["stay"] += a.phase == "stay"
        seen["active"] += a.active_obstacles > 0
        seen["fast_path_no_obstacle_near"] += a.active_obstacles == 0 and c.substeps == 1
    assert all(v > 0 for v in seen.values()), seen


# ---------------------------------------------------------------------------------------
# 2. Whole missions, tick by tick
# ---------------------------------------------------------------------------------------


MISSION_TOL = 1e-6  # floor of the mission tolerance
# The tolerance of a mission is the larger of MISSION_TOL and this multiple of the numpy path's
# own spread: the numpy path flown a second time with every obstacle centre moved by one ulp
# (running maximum over the ticks so far). With the relative side choice (T12, VEHICLE_TUBE)
# the tick velocity feeds back into v_j and some 2D missions amplify rounding further: seed
# 7000, 2D, 50 obstacles: numpy vs its one-ulp twin 1.6e-6 m, numba vs numpy 1.3e-6 m; seed
# 3: 1.1e-4 m vs 1e-12 m. Flags must still agree at every tick.
SPREAD_FACTOR = 10.0
# Once the one-ulp twin has drifted this far from the numpy path, the mission is chaotic
# there and the two kernels' discrete choices (sub-step counts, flags) may part like the
# twin's do: the comparison stops (at least MIN_COMPARED_TICKS must have been compared).
# One mission gets there: seed 7000, 2D, 50 obstacles, VEHICLE_TUBE (with the stiffness
# cap of T15) drifts past 1e-4 m at tick ~840 of 1000 (compared to that tick); every other
# mission here stays below 1e-13 m over all its ticks. The per-tick equality from
# identical states (section 1) covers the same code paths without any drift.
DIVERGED_M = 1e-4
MIN_COMPARED_TICKS = 250


def _fly_both(task: ReachAvoidTask, params: TubeParams, field: Any, duration_s: float,
              dt: float = 0.02) -> dict[str, float]:
    """Both kernels through the same obstacle reports; every tick compared. Returns the
    worst differences seen (the tube does not depend on the vehicle, so an open-loop run
    over the mission's obstacle sequence is the tube's whole closed-loop input)."""
    fast, ref = _pair(task, params)
    twin = SpatiotemporalTube(task, params, kernel="numpy")  # one ulp off: the conditioning
    worst = {"centre": 0.0, "radius": 0.0, "ticks": 0, "active": 0, "substeps>1": 0,
             "tol": MISSION_TOL}
    spread = 0.0
    ticks = round(duration_s / dt)
    for k in range(1, ticks + 1):
        t = k * dt
        obs = field.at(t)
        a, b = fast.step(t, obs), ref.step(t, obs)
        c = twin.step(t, dataclasses.replace(obs, centres_m=np.nextafter(obs.centres_m, np.inf)))
        spread = max(spread, float(np.max(np.abs(c.centre_m - b.centre_m))),
                     abs(c.radius_m - b.radius_m))
        if spread > DIVERGED_M:
            break
        tol = max(MISSION_TOL, SPREAD_FACTOR * spread)
        assert_samples_equal(a, b, f"tick {k}", tol=tol, rate_tol=tol / dt)
        worst["centre"] = max(worst["centre"], float(np.max(np.abs(a.centre_m - b.centre_m))))
        worst["radius"] = max(worst["radius"], abs(a.radius_m - b.radius_m))
        worst["tol"] = tol
        worst["ticks"] += 1
        worst["active"] += a.active_obstacles > 0
        worst["substeps>1"] += a.certificate.substeps > 1
    return worst


@pytest.mark.parametrize(("dim", "n_obstacles", "seed"), [
    (2, 5, 1), (2, 20, 2), (2, 50, 3), (3, 5, 4), (3, 20, 5), (3, 50, 6), (2, 50, 7000),
    (3, 50, 7000), (2, 50, 101),
])
@pytest.mark.parametrize("pname", ["scenario", "vehicle"])
def test_random_missions_tick_by_tick(dim: int, n_obstacles: int, seed: int,
                                      pname: str) -> None:
    from stt_offboard.sim.scenarios import random_scenario

    sc = random_scenario(seed=seed, dim=dim, n_obstacles=n_obstacles, vehicle="second_order")
    params = sc.tube_params if pname == "scenario" else VEHICLE_TUBE
    worst = _fly_both(sc.task, params, sc.obstacles, sc.task.t_c_s + 2.0)
    assert worst["ticks"] >= min(MIN_COMPARED_TICKS, round((sc.task.t_c_s + 2.0) / 0.02))
    assert worst["active"] > 0 or n_obstacles < 10  # the avoidance path was exercised
    assert worst["centre"] <= worst["tol"] and worst["radius"] <= worst["tol"]


@pytest.mark.parametrize("case", ["paper_2d_first_order", "paper_2d_second_order",
                                  "paper_3d_second_order"])
def test_paper_case_studies_closed_loop(case: str) -> None:
    """The simulator's closed loop (tube + funnel + vehicle model) on both kernels: the same
    outcome and trajectories equal to a tolerance at every control tick."""
    from stt_offboard.sim.runner import simulate
    from stt_offboard.sim.scenarios import paper_case_2d, paper_case_3d
    from stt_offboard.sim.stt_method import stt_for

    _, dim_s, order = case.split("_", 2)
    sc = paper_case_2d(order) if dim_s == "2d" else paper_case_3d(order)  # type: ignore[arg-type]
    init = SpatiotemporalTube.__init__
    saved = init.__defaults__
    results = {}
    try:
        for kernel in ("numpy", "numba"):
            init.__defaults__ = (kernel,)
            results[kernel] = simulate(sc, stt_for(sc))
    finally:
        init.__defaults__ = saved
    a, b = results["numba"], results["numpy"]
    assert (a.collided, a.reached_on_time, a.reached, a.failure) == (
        b.collided, b.reached_on_time, b.reached, b.failure)
    assert a.position_m.shape == b.position_m.shape
    assert float(np.max(np.abs(a.position_m - b.position_m))) <= 1e-6
    assert a.min_clearance_m == pytest.approx(b.min_clearance_m, abs=1e-6)
    assert set(a.traces) == set(b.traces)
    for key, tr in b.traces.items():
        assert _close(a.traces[key], tr, 1e-6), key


# ---------------------------------------------------------------------------------------
# 3. Same errors
# ---------------------------------------------------------------------------------------


def _bad_sets(dim: int) -> list[ObstacleSet]:
    base = ObstacleSet(0.0, np.array([1, 2], dtype=np.int64), np.full((2, dim), 3.0),
                       np.zeros((2, dim)), np.full(2, 0.3), np.zeros(2))
    c_inf = base.centres_m.copy()
    c_inf[1, 0] = math.inf
    v_nan = base.velocities_mps.copy()
    v_nan[0, 1] = math.nan
    return [
        dataclasses.replace(base, centres_m=c_inf),
        dataclasses.replace(base, velocities_mps=v_nan),
        dataclasses.replace(base, radii_m=np.array([0.3, math.inf])),
        dataclasses.replace(base, radii_m=np.array([0.3, -0.1])),
        dataclasses.replace(base, radii_m=np.array([math.nan, 0.1])),
        dataclasses.replace(base, radius_rates_mps=np.array([0.0, math.nan])),
        dataclasses.replace(base, t_s=math.nan),
        dataclasses.replace(base, centres_m=np.full((2, dim + 1), 3.0)),
        dataclasses.replace(base, velocities_mps=np.zeros((3, dim))),
        dataclasses.replace(base, radii_m=np.zeros(3)),
        dataclasses.replace(base, centres_m=np.full(2 * dim, 3.0)),
        dataclasses.replace(base, radius_rates_mps=np.array([0.0, 1e308]),
                            radii_m=np.array([0.3, 1e308])),  # overflows later: r → inf
    ]


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("call", ["step", "sample", "negligible"])
def test_same_errors_with_the_same_messages(dim: int, call: str) -> None:
    task = ReachAvoidTask((0.0,) * dim, 1.0, (5.0,) + (0.0,) * (dim - 1), 1.0, 10.0)
    for i, obs in enumerate(_bad_sets(dim)):
        messages = []
        for kernel in ("numba", "numpy"):
            tube = SpatiotemporalTube(task, VEHICLE_TUBE, kernel=kernel)
            t = {"step": 0.02, "sample": 0.0, "negligible": 1e-14}[call]
            try:
                tube.step(t, obs)
                messages.append("no error")
            except ValueError as e:
                messages.append(str(e))
        assert messages[0] == messages[1], (i, messages)


def test_non_finite_centre_same_message() -> None:
    """A centre that overflows: the same ValueError text on both kernels."""
    task = ReachAvoidTask((1e308, 0.0), 1.0, (-1e308, 0.0), 1.0, 10.0)
    params = dataclasses.replace(PAPER_PARAMS_2D, k1=1.0)
    messages = []
    for kernel in ("numba", "numpy"):
        tube = SpatiotemporalTube(task, params, kernel=kernel)
        with pytest.raises(ValueError) as e:
            tube.step(0.02, ObstacleSet.empty(2, 0.02))
        messages.append(str(e.value))
    assert messages[0] == messages[1] and "non-finite" in messages[0]


# ---------------------------------------------------------------------------------------
# Odd but legal inputs
# ---------------------------------------------------------------------------------------


def test_int_times_views_and_other_dtypes_are_accepted() -> None:
    """Non-contiguous views, an int report time and int32 ids: same results as numpy."""
    task = ReachAvoidTask((0.0, 0.0, 0.0), 1.0, (6.0, 1.0, 0.0), 1.0, 8.0)
    big = np.zeros((4, 6))
    big[:, ::2] = [[1.5, 0.2, 0.0], [3.0, -0.4, 0.1], [2.0, 0.9, 0.0], [9.0, 9.0, 9.0]]
    obs = ObstacleSet(0, np.arange(4, dtype=np.int32), big[:, ::2], np.zeros((4, 3)),
                      np.full(4, 0.3), np.zeros(4))  # type: ignore[arg-type]
    fast, ref = _pair(task, VEHICLE_TUBE)
    for k in range(1, 40):
        assert_samples_equal(fast.step(k * 0.02, obs), ref.step(k * 0.02, obs), f"tick {k}")
    assert_samples_equal(fast.step(2, obs), ref.step(2, obs), "int t_s")
    read_only = obs.centres_m.copy()
    read_only.setflags(write=False)
    odd = {
        "read-only": dataclasses.replace(obs, centres_m=read_only),
        "float32": dataclasses.replace(obs, centres_m=obs.centres_m.astype(np.float32)),
        "int radii": dataclasses.replace(obs, radii_m=np.array([0, 1, 0, 1])),
        "fortran": dataclasses.replace(obs, centres_m=np.asfortranarray(obs.centres_m)),
        "float32 time": dataclasses.replace(obs, t_s=np.float32(2.0)),
    }
    for k, (name, o) in enumerate(odd.items(), start=1):
        t = 2.0 + 0.02 * k
        assert_samples_equal(fast.step(t, o), ref.step(t, o), name)


def test_warm_up_compiles_and_leaves_results_unchanged() -> None:
    tube_mod.warm_up()
    _one_tick(12345, 3, 20, "vehicle")
