"""The tube (SpatiotemporalTube on stt_offboard/core/tube_kernel.py, its one implementation)
against the independent oracle tests/core/_tube_reference.py.

1. one tick from random but identical states over random scenes (hypothesis): σ, ρ, σ̇, ρ̇,
   the certificate's numbers to 1e-9 (abs + rel), every flag, the sub-step and active
   counts and the next state (σ̇ state, fast-path flag, v_j memory) equal;
2. whole missions tick by tick (random scenes with 5-50 obstacles in 2D and 3D, the
   scenarios' tuning and the flight preset);
3. the errors name the bad input; odd but legal inputs give the float64 inputs' results.
The oracle predates the stiffness cap (T15) and the workspace (T13): the comparisons run
without them (``_oracle_params``, ``_no_workspace``); test_tube_stiffness.py and
test_workspace.py test those, and test_tube_python.py that the same kernels run uncompiled
give the compiled numbers with both on.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from _tube_reference import SpatiotemporalTube as ReferenceTube  # the oracle
from hypothesis import given, settings
from hypothesis import strategies as st

from stt_offboard.core import tube as tube_mod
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

TOL = 1e-9
_FLOATS = ("clearance_m", "centre_margin_m", "workspace_clearance_m")
_EXACT = tuple(f.name for f in dataclasses.fields(TubeCertificate) if f.name not in _FLOATS)


def _oracle_params(params: TubeParams) -> TubeParams:
    """``params`` without the stiffness cap (T15), which the oracle predates."""
    return dataclasses.replace(params, stiffness_step_factor=0.0)


def _no_workspace(task: ReachAvoidTask) -> ReachAvoidTask:
    """``task`` without its workspace X (T13), which the oracle predates."""
    return dataclasses.replace(task, workspace=None)


PARAMS: dict[str, TubeParams] = {
    "vehicle": _oracle_params(VEHICLE_TUBE),  # centre acceleration limit 2 m/s²
    "vehicle_unlimited": _oracle_params(
        dataclasses.replace(VEHICLE_TUBE, centre_accel_max_mps2=None)),
    "vehicle_inflated": _oracle_params(dataclasses.replace(VEHICLE_TUBE, vehicle_radius_m=0.15)),
    "vehicle_tight": _oracle_params(dataclasses.replace(VEHICLE_TUBE, max_substeps=3,
                                                        centre_accel_max_mps2=0.5)),
    "paper_moderate": dataclasses.replace(PAPER_PARAMS_3D, k1=0.25, k2=1.0, k3=1.5),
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
    """``a`` (the tube) agrees with ``b`` (the oracle): numbers to ``tol`` abs + rel (the tick rates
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


def _set_oracle_state(ref: ReferenceTube, state: dict[str, Any]) -> None:
    """The oracle in the integrator state ``state`` (SpatiotemporalTube._import_state's
    keys; the oracle keeps them as plain attributes)."""
    ref._sigma = np.array(state["sigma"], dtype=np.float64)
    ref._cvel = np.array(state["cvel"], dtype=np.float64)
    ref._velocity = np.array(state["velocity"], dtype=np.float64)
    ref._t = float(state["t"])
    ref._near = bool(state["near"])
    ref._last_radius = state["last_radius"]
    ref._radius_rate = float(state["radius_rate"])
    ref._mem_ids = np.array(state["mem_ids"], dtype=np.int64)
    ref._mem_v = np.array(state["mem_v"], dtype=np.float64).reshape(-1, ref._dim)


def _pair(task: ReachAvoidTask, params: TubeParams) -> tuple[SpatiotemporalTube, ReferenceTube]:
    return SpatiotemporalTube(task, params), ReferenceTube(task, params)


def test_the_tube_has_one_implementation() -> None:
    """No kernel choice any more: ``kernel`` only says how tube_kernel.py runs here."""
    task = ReachAvoidTask((0.0, 0.0), 1.0, (5.0, 0.0), 1.0, 10.0)
    assert SpatiotemporalTube(task, VEHICLE_TUBE).kernel == (
        "numba" if tube_mod.HAVE_NUMBA else "python")
    with pytest.raises(TypeError):
        SpatiotemporalTube(task, VEHICLE_TUBE, kernel="numpy")  # type: ignore[call-arg]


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


@pytest.mark.parametrize(("rho", "dmin", "rho_min", "clear", "positive", "margin_ok"), [
    (0.5, 0.5, 0.1, True, True, True),  # ρ = min d̂ exactly: Γ touches U, does not cut it
    (0.5 + 1e-12, 0.5, 0.1, False, True, True),
    (0.5 + 5e-4, 0.5, 0.1, False, True, True),  # half a millimetre into the nearest obstacle
    (0.3, 0.1, 0.1, False, True, False),  # min d̂ = ρ_min: the centre margin is not > 0
    (0.05, 0.1 + 1e-12, 0.1, True, True, True),
    (0.05, 0.1 - 5e-4, 0.1, True, True, False),
    (0.0, 0.2, 0.1, True, False, True),  # ρ = 0 is not a ball
    (1e-300, 0.2, 0.1, True, True, True),
])
def test_certificate_conditions_hold_exactly_at_their_boundaries(
        rho: float, dmin: float, rho_min: float, clear: bool, positive: bool,
        margin_ok: bool) -> None:
    """Theorem 3.1 at one tick, as the one certificate builder states it: Γ ∩ U = ∅ iff
    ρ ≤ min_j d̂_j, ρ > 0, and min_j d̂_j − ρ_min > 0; no slack on any side."""
    c = tube_mod._certificate(rho, dmin, rho_min, 1, 0)
    assert (c.tube_clear, c.radius_positive, c.centre_margin_ok) == (clear, positive, margin_ok)
    assert c.ok == (clear and positive and margin_ok)
    assert c.clearance_m == dmin - rho and c.centre_margin_m == dmin - rho_min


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
BEYOND_ORACLE: list[str] = []  # ticks where either took the last-resort step (see _one_tick)


def _assert_honest(a: TubeSample, obs: ObstacleSet, t_s: float, params: TubeParams,
                   where: str) -> None:
    """The certificate states exact facts: the centre margin is the recomputed min d̂ − ρ_min
    (obstacles extrapolated to t_s, radii floored at 0, inflated), tube_clear is ρ ≤ min d̂."""
    now = obs.extrapolated(t_s)
    inflate = params.vehicle_radius_m if params.mode == "vehicle" else 0.0
    dhat = (np.linalg.norm(a.centre_m - now.centres_m, axis=1)
            - np.maximum(now.radii_m, 0.0) - inflate)
    assert a.certificate.centre_margin_m == pytest.approx(
        float(dhat.min()) - params.rho_min_m, rel=1e-9, abs=1e-9), where
    assert a.certificate.tube_clear == (a.radius_m <= a.certificate.centre_margin_m
                                        + params.rho_min_m), where


def _ulp_twins(task: ReachAvoidTask, params: TubeParams, state: dict[str, Any], t_s: float,
               obs: ObstacleSet) -> list[TubeSample]:
    """The oracle's tick with every obstacle centre moved by one ulp (up, down)."""
    out = []
    for direction in (math.inf, -math.inf):
        twin = ReferenceTube(task, params)
        _set_oracle_state(twin, state)
        out.append(twin.step(t_s, dataclasses.replace(
            obs, centres_m=np.nextafter(obs.centres_m, direction))))
    return out


def _one_tick(seed: int, dim: int, m: int, pname: str) -> tuple[TubeSample, TubeSample]:
    task, params, state, t_s, obs = _random_case(seed, dim, m, pname)
    fast, ref = _pair(task, params)
    fast._import_state(state)
    _set_oracle_state(ref, state)
    a = fast.step(t_s, obs)
    b = ref.step(t_s, obs)
    where = f"seed={seed} dim={dim} m={m} {pname}"
    try:
        _compare_tick(task, params, state, t_s, obs, fast, ref, a, b, where)
    except AssertionError:
        if not (a.certificate.fallback_step or b.certificate.fallback_step):
            raise
        # Where either took the last-resort step (every halving rejected) the oracle may
        # part: it can accept the huge Euler step of a centre inside a margin (m_j ~ 1/gap³)
        # that the tube's newer sub-step bound rejects. What must hold still does: the
        # certificate says what happened.
        BEYOND_ORACLE.append(where)
        _assert_honest(a, obs, t_s, params, where)
    return a, b


def _compare_tick(task: ReachAvoidTask, params: TubeParams, state: dict[str, Any], t_s: float,
                  obs: ObstacleSet, fast: SpatiotemporalTube, ref: ReferenceTube,
                  a: TubeSample, b: TubeSample, where: str) -> None:
    """The tube's tick ``a`` against the oracle's ``b`` (and the states after it)."""
    m = obs.count
    # Conditioning: with a gap of millimetres m_j ~ 1/gap³ amplifies rounding (and Table I
    # gains k2 = 600-1000 more so, test_tube_equivalence.py), so a one-ulp change of the
    # input moves the oracle's own result by far more than 1e-9. Only there the
    # two are compared to 10x that spread (flags: where the ulp twins agree on them),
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
        _assert_honest(a, obs, t_s, params, where)
        return
    assert_samples_equal(a, b, where)
    sa = fast._export_state()
    assert sa["near"] == ref._near and sa["t"] == ref._t, where
    assert _close(sa["cvel"], ref._cvel), where
    assert np.array_equal(sa["mem_ids"], ref._mem_ids), where
    assert _close(sa["mem_v"], ref._mem_v), where
    # and Γ at the new time without advancing
    assert_samples_equal(fast.sample(obs), ref.sample(obs), where + " sample")


@settings(max_examples=400, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), dim=st.sampled_from([2, 3]), m=st.integers(0, 60),
       pname=st.sampled_from(sorted(PARAMS)))
