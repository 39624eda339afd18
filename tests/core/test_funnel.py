"""Funnel controller (eq. (18)): hand-computed values, guards, saturation, discrete stability.

``FunnelController`` has one implementation (funnel_kernel.py, compiled when numba imports);
the second half checks it against the numpy oracle (tests/core/_funnel_reference.py).
``test_funnel_kernel.py`` compares the compiled kernel with its uncompiled source.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from _funnel_reference import ReferenceFunnelController  # test-only copy of the numpy version
from hypothesis import event, given, settings
from hypothesis import strategies as st

from stt_offboard.core._jit import HAVE_NUMBA
from stt_offboard.core.funnel import FunnelController
from stt_offboard.core.types import (
    FunnelParams,
    TubeCertificate,
    TubeSample,
    VehicleLimits,
)

CERT = TubeCertificate(True, True, True, 1.0, 1.0, 1, False, False)
BIG = VehicleLimits(accel_max_xy_mps2=1e6, accel_max_up_mps2=1e6, accel_max_down_mps2=1e6,
                    speed_max_xy_mps=1e6, speed_max_z_mps=1e6)
QUAD = VehicleLimits(accel_max_xy_mps2=5.0, accel_max_up_mps2=4.0, accel_max_down_mps2=3.0,
                     speed_max_xy_mps=2.5, speed_max_z_mps=2.0)


def test_kernel_says_how_the_law_runs() -> None:
    assert FunnelController(FunnelParams(), QUAD, 3).kernel == (
        "numba" if HAVE_NUMBA else "python")
    with pytest.raises(TypeError):
        FunnelController(FunnelParams(), QUAD, 3, kernel="numpy")  # type: ignore[call-arg]


def tube(centre, radius=1.0, centre_velocity=None, t_s=0.0) -> TubeSample:
    c = np.asarray(centre, float)
    cv = np.zeros_like(c) if centre_velocity is None else np.asarray(centre_velocity, float)
    return TubeSample(t_s=t_s, centre_m=c, centre_velocity_mps=cv, radius_m=radius,
                      radius_rate_mps=0.0, phase="reach", active_obstacles=0, certificate=CERT)


def test_stage1_matches_hand_computation() -> None:
    f = FunnelController(FunnelParams(order=1, kappa1=2.0, feedforward=False), BIG, 2)
    out = f.update(0.0, np.array([1.3, 2.4]), np.zeros(2), tube([1.0, 2.0], radius=1.0))
    # ‖x − σ‖ = 0.5, e1 = 0.5, ε1 = ln 3, r2 = −2 ln3 (0.3, 0.4)
    assert out.e1 == pytest.approx(0.5)
    assert out.command == pytest.approx(-2.0 * math.log(3.0) * np.array([0.3, 0.4]))
    assert not out.outside_tube and not out.reference_saturated and out.e2_max == 0.0


def test_feedforward_adds_centre_velocity() -> None:
    f = FunnelController(FunnelParams(order=1, kappa1=2.0, feedforward=True), BIG, 3)
    out = f.update(0.0, np.zeros(3), np.zeros(3), tube([0, 0, 0], 0.5, [0.3, -0.2, 0.1]))
    assert out.command == pytest.approx([0.3, -0.2, 0.1]) and out.e1 == 0.0


def test_feedforward_smoothing_low_passes_a_chattering_centre_velocity() -> None:
    """C6: σ̇_ff ← α σ̇ + (1 − α) σ̇_ff; a period-2 chatter ±1 m/s is fed forward damped."""
    f = FunnelController(FunnelParams(order=1, kappa1=2.0, feedforward=True,
                                      feedforward_smoothing=0.5), BIG, 2)
    x = np.zeros(2)
    seen = []
    for k in range(5):
        cv = [1.0 if k % 2 == 0 else -1.0, 0.0]
        seen.append(f.update(0.02 * k, x, np.zeros(2), tube([0, 0], 0.5, cv)).command[0])
    assert seen == [1.0, 0.0, 0.5, -0.25, 0.375]  # exact: halving is exact in binary
    # a failed update does not advance the filter
    with pytest.raises(ValueError):
        f.update(0.1, np.array([math.nan, 0.0]), np.zeros(2), tube([0, 0], 0.5, [1.0, 0.0]))
    assert f.update(0.12, x, np.zeros(2), tube([0, 0], 0.5, [1.0, 0.0])).command[0] == 0.6875
    f.reset()  # forgets the filter: raw σ̇ first
    assert f.update(0.14, x, np.zeros(2), tube([0, 0], 0.5, [-1.0, 0.0])).command[0] == -1.0
    # α = 1 (the default) feeds σ̇ through as it is
    g = FunnelController(FunnelParams(order=1, kappa1=2.0, feedforward=True), BIG, 2)
    for k in range(3):
        cv = [1.0 if k % 2 == 0 else -1.0, 0.0]
        assert g.update(0.02 * k, x, np.zeros(2), tube([0, 0], 0.5, cv)).command[0] == cv[0]


@pytest.mark.parametrize("alpha", [0.0, -0.5, 1.5, math.nan])
def test_feedforward_smoothing_is_validated(alpha: float) -> None:
    with pytest.raises(ValueError, match="feedforward_smoothing must be in"):
        FunnelController(FunnelParams(feedforward_smoothing=alpha), QUAD, 3)


def test_stage2_matches_hand_computation() -> None:
    params = FunnelParams(order=2, kappa1=1.0, kappa2=2.0, gamma_p_mps=4.0, gamma_q_mps=2.0,
                          gamma_mu_per_s=0.5, feedforward=False)
    f = FunnelController(params, BIG, 2)
    x, sigma, v = np.array([0.0, 0.6]), np.zeros(2), np.array([1.0, -2.0])
    f.update(0.0, x, v, tube(sigma))  # sets the funnel's time origin at t = 0
    out = f.update(2.0, x, v, tube(sigma))
    e1 = 0.6
    r2 = -1.0 * math.log(1.6 / 0.4) * x
    g = 2.0 * math.exp(-1.0) + 2.0
    e2 = (v - r2) / g
    u = -2.0 * 4.0 / (g * (1.0 - e2 * e2)) * np.log((1.0 + e2) / (1.0 - e2))
    assert out.e1 == pytest.approx(e1)
    assert out.e2_max == pytest.approx(float(np.max(np.abs(e2))))
    assert out.command == pytest.approx(u)
    assert f.gamma(2.0) == pytest.approx(g)


def test_outside_tube_is_reported_unclamped_and_pushes_back() -> None:
    f = FunnelController(FunnelParams(order=1, kappa1=1.0, feedforward=False), QUAD, 2)
    out = f.update(0.0, np.array([2.0, 0.0]), np.zeros(2), tube([0.0, 0.0], radius=1.0))
    assert out.e1 == pytest.approx(2.0) and out.outside_tube
    assert out.reference_saturated
    assert out.command == pytest.approx([-2.5, 0.0])  # toward σ at the speed limit
    on_boundary = f.update(0.0, np.array([1.0, 0.0]), np.zeros(2), tube([0.0, 0.0], 1.0))
    assert on_boundary.outside_tube and np.all(np.isfinite(on_boundary.command))


def test_degenerate_radius_commands_toward_centre_at_the_limit() -> None:
    f = FunnelController(FunnelParams(order=1, feedforward=False), QUAD, 3)
    for rho in (0.0, -1.0, math.nan):
        out = f.update(0.0, np.array([0.0, 0.0, 1.0]), np.zeros(3), tube([0, 0, 0], rho))
        assert out.outside_tube and out.e1 == math.inf
        assert out.command == pytest.approx([0.0, 0.0, -2.0])
    out = f.update(0.0, np.zeros(3), np.zeros(3), tube([0, 0, 0], 0.0))
    assert out.command == pytest.approx([0.0, 0.0, 0.0])


def test_velocity_funnel_violation_is_flagged() -> None:
    f = FunnelController(FunnelParams(order=2, gamma_p_mps=2.0, gamma_q_mps=1.0,
                                      gamma_mu_per_s=1.0, feedforward=False), QUAD, 2)
    f.update(0.0, np.zeros(2), np.zeros(2), tube([0, 0]))
    out = f.update(10.0, np.zeros(2), np.array([3.0, 0.0]), tube([0, 0]))
    assert out.velocity_funnel_violated and out.e2_max == pytest.approx(3.0, rel=1e-3)
    assert out.command_saturated and out.command == pytest.approx([-5.0, 0.0])


def test_flags_are_set_exactly_at_the_boundary() -> None:
    """e₁ = 1 − ε_b and max|e₂| = 1 − ε_b count as reached; one ulp below does not."""
    eps = 1e-3
    e_max = 1.0 - eps
    below = math.nextafter(e_max, 0.0)
    params = FunnelParams(order=2, gamma_p_mps=4.0, gamma_q_mps=2.0, gamma_mu_per_s=0.0,
                          feedforward=False, boundary_eps=eps)
    for e, expected in ((e_max, True), (below, False)):
        f = FunnelController(params, QUAD, 3)
        # x − σ = (e, 0, 0), ρ = 1: e₁ = e exactly
        out = f.update(0.0, np.array([e, 0.0, 0.0]), np.zeros(3), tube([0, 0, 0], 1.0))
        assert out.e1 == e and out.outside_tube is expected
        # x = σ (r₂ = 0), γ ≡ p = 4 (μ = 0, set by the first update): e₂ = v/4 exactly
        f.update(0.0, np.zeros(3), np.zeros(3), tube([0, 0, 0]))
        out = f.update(1.0, np.zeros(3), np.array([0.0, -4.0 * e, 0.0]), tube([0, 0, 0]))
        assert out.e2_max == e and out.velocity_funnel_violated is expected


def test_initial_velocity_error_larger_than_p_reseeds_p() -> None:
    f = FunnelController(FunnelParams(order=2, gamma_p_mps=2.0, gamma_q_mps=1.0,
                                      feedforward=False), QUAD, 2)
    out = f.update(5.0, np.zeros(2), np.array([4.0, 0.0]), tube([0, 0]))
    assert out.e2_max == pytest.approx(0.8) and not out.velocity_funnel_violated
    assert f.gamma(5.0) == pytest.approx(5.0)
    f.reset()
    assert f.gamma(100.0) == pytest.approx(2.0)


def test_acceleration_saturation_is_ned_up_down() -> None:
    f = FunnelController(FunnelParams(order=2, kappa2=50.0, feedforward=False), QUAD, 3)
    f.update(0.0, np.zeros(3), np.zeros(3), tube([0, 0, 0]))
    up = f.update(0.0, np.zeros(3), np.array([0.0, 0.0, 3.0]), tube([0, 0, 0]))  # falling
    assert up.command[2] == pytest.approx(-4.0) and up.command_saturated  # up is −z
    down = f.update(0.0, np.zeros(3), np.array([0.0, 0.0, -3.0]), tube([0, 0, 0]))
    assert down.command[2] == pytest.approx(3.0)
    xy = f.update(0.0, np.zeros(3), np.array([3.0, 3.0, 0.0]), tube([0, 0, 0]))
    assert np.hypot(*xy.command[:2]) == pytest.approx(5.0)


def test_bad_input_is_named() -> None:
    f = FunnelController(FunnelParams(), QUAD, 3)
    with pytest.raises(ValueError, match="position_m"):
        f.update(0.0, np.array([np.nan, 0, 0]), np.zeros(3), tube([0, 0, 0]))
    with pytest.raises(ValueError, match="3 components"):
        f.update(0.0, np.zeros(2), np.zeros(3), tube([0, 0, 0]))
    with pytest.raises(ValueError, match="gamma_p_mps > gamma_q_mps"):
        FunnelController(FunnelParams(gamma_p_mps=1.0, gamma_q_mps=2.0), QUAD, 3)
    with pytest.raises(ValueError, match="dim"):
        FunnelController(FunnelParams(), QUAD, 4)


finite = st.floats(min_value=-1e300, max_value=1e300, allow_nan=False, allow_infinity=False)
vec3 = st.lists(finite, min_size=3, max_size=3)


@settings(max_examples=400, deadline=None)
@given(x=vec3, v=vec3, c=vec3, cv=vec3,
       rho=st.one_of(st.floats(min_value=-1.0, max_value=1e6), st.sampled_from([0.0, 1e-300])),
       t=st.floats(min_value=-1e6, max_value=1e9), order=st.sampled_from([1, 2]),
       on_boundary=st.booleans())
def test_output_is_finite_and_within_limits_for_any_finite_input(
        x, v, c, cv, rho, t, order, on_boundary) -> None:
    f = FunnelController(FunnelParams(order=order), QUAD, 3)
    xa, ca = np.array(x), np.array(c)
    if on_boundary and math.isfinite(rho) and 0.0 < rho < 1e6:
        d = xa - ca
        with np.errstate(over="ignore"):
            n = np.linalg.norm(d)
        if math.isfinite(n) and n > 0:
            xa = ca + d / n * rho
    out = f.update(t, xa, np.array(v), tube(ca, rho, cv))
    assert np.all(np.isfinite(out.command))
    assert not math.isnan(out.e1) and not math.isnan(out.e2_max)
    if order == 2:
        assert np.hypot(*out.command[:2]) <= 5.0 + 1e-9
        assert -4.0 - 1e-12 <= out.command[2] <= 3.0 + 1e-12
    else:
        assert np.hypot(*out.command[:2]) <= 2.5 + 1e-9 and abs(out.command[2]) <= 2.0


def _closed_loop(params: FunnelParams, kappa_scale: float = 1.0,
                 bias_z: float = 0.3, lag_s: float = 0.05, seconds: float = 12.0):
    """Double integrator + first-order lag, 50 Hz ZOH, 2 ms physics; static tube at 0."""
    from dataclasses import replace

    f = FunnelController(replace(params, kappa2=params.kappa2 * kappa_scale), QUAD, 3)
    x = np.array([0.5, -0.3, 0.4])
    v = np.zeros(3)
    a = np.zeros(3)
    e1s, us = [], []
    for k in range(int(seconds / 0.02)):
        out = f.update(k * 0.02, x, v, tube([0.0, 0.0, 0.0], radius=0.9))
        e1s.append(out.e1)
        us.append(out.command)
        for _ in range(10):
            a = a + (1.0 - math.exp(-0.002 / lag_s)) * (out.command - a)
            v = v + 0.002 * (a + np.array([0.0, 0.0, bias_z]))
            x = x + 0.002 * v
    return np.array(e1s), np.array(us)


def test_default_gains_are_stable_at_50hz_with_lag_and_bias() -> None:
    from stt_offboard.sim.scenarios import FUNNEL_ORDER2

    e1, u = _closed_loop(FUNNEL_ORDER2)
    assert e1.max() < 1.0
    tail = slice(len(e1) // 2, None)
    assert e1[tail].max() < 0.35  # steady error inside the funnel despite the 0.3 m/s² bias
    # settled: the command is quiet (no limit cycle) and cancels the bias on z
    assert np.ptp(u[tail], axis=0).max() < 0.1
    assert u[tail, 2].mean() == pytest.approx(-0.3, abs=0.05)


def test_gain_margin_of_the_default_velocity_loop() -> None:
    """κ₂ × 10 still settles; κ₂ × 50 (k_v·dt ≈ 3.6) limit-cycles at 50 Hz with 50 ms lag."""
    from stt_offboard.sim.scenarios import FUNNEL_ORDER2

    tail = slice(300, None)
    _, u = _closed_loop(FUNNEL_ORDER2, kappa_scale=10.0)
    assert np.ptp(u[tail], axis=0).max() < 0.1
    _, u = _closed_loop(FUNNEL_ORDER2, kappa_scale=50.0)
    assert np.ptp(u[tail], axis=0).max() > 1.0


# --- equivalence with the numpy reference (tests/core/_funnel_reference.py) ------------------
# The controller computes on Python floats; the reference is the numpy implementation it
# replaced. Over random finite inputs (up to ±1e300) and update sequences both must agree to
# ~1e-12 and set the same flags and γ state.

_REL = 1e-12


def _close(a: float, b: float, scale: float) -> bool:
    if math.isinf(a) or math.isinf(b):
        return a == b
    return math.isclose(a, b, rel_tol=_REL, abs_tol=_REL * scale)


_ULP = 2.0**-52


def _cancellation_slack(params: FunnelParams, limits: VehicleLimits, x, c, rho: float) -> float:
    """Absolute rounding error in r₂ that is not behaviour, beyond a few ulp of r₂ itself.

    The reference's norm (numpy: max · sqrt(sum((v/max)²))) and ``math.hypot`` differ by ~1 ulp,
    so the direction (x − σ)/‖x − σ‖ does too; with feedforward r₂ = σ̇ − m·direction, and
    when σ̇ and m·direction (m = min(κ₁ ε₁ ‖x − σ‖, cap), up to 10³ × the speed limit) nearly
    cancel, that ulp of m is an absolute error in a small r₂ (seen: σ̇ = −41996 m/s,
    m = 42000 m/s, r₂ ≈ 4 m/s differing by 1.5e-11). Zero without feedforward (no cancellation).
    """
    if not params.feedforward:
        return 0.0
    cap = 1e3 * max(limits.speed_max_xy_mps, limits.speed_max_z_mps)
    with np.errstate(over="ignore", invalid="ignore"):
        d = float(np.hypot.reduce(np.asarray(x, float).reshape(-1) - np.asarray(c, float)))
    if not (math.isfinite(rho) and rho > 0.0 and math.isfinite(d)):
        m = cap
    else:
        e = min(d / rho, 1.0 - params.boundary_eps)
        m = min(params.kappa1 * math.log((1.0 + e) / (1.0 - e)) * d, cap)
    return 8.0 * _ULP * m


def _assert_matches_reference(out, ref, limits: VehicleLimits, dr: float = 0.0,
                              params: FunnelParams | None = None, gamma: float = 1.0) -> None:
    """``dr``: the rounding slack of r₂ (``_cancellation_slack``), carried through stage 2
    (order 2: ``params`` and the reference's γ) with the law's local gain ∂u/∂w."""
    # Commands are bounded by the limits: differences of a few ulp of a limit are rounding
    # (cancellation in σ̇ + r₂, e.g.), not behaviour.
    scale = max(limits.speed_max_xy_mps, limits.speed_max_z_mps, limits.accel_max_xy_mps2,
                limits.accel_max_up_mps2, limits.accel_max_down_mps2)
    de2 = cmd_slack = dr
    if params is not None and params.order == 2:
        # w = x₂ − r₂ off by dr: e₂ = w/γ by 2·dr/γ (the p re-seed makes γ move with w too);
        # u = −κ₂ (4/γ) ln((1+e)/(1−e)) / (1 − e²) by |∂u/∂e|·de₂ at the reference's max|e₂|
        e = min(ref.e2_max, 1.0 - params.boundary_eps)
        gain = (2.0 + 2.0 * e * math.log((1.0 + e) / (1.0 - e))) / (1.0 - e * e) ** 2
        de2 = 2.0 * dr / gamma
        cmd_slack = params.kappa2 * 4.0 / gamma * gain * de2
    assert type(out) is type(ref)
    assert out.command.shape == ref.command.shape and out.command.dtype == np.float64
    assert all(math.isclose(a, b, rel_tol=_REL, abs_tol=_REL * scale + cmd_slack)
               for a, b in zip(out.command.tolist(), ref.command.tolist(), strict=True)), (
        out, ref, cmd_slack)
    assert _close(out.e1, ref.e1, 1.0), (out.e1, ref.e1)
    assert math.isclose(out.e2_max, ref.e2_max, rel_tol=_REL, abs_tol=_REL + de2), (
        out.e2_max, ref.e2_max, de2)
    for flag in ("outside_tube", "velocity_funnel_violated", "reference_saturated",
                 "command_saturated"):
        # the reference sometimes returns np.bool_ (a numpy comparison); the flags are bool now
        assert getattr(out, flag) is bool(getattr(ref, flag)), (flag, out, ref)
    assert type(out.e1) is float and type(out.e2_max) is float


_any_finite = st.floats(min_value=-1e300, max_value=1e300, allow_nan=False,
                        allow_infinity=False)
# normal values, extremes, and values just around QUAD's limits (x = σ makes r₂ = σ̇ exactly)
_component = st.one_of(
    st.floats(min_value=-3.0, max_value=3.0), _any_finite, st.floats(min_value=-6.0, max_value=6.0),
    st.sampled_from([0.0, -0.0, 1e-300, 2.5, 2.51, -2.0, 2.02, -2.02, 1.9, 1e300]))
_radius = st.one_of(
    st.floats(min_value=0.05, max_value=2.0), st.floats(min_value=-1.0, max_value=1e6),
    st.sampled_from([0.0, -0.0, 1e-300, math.inf, -math.inf, math.nan]))
_limits = st.one_of(st.just(QUAD), st.builds(
    VehicleLimits, *(st.floats(min_value=0.1, max_value=1e3) for _ in range(5))))
def funnel_params(boundary_eps: tuple[float, ...] = (1e-3, 1e-2, 0.1)) -> st.SearchStrategy[
        FunnelParams]:
    """Random valid FunnelParams (shared with test_funnel_kernel.py)."""
    return st.builds(
        FunnelParams,
        order=st.sampled_from([1, 2]),
        kappa1=st.floats(min_value=0.1, max_value=10.0),
        kappa2=st.floats(min_value=0.1, max_value=50.0),
        gamma_p_mps=st.floats(min_value=2.01, max_value=6.0),
        gamma_q_mps=st.floats(min_value=0.1, max_value=2.0),
        gamma_mu_per_s=st.one_of(st.just(0.0), st.floats(min_value=0.0, max_value=5.0)),
        feedforward=st.booleans(),
        boundary_eps=st.sampled_from(list(boundary_eps)),
    )


_params = funnel_params()


@st.composite
def _tick(draw, dim: int):
    vec = st.lists(_component, min_size=dim, max_size=dim)
    x, c = np.array(draw(vec)), np.array(draw(vec))
    rho = draw(_radius)
    where = draw(st.sampled_from(["free", "free", "boundary", "centre", "near"]))
    d = x - c
    n = float(np.hypot.reduce(d)) if np.all(np.abs(d) < 1e150) else math.inf
    if where == "boundary" and math.isfinite(rho) and 0.0 < rho < 1e6 and 0.0 < n < math.inf:
        x = c + d / n * rho  # e₁ ≈ 1: on the tube's surface
    elif where == "centre":
        x = c.copy()
    elif where == "near" and math.isfinite(rho) and 0.0 < rho < 1e6 and 0.0 < n < math.inf:
        x = c + d / n * rho * draw(st.floats(min_value=0.0, max_value=0.99))
    dt = draw(st.one_of(st.just(0.02), st.floats(min_value=-1.0, max_value=1e3)))
    return dt, x, np.array(draw(vec)), c, np.array(draw(vec)), rho, draw(st.booleans())


@settings(max_examples=300, deadline=None, derandomize=True)
@given(data=st.data(), dim=st.sampled_from([2, 3]), params=_params, limits=_limits,
       t0=st.floats(min_value=-1e6, max_value=1e9), n_ticks=st.integers(1, 8))
def test_matches_the_numpy_reference_over_update_sequences(
        data, dim, params, limits, t0, n_ticks) -> None:
    f = FunnelController(params, limits, dim)
    ref = ReferenceFunnelController(params, limits, dim)
    t = t0
    for _ in range(n_ticks):
        dt, x, v, c, cv, rho, reset = data.draw(_tick(dim))
        if reset:  # γ's time origin and the p re-seed start again on this update
            f.reset()
            ref.reset()
        t += dt
        sample = tube(c, rho, cv, t_s=t)
        if data.draw(st.integers(0, 5)) == 0:  # a list is valid input too (the general path)
            x = x.tolist()
        out, ref_out = f.update(t, x, v, sample), ref.update(t, x, v, sample)
        dr = _cancellation_slack(params, limits, x, c, rho)
        _assert_matches_reference(out, ref_out, limits, dr, params, ref.last_gamma_mps)
        assert np.all(np.isfinite(out.command))
        event(f"outside={out.outside_tube} ref_sat={out.reference_saturated} "
              f"cmd_sat={out.command_saturated} violated={out.velocity_funnel_violated} "
              f"slack={'yes' if dr > 1e-12 else 'no'}")
        assert np.allclose(f.last_reference_mps, ref.last_reference_mps, rtol=_REL,
                           atol=1e-11 + dr)
        # the p re-seed, 1.25·max|w|, carries w's slack into γ
        assert math.isclose(f.last_gamma_mps, ref.last_gamma_mps, rel_tol=_REL,
                            abs_tol=2.5 * dr)
        assert math.isclose(f.gamma(t + 1.0), ref.gamma(t + 1.0), rel_tol=_REL,
                            abs_tol=2.5 * dr)


@pytest.mark.parametrize("limits", [VehicleLimits(1.0, 1.0, 1.0, 5.0, 42.0),
                                    VehicleLimits(5.0, 1.0, 1.0, 42.0, 1.0)])
def test_matches_the_reference_where_feedforward_cancels(limits) -> None:
    """σ̇ ≈ −cap·direction (ρ = 0: full speed to σ): r₂ ≈ 4 m/s out of ±42 000 m/s terms.

    Found by hypothesis: the two norms' last-bit difference is ~1.5e-11 in r₂ here, beyond
    1e-12 × the limits; within the cancellation slack, which is what this pins down."""
    params = FunnelParams(order=2, kappa1=1.0, kappa2=1.0, gamma_p_mps=5.0, gamma_q_mps=1.0,
                          gamma_mu_per_s=0.0, feedforward=True, boundary_eps=0.001)
    f = FunnelController(params, limits, 2)
    ref = ReferenceFunnelController(params, limits, 2)
    x, v, c, cv = np.array([-1.0, 0.0]), np.zeros(2), np.array([0.0, 1.16503348e-07]), np.array(
        [-41996.0, 0.0])
    sample = tube(c, 0.0, cv, t_s=0.02)
    out, ref_out = f.update(0.02, x, v, sample), ref.update(0.02, x, v, sample)
    dr = _cancellation_slack(params, limits, x, c, 0.0)
    assert 1e-11 < dr < 1e-10
    _assert_matches_reference(out, ref_out, limits, dr, params, ref.last_gamma_mps)
    assert np.allclose(f.last_reference_mps, ref.last_reference_mps, rtol=_REL, atol=1e-11 + dr)
    assert f.last_reference_mps[0] == pytest.approx(4.0, abs=1e-9)


def test_matches_the_reference_on_the_case_study_closed_loop() -> None:
    """Defaults, 3D, lag + bias loop of the stability tests: same command on every tick."""
    from stt_offboard.sim.scenarios import FUNNEL_ORDER2

    params = replace(FUNNEL_ORDER2, feedforward_smoothing=1.0)  # the reference predates C6
    f = FunnelController(params, QUAD, 3)
    ref = ReferenceFunnelController(params, QUAD, 3)
    x, v = np.array([0.5, -0.3, 0.4]), np.zeros(3)
    for k in range(300):
        t = k * 0.02
        sample = tube([0.3 * math.sin(t), 0.1 * t, -0.2], 0.9, [0.3 * math.cos(t), 0.1, 0.0], t)
        out, ref_out = f.update(t, x, v, sample), ref.update(t, x, v, sample)
        _assert_matches_reference(out, ref_out, QUAD)
        v = v + 0.02 * ref_out.command
        x = x + 0.02 * v


_BAD = [
    np.array([math.nan, 0.0, 0.0]), np.array([0.0, math.inf, 0.0]),
    np.array([0.0, 0.0, -math.inf]), np.zeros(2), np.zeros(4), np.zeros((1, 3)), np.zeros((3, 1)),
    [0.1, 0.2, 0.3], (1, 2, 3), np.array([1, 2, 3]), np.array([0.1, 0.2, 0.3], dtype=np.float32),
    np.array([1.0, 2.0, 3.0])[::-1], np.array([0.1, 0.2, 0.3], dtype=">f8"),
    np.array([[0.1, math.nan, 0.3]]), [math.nan, 0.0],
]


@pytest.mark.parametrize("which", ["position", "velocity", "centre", "centre_velocity"])
@pytest.mark.parametrize("bad", range(len(_BAD)))
def test_bad_and_unusual_inputs_are_handled_like_the_reference(
        which: str, bad: int) -> None:
    """Same ValueError message (shape / finiteness, naming the input) or the same output."""
    value = _BAD[bad]
    args = {"position": np.array([0.2, -0.1, 0.3]), "velocity": np.array([0.5, 0.0, -0.2]),
            "centre": np.zeros(3), "centre_velocity": np.array([0.1, 0.2, 0.0])}
    args[which] = value
    results = []
    for cls in (FunnelController, ReferenceFunnelController):
        f = cls(FunnelParams(order=2), QUAD, 3)
        sample = TubeSample(t_s=0.0, centre_m=args["centre"],
                            centre_velocity_mps=args["centre_velocity"], radius_m=0.9,
                            radius_rate_mps=0.0, phase="reach", active_obstacles=0,
                            certificate=CERT)
        try:
            results.append(f.update(0.0, args["position"], args["velocity"], sample))
        except ValueError as exc:
            results.append(str(exc))
    new, ref = results
    if isinstance(ref, str):
        assert new == ref
    else:
        _assert_matches_reference(new, ref, QUAD)


def test_first_bad_input_is_the_one_named() -> None:
    f = FunnelController(FunnelParams(), QUAD, 3)
    with pytest.raises(ValueError, match="funnel position_m must be finite"):
        f.update(0.0, np.array([math.nan, 0, 0]), np.zeros(2),
                 tube([0, 0, 0], 1.0, [math.inf, 0, 0]))
    with pytest.raises(ValueError, match="funnel t_s must be finite"):
        f.update(math.nan, np.zeros(3), np.zeros(3), tube([0, 0, 0]))
    with pytest.raises(ValueError, match=r"tube centre_velocity_mps must have 3 components"):
        f.update(0.0, np.zeros(3), np.zeros(3), tube([0, 0, 0], 1.0, [0.0, 0.0]))


_HUGE = 1.7e308


@pytest.mark.parametrize("dim", [2, 3])
def test_huge_finite_inputs_are_accepted_like_the_reference(dim: int) -> None:
    """Finite values whose sum overflows (the fast finiteness check) are still valid input."""
    params = FunnelParams(order=1)
    f = FunnelController(params, QUAD, dim)
    ref = ReferenceFunnelController(params, QUAD, dim)
    x, v = np.full(dim, 0.3), np.full(dim, _HUGE)
    sample = tube(np.zeros(dim), 0.9, np.full(dim, 1e308))
    _assert_matches_reference(f.update(0.0, x, v, sample), ref.update(0.0, x, v, sample), QUAD)


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("mu", [0.0, 0.5])
def test_finite_beyond_1e300_where_the_reference_was_not(
        order: int, mu: float) -> None:
    """x − σ, 1.25·|x₂ − r₂| and t − t₀ overflowing: the command stays finite and sane."""
    params = FunnelParams(order=order, gamma_mu_per_s=mu, feedforward=False)
    f = FunnelController(params, QUAD, 3)
    # x − σ overflows to inf: r₂ still points from x toward σ, at the speed limit
    out = f.update(-_HUGE, np.array([_HUGE, 0.0, 0.0]), np.array([-_HUGE, 0.0, _HUGE]),
                   tube([-_HUGE, 0.0, 0.0], 0.5))
    assert out.outside_tube and out.e1 == math.inf
    assert np.all(np.isfinite(out.command))
    if order == 1:
        assert out.command == pytest.approx([-2.5, 0.0, 0.0])
    else:  # p re-seeded from an error of ~1.7e308 (1.25× that overflows): γ stays finite
        assert math.isfinite(f.gamma(_HUGE)) and f.gamma(_HUGE) > 0.0
        out = f.update(_HUGE, np.zeros(3), np.array([2.0, 0.0, 0.0]), tube([0, 0, 0], 0.5))
        assert np.all(np.isfinite(out.command)) and math.isfinite(out.e2_max)