def test_one_tick_matches_the_oracle(seed: int, dim: int, m: int, pname: str) -> None:
    _one_tick(seed, dim, m, pname)


def test_one_tick_cases_exercise_every_branch() -> None:
    """The generator above reaches the paths a broken kernel would get wrong (else the
    equivalence could not fail there): sub-steps, exhausted budget, halving / last resort,
    speed and acceleration limits, overrides, the stay phase, active avoidance. And the
    last-resort escape of _one_tick stays the exception (else the comparison would be
    empty): only in paper mode (no centre speed limit; 38 of these 300 ticks when
    written), every vehicle-mode tick is compared in full."""
    BEYOND_ORACLE.clear()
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
    assert len(BEYOND_ORACLE) <= 50, BEYOND_ORACLE
    assert all(w.endswith("paper_moderate") for w in BEYOND_ORACLE), BEYOND_ORACLE


# ---------------------------------------------------------------------------------------
# 2. Whole missions, tick by tick
# ---------------------------------------------------------------------------------------


MISSION_TOL = 1e-6  # floor of the mission tolerance
# The tolerance of a mission is the larger of MISSION_TOL and this multiple of the oracle's
# own spread: the oracle flown a second time with every obstacle centre moved by one ulp
# (running maximum over the ticks so far). With the relative side choice (T12, VEHICLE_TUBE)
# the tick velocity feeds back into v_j and some 2D missions amplify rounding further.
# Flags must still agree at every tick.
SPREAD_FACTOR = 10.0
# Once the one-ulp twin has drifted this far from the oracle, the mission is chaotic there
# and the two implementations' discrete choices (sub-step counts, flags) may part like the
# twin's do: the comparison stops (at least MIN_COMPARED_TICKS must have been compared).
# The per-tick equality from identical states (section 1) covers the same code paths
# without any drift.
DIVERGED_M = 1e-4
MIN_COMPARED_TICKS = 250


def _fly_both(task: ReachAvoidTask, params: TubeParams, field: Any, duration_s: float,
              dt: float = 0.02) -> dict[str, float]:
    """The tube and the oracle through the same obstacle reports; every tick compared.
    Returns the worst differences seen (the tube does not depend on the vehicle, so an
    open-loop run over the mission's obstacle sequence is the tube's whole closed-loop
    input)."""
    fast, ref = _pair(task, params)
    twin = ReferenceTube(task, params)  # one ulp off: the conditioning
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
    params = _oracle_params(sc.tube_params if pname == "scenario" else VEHICLE_TUBE)
    worst = _fly_both(_no_workspace(sc.task), params, sc.obstacles, sc.task.t_c_s + 2.0)
    assert worst["ticks"] >= min(MIN_COMPARED_TICKS, round((sc.task.t_c_s + 2.0) / 0.02))
    assert worst["active"] > 0 or n_obstacles < 10  # the avoidance path was exercised
    assert worst["centre"] <= worst["tol"] and worst["radius"] <= worst["tol"]


# ---------------------------------------------------------------------------------------
# 3. Errors that name the input
# ---------------------------------------------------------------------------------------


def _bad_sets(dim: int) -> list[ObstacleSet]:
    """Bad (or, the last, odd but legal) reports; _BAD_MESSAGES says what each must raise."""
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


_BAD_MESSAGES = [  # the start of each message, "{n}": the dimension
    "obstacles.centres_m contains non-finite values: array([[",
    "obstacles.velocities_mps contains non-finite values: array([",
    "obstacles.radii_m contains non-finite values: array([0.3, inf])",
    "obstacles.radii_m must be >= 0, got array([ 0.3, -0.1])",
    "obstacles.radii_m contains non-finite values: array([nan, 0.1])",
    "obstacles.radius_rates_mps contains non-finite values: array([ 0., nan])",
    "obstacles.t_s must be finite, got nan",
    "obstacles.centres_m must have shape (2, {n}), got (2, {n1})",
    "obstacles.velocities_mps must have shape (2, {n}), got (3, {n})",
    "obstacles.radii_m and radius_rates_mps must have shape (2,)",
    "obstacles.centres_m must have shape (2, {n}), got ({n2},)",
    "no error",  # huge but finite: ρ → inf later is not an input error
]


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("call", ["step", "sample", "negligible"])
def test_errors_name_the_bad_input(dim: int, call: str) -> None:
    """Every status code of the kernel comes back as the ValueError of its input (through
    step, sample (dt = 0) and a negligible tick alike)."""
    task = ReachAvoidTask((0.0,) * dim, 1.0, (5.0,) + (0.0,) * (dim - 1), 1.0, 10.0)
    bad = _bad_sets(dim)
    assert len(bad) == len(_BAD_MESSAGES)
    for i, (obs, want) in enumerate(zip(bad, _BAD_MESSAGES, strict=True)):
        tube = SpatiotemporalTube(task, VEHICLE_TUBE)
        t = {"step": 0.02, "sample": 0.0, "negligible": 1e-14}[call]
        try:
            tube.step(t, obs)
            got = "no error"
        except ValueError as e:
            got = str(e)
        assert got.startswith(want.format(n=dim, n1=dim + 1, n2=2 * dim)), (i, got)


def test_non_finite_centre_is_an_error() -> None:
    """A centre that overflows: a ValueError naming the tick and the centre."""
    task = ReachAvoidTask((1e308, 0.0), 1.0, (-1e308, 0.0), 1.0, 10.0)
    params = dataclasses.replace(PAPER_PARAMS_2D, k1=1.0)
    tube = SpatiotemporalTube(task, params)
    with pytest.raises(ValueError, match=r"tube centre became non-finite at t_s=0\.02: "):
        tube.step(0.02, ObstacleSet.empty(2, 0.02))


# ---------------------------------------------------------------------------------------
# Odd but legal inputs
# ---------------------------------------------------------------------------------------


def _plain(obs: ObstacleSet) -> ObstacleSet:
    """``obs`` as float64 / int64 C-contiguous writable copies, the report time a float."""
    f = np.float64
    return ObstacleSet(float(obs.t_s), np.array(obs.ids, dtype=np.int64),
                       np.array(obs.centres_m, dtype=f), np.array(obs.velocities_mps, dtype=f),
                       np.array(obs.radii_m, dtype=f), np.array(obs.radius_rates_mps, dtype=f))


def assert_identical(a: TubeSample, b: TubeSample, where: str) -> None:
    assert a.t_s == b.t_s and a.phase == b.phase and a.certificate == b.certificate, where
    assert a.radius_m == b.radius_m and a.radius_rate_mps == b.radius_rate_mps, where
    assert np.array_equal(a.centre_m, b.centre_m), where
    assert np.array_equal(a.centre_velocity_mps, b.centre_velocity_mps), where
    assert a.active_obstacles == b.active_obstacles, where


def test_int_times_views_and_other_dtypes_are_accepted() -> None:
    """Non-contiguous views, an int report time, int32 ids, read-only, float32, Fortran
    order: bit for bit the results of the same report as float64 / int64 C arrays."""
    task = ReachAvoidTask((0.0, 0.0, 0.0), 1.0, (6.0, 1.0, 0.0), 1.0, 8.0)
    big = np.zeros((4, 6))
    big[:, ::2] = [[1.5, 0.2, 0.0], [3.0, -0.4, 0.1], [2.0, 0.9, 0.0], [9.0, 9.0, 9.0]]
    obs = ObstacleSet(0, np.arange(4, dtype=np.int32), big[:, ::2], np.zeros((4, 3)),
                      np.full(4, 0.3), np.zeros(4))  # type: ignore[arg-type]
    fast, ref = SpatiotemporalTube(task, VEHICLE_TUBE), SpatiotemporalTube(task, VEHICLE_TUBE)
    active = 0
    for k in range(1, 40):
        a = fast.step(k * 0.02, obs)
        assert_identical(a, ref.step(k * 0.02, _plain(obs)), f"tick {k}")
        active += a.active_obstacles > 0
    assert active > 0
    assert_identical(fast.step(2, obs), ref.step(2.0, _plain(obs)), "int t_s")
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
        assert_identical(fast.step(t, o), ref.step(t, _plain(o)), name)


def test_warm_up_compiles_and_leaves_results_unchanged() -> None:
    tube_mod.warm_up()
    _one_tick(12345, 3, 20, "vehicle")

