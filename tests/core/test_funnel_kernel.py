"""The funnel's one implementation (funnel_kernel.py) compiled, against the same source run as
plain Python and against the numpy oracle (tests/core/_funnel_reference.py).

* Compiled vs uncompiled (``_plain_kernel.uncompiled``: what runs without numba): the same
  update sequences must agree to 1e-12 (relative, absolute floor 1e-12; in practice bit for
  bit), flags exactly, and so must the state the controller exposes (γ, its origin and the
  re-seeded p through ``gamma()``, ``last_gamma_mps``, ``last_reference_mps``), over the
  extremes the law guards against: components up to ±1.7e308 and down to subnormals, x on,
  just inside and past the tube's surface, at σ, ρ ≤ 0 / tiny / huge / non-finite, both orders
  and dims, feedforward on and off, random gains and limits, resets, time running backwards,
  stale and overflowing t − t₀. This is where numba's semantics (types, libm, error model)
  could part from Python's.
* Against the oracle (independent numpy code; it predates C6, so α = 1, and is not finite
  past ~1e300): a closed loop, inputs the kernel does not take as they are (lists, float32,
  read-only, strided, 2-D, odd scalars) and rejected ones (non-finite: the same error,
  state untouched). ``test_funnel.py`` compares with it over random finite sequences.
"""

from __future__ import annotations

import copy
import math
import pickle
import sys

import numpy as np
import pytest
from _funnel_reference import ReferenceFunnelController  # test-only numpy oracle
from _plain_kernel import uncompiled
from hypothesis import given, settings
from hypothesis import strategies as st
from test_funnel import QUAD, _limits, funnel_params  # shared strategies and limits

from stt_offboard.core import funnel as funnel_module
from stt_offboard.core import funnel_kernel
from stt_offboard.core._jit import HAVE_NUMBA
from stt_offboard.core.funnel import FunnelController
from stt_offboard.core.types import (
    FunnelOutput,
    FunnelParams,
    TubeCertificate,
    TubeSample,
    VehicleLimits,
)

_PLAIN = uncompiled(funnel_kernel)  # the kernel's source, run as plain Python
CERT = TubeCertificate(True, True, True, 1.0, 1.0, 1, False, False)
_TOL = 1e-12
_FLAGS = ("outside_tube", "velocity_funnel_violated", "reference_saturated", "command_saturated")


def _sample(c, cv, rho, t_s: float = 0.0) -> TubeSample:
    return TubeSample(t_s=t_s, centre_m=c, centre_velocity_mps=cv, radius_m=rho,
                      radius_rate_mps=0.0, phase="reach", active_obstacles=0, certificate=CERT)


def _close(a: float, b: float) -> bool:
    if math.isinf(a) or math.isinf(b):
        return a == b
    return math.isclose(a, b, rel_tol=_TOL, abs_tol=_TOL)


def assert_same(fast: FunnelOutput, ref: FunnelOutput) -> None:
    """Every FunnelOutput field: values to 1e-12, flags identical (the oracle's np.bool_ as
    bool), same types."""
    assert type(fast) is FunnelOutput and type(ref) is FunnelOutput
    assert fast.command.shape == ref.command.shape and fast.command.dtype == np.float64
    assert all(_close(a, b) for a, b in zip(fast.command.tolist(), ref.command.tolist(),
                                            strict=True)), (fast, ref)
    assert type(fast.e1) is float and type(fast.e2_max) is float, fast
    assert _close(fast.e1, ref.e1) and _close(fast.e2_max, ref.e2_max), (fast, ref)
    for flag in _FLAGS:
        assert getattr(fast, flag) is bool(getattr(ref, flag)), (flag, fast, ref)


def assert_same_state(fast: FunnelController, ref: FunnelController, t_s: float) -> None:
    assert all(_close(a, b) for a, b in zip(fast.last_reference_mps.tolist(),
                                            ref.last_reference_mps.tolist(), strict=True))
    assert fast.last_reference_mps.shape == (ref.dim,)
    assert _close(fast.last_gamma_mps, ref.last_gamma_mps)
    for t in (t_s, t_s + 1.0):
        assert _close(fast.gamma(t), ref.gamma(t)), (t, fast.gamma(t), ref.gamma(t))


def plain_pair(params: FunnelParams, limits: VehicleLimits, dim: int):
    """(the controller, the same controller on the uncompiled kernel)."""
    fast = FunnelController(params, limits, dim)
    plain = FunnelController(params, limits, dim)
    plain._entry = _PLAIN.funnel_update
    assert fast.kernel == ("numba" if HAVE_NUMBA else "python")
    return fast, plain


def pair(params: FunnelParams, limits: VehicleLimits, dim: int):
    """(the controller, the numpy oracle)."""
    return FunnelController(params, limits, dim), ReferenceFunnelController(params, limits, dim)


def step_both(fast, ref, t, x, v, sample):
    """One update on both; a rejected input must be rejected alike (same message)."""
    try:
        want = ref.update(t, x, v, sample)
    except ValueError as exc:
        with pytest.raises(ValueError) as got:
            fast.update(t, x, v, sample)
        assert str(got.value) == str(exc)
        return None
    out = fast.update(t, x, v, sample)
    assert_same(out, want)
    return out


# --- the norm ------------------------------------------------------------------------------

def test_hypot3_is_pythons_hypot() -> None:
    """CPython 3.11's algorithm: bit-identical there, within an ulp of other versions."""
    rng = np.random.default_rng(7)
    exact = sys.version_info[:2] == (3, 11)
    special = [0.0, -0.0, 5e-324, 1e-310, 2.2e-308, 1e-300, 1.0, 1.7e308, math.inf, -math.inf]
    for k in range(20000):
        if k < 1000:
            a, b, c = (float(rng.choice(special)) for _ in range(3))
        else:
            a, b, c = (float(s) for s in rng.uniform(-1, 1, 3) * 10.0 ** rng.uniform(-320, 308, 3))
        for got, want in ((funnel_kernel._hypot3(a, b, c), math.hypot(a, b, c)),
                          (funnel_kernel._hypot3(a, b, 0.0), math.hypot(a, b))):
            if exact:
                assert got == want, (a, b, c, got, want)
            else:
                assert abs(got - want) <= math.ulp(want), (a, b, c, got, want)
    assert math.isnan(funnel_kernel._hypot3(math.nan, 1.0, 0.0))
    assert funnel_kernel._hypot3(math.nan, math.inf, 0.0) == math.inf  # as math.hypot


# --- random update sequences ---------------------------------------------------------------

_any = st.floats(min_value=-1.7e308, max_value=1.7e308, allow_nan=False, allow_infinity=False)
_component = st.one_of(
    st.floats(min_value=-3.0, max_value=3.0), _any, st.floats(min_value=-1e-300, max_value=1e-300),
    st.sampled_from([0.0, -0.0, 5e-324, -5e-324, 1e-300, 2.5, 2.51, -2.0, 2.02, 1e300, -1e300,
                     1.7e308, -1.7e308]))
_radius = st.one_of(
    st.floats(min_value=0.05, max_value=2.0), st.floats(min_value=-1.0, max_value=1e6),
    st.sampled_from([0.0, -0.0, -1.0, 5e-324, 1e-300, 1e300, math.inf, -math.inf, math.nan]))
_params = funnel_params((1e-3, 1e-2, 0.1, 0.499))
# where x sits relative to the tube's surface: e₁ = factor (when ρ and x − σ allow it)
_E1 = st.sampled_from([0.0, 0.5, 0.9, 0.999, 1.0 - 1e-12, 1.0, 1.0 + 1e-12, 1.001, 1.5, 10.0])


def _as(kind: str, a: np.ndarray):
    if kind == "list":
        return a.tolist()
    if kind == "float32":
        with np.errstate(over="ignore"):  # huge values become ±inf: rejected by both kernels
            return a.astype(np.float32)
    if kind == "readonly":
        a = a.copy()
        a.flags.writeable = False
        return a
    if kind == "strided":
        return np.repeat(a, 2)[::2]
    if kind == "2d":
        return a[None, :]
    return a


@st.composite
def _tick(draw, dim: int):
    vec = st.lists(_component, min_size=dim, max_size=dim)
    x, c = np.array(draw(vec)), np.array(draw(vec))
    rho = draw(_radius)
    where = draw(st.sampled_from(["free", "free", "surface", "centre"]))
    with np.errstate(over="ignore"):
        d = x - c if np.all(np.abs(x - c) < 1e150) else None
    n = float(np.hypot.reduce(d)) if d is not None else math.inf
    if where == "surface" and math.isfinite(rho) and 0.0 < rho < 1e6 and 0.0 < n < math.inf:
        x = c + d / n * rho * draw(_E1)
    elif where == "centre":
        x = c.copy()
    vecs = [x, np.array(draw(vec)), c, np.array(draw(vec))]
    kinds = [draw(st.sampled_from(["array"] * 6 + ["list", "float32", "readonly", "strided",
                                                   "2d"])) for _ in range(4)]
    if draw(st.integers(0, 7)) == 0:  # a rejected input in the middle of a sequence
        k = draw(st.integers(0, 3))
        vecs[k][draw(st.integers(0, dim - 1))] = draw(
            st.sampled_from([math.nan, math.inf, -math.inf]))
        kinds[k] = "array"
    dt = draw(st.one_of(st.just(0.02), st.just(0.0), st.floats(min_value=-1.0, max_value=1e3),
                        st.sampled_from([1e300, -1e300])))
    x, v, c, cv = (_as(kind, a) for kind, a in zip(kinds, vecs, strict=True))
    return dt, x, v, c, cv, rho, draw(st.booleans())


@settings(max_examples=500, deadline=None, derandomize=True)
@given(data=st.data(), dim=st.sampled_from([2, 3]), params=_params, limits=_limits,
       t0=st.one_of(st.floats(min_value=-1e6, max_value=1e9), st.sampled_from([-1e308, 1e308])),
       n_ticks=st.integers(1, 10))
def test_compiled_and_plain_agree_over_update_sequences(data, dim, params, limits, t0,
                                                        n_ticks) -> None:
    fast, ref = plain_pair(params, limits, dim)
    assert_same_state(fast, ref, t0)
    t = t0
    for _ in range(n_ticks):
        dt, x, v, c, cv, rho, reset = data.draw(_tick(dim))
        if reset:  # γ's time origin and the p re-seed start again on this update
            fast.reset()
            ref.reset()
        t = t + dt if math.isfinite(t + dt) else t
        sample = _sample(c, cv, rho, t)
        out = step_both(fast, ref, t, x, v, sample)
        if out is not None:
            assert np.all(np.isfinite(out.command))
        assert_same_state(fast, ref, t)


def test_kernel_and_oracle_agree_on_a_closed_loop() -> None:
    """Defaults (α = 1: the oracle predates C6), both dims and orders: the kernel's loop is fed
    its own commands (as in flight)."""
    from dataclasses import replace

    from stt_offboard.sim.scenarios import FUNNEL_ORDER1, FUNNEL_ORDER2

    for dim in (2, 3):
        for params in (FUNNEL_ORDER1, FUNNEL_ORDER2):
            fast, ref = pair(replace(params, feedforward_smoothing=1.0), QUAD, dim)
            x, v = np.full(dim, 0.4), np.zeros(dim)
            for k in range(400):
                t = k * 0.02
                c = np.array([0.3 * math.sin(t), 0.1 * t, -0.2][:dim])
                cv = np.array([0.3 * math.cos(t), 0.1, 0.0][:dim])
                out = step_both(fast, ref, t, x, v, _sample(c, cv, 0.6 - 0.2 * math.sin(t), t))
                assert_same_state(fast, ref, t)
                if params.order == 1:
                    x = x + 0.02 * out.command
                else:
                    v = v + 0.02 * out.command
                    x = x + 0.02 * v


# --- inputs the kernel does not take as they are ---------------------------------------------

def _odd_inputs(dim: int):
    base = np.linspace(0.1, 0.3, dim)
    unaligned = np.frombuffer(b"\0" + base.tobytes(), dtype=np.float64, offset=1)
    yield "list", base.tolist()
    yield "tuple", tuple(base.tolist())
    yield "float32", base.astype(np.float32)
    yield "int", np.arange(dim)
    yield "big-endian", base.astype(">f8")
    yield "readonly", _as("readonly", base)
    yield "strided", _as("strided", base)
    yield "reversed", base[::-1]
    yield "row", base[None, :]
    yield "column", base[:, None]
    yield "unaligned", unaligned


class _Sub(np.ndarray):
    pass


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not available: nothing compiles")
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("order", [1, 2])
def test_odd_inputs_give_the_reference_result_without_compiling(dim: int, order: int) -> None:
    params = FunnelParams(order=order)
    signatures = len(funnel_kernel.funnel_update.signatures)
    assert signatures == 1  # warm_up: read-only float64 1-d vectors of any stride
    odd = [*list(_odd_inputs(dim)), ("subclass", np.linspace(0.1, 0.3, dim).view(_Sub))]
    for which in range(4):
        for _name, value in odd:
            fast, ref = pair(params, QUAD, dim)
            args = [np.full(dim, 0.25), np.full(dim, -0.5), np.zeros(dim), np.full(dim, 0.2)]
            args[which] = value
            for t, rho in ((0.0, 0.9), (1, 1), (np.float64(2.0), np.float32(0.5)), (True, True)):
                sample = _sample(args[2], args[3], rho, float(t))
                step_both(fast, ref, t, args[0], args[1], sample)
                assert_same_state(fast, ref, float(t))
    assert len(funnel_kernel.funnel_update.signatures) == signatures


def test_odd_scalars_are_handled_like_the_reference() -> None:
    fast, ref = pair(FunnelParams(), QUAD, 3)
    x, v = np.full(3, 0.25), np.full(3, -0.5)
    from fractions import Fraction

    for t, rho in ((Fraction(1, 3), 0.9), (0.5, Fraction(1, 2)), (np.array(0.75), 0.9),
                   (1.0, np.array(0.9))):
        step_both(fast, ref, t, x, v, _sample(np.zeros(3), np.zeros(3), rho, 0.0))
    for t, rho, exc in ((None, 0.9, TypeError), (10**400, 0.9, OverflowError),
                        (0.0, None, TypeError), (0.0, 1j, TypeError)):
        for f in (ref, fast):
            with pytest.raises(exc):
                f.update(t, x, v, _sample(np.zeros(3), np.zeros(3), rho, 0.0))
    assert_same_state(fast, ref, 1.0)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("order", [1, 2])
def test_every_non_finite_component_is_rejected_alike(dim: int, order: int) -> None:
    """Each vector, each component, NaN and ±inf, t_s too: same ValueError, nothing changed."""
    fast, ref = pair(FunnelParams(order=order), QUAD, dim)
    good = [np.full(dim, 0.25), np.full(dim, -0.5), np.zeros(dim), np.full(dim, 0.2)]
    for k in range(4):
        for i in range(dim):
            for bad in (math.nan, math.inf, -math.inf):
                args = [a.copy() for a in good]
                args[k][i] = bad
                sample = _sample(args[2], args[3], 0.9)
                assert step_both(fast, ref, 0.0, args[0], args[1], sample) is None
    for t in (math.nan, math.inf, -math.inf):
        assert step_both(fast, ref, t, good[0], good[1], _sample(good[2], good[3], 0.9)) is None
    assert_same_state(fast, ref, 0.0)
    assert fast.gamma(5.0) == FunnelParams().gamma_p_mps  # no update got through
    step_both(fast, ref, 0.0, good[0], good[1], _sample(good[2], good[3], 0.9))
    assert_same_state(fast, ref, 0.0)


def test_a_rejected_input_leaves_the_state_alone() -> None:
    fast, ref = pair(FunnelParams(order=2), QUAD, 3)
    good = _sample(np.zeros(3), np.zeros(3), 0.9)
    bad = _sample(np.zeros(3), np.array([0.0, math.nan, 0.0]), 0.9)
    for f in (fast, ref):
        with pytest.raises(ValueError, match="tube centre_velocity_mps must be finite"):
            f.update(0.0, np.zeros(3), np.full(3, 9.0), bad)  # would re-seed p = 11.25
        with pytest.raises(ValueError, match="funnel t_s must be finite"):
            f.update(math.inf, np.zeros(3), np.full(3, 9.0), good)
    assert fast.gamma(0.0) == ref.gamma(0.0) == FunnelParams().gamma_p_mps
    step_both(fast, ref, 1.0, np.zeros(3), np.full(3, 0.5), good)
    assert_same_state(fast, ref, 1.0)


# --- the output object and warm-up -----------------------------------------------------------

def test_fast_output_construction_builds_a_complete_funnel_output() -> None:
    assert funnel_module._FAST_OUTPUT  # the current FunnelOutput qualifies
    fast, _ = pair(FunnelParams(), QUAD, 3)
    out = fast.update(0.0, np.full(3, 0.3), np.zeros(3), _sample(np.zeros(3), np.zeros(3), 0.9))
    plain = FunnelOutput(out.command, out.e1, out.e2_max, out.outside_tube,
                         out.velocity_funnel_violated, out.reference_saturated,
                         out.command_saturated)
    assert out == plain and repr(out) == repr(plain)
    assert repr(copy.copy(out)) == repr(out) == repr(pickle.loads(pickle.dumps(out)))
    with pytest.raises(AttributeError):
        out.e1 = 0.0  # type: ignore[misc]  # still frozen


@pytest.mark.skipif(not HAVE_NUMBA, reason="numba not available: nothing compiles")
def test_warm_up_is_idempotent_and_compiles_nothing_more() -> None:
    funnel_module.warm_up()
    funnel_module.warm_up()
    assert len(funnel_kernel.funnel_update.signatures) == 1
    # the compiled specialisation's entry point, not the dispatcher (numba internals: if a
    # numba release drops them, the controller still works through the dispatcher, slower)
    entry = funnel_kernel.fast_entry()
    assert entry is not funnel_kernel.funnel_update and callable(entry)
    assert FunnelController(FunnelParams(), QUAD, 3)._entry is entry


def test_a_controller_survives_pickle_and_deepcopy_mid_sequence() -> None:
    fast, ref = pair(FunnelParams(order=2), QUAD, 3)
    sample = _sample(np.zeros(3), np.array([0.3, 0.0, 0.1]), 0.9)
    step_both(fast, ref, 0.0, np.full(3, 0.2), np.full(3, 3.0), sample)  # t₀ and p re-seeded
    for twin in (pickle.loads(pickle.dumps(fast)), copy.deepcopy(fast)):
        assert twin.kernel == fast.kernel and twin._entry is fast._entry
        assert_same_state(twin, ref, 0.5)
        assert_same(twin.update(0.5, np.full(3, 0.1), np.full(3, 1.0), sample),
                    fast.update(0.5, np.full(3, 0.1), np.full(3, 1.0), sample))
        assert_same_state(twin, fast, 0.5)


def test_the_comparison_detects_a_one_in_a_billion_difference() -> None:
    """The equality check can fail: a 1e-9 relative change of κ₁ is caught."""
    from dataclasses import replace

    params = FunnelParams(order=1, feedforward=False)
    fast = FunnelController(params, QUAD, 3)
    ref = ReferenceFunnelController(replace(params, kappa1=params.kappa1 * (1 + 1e-9)), QUAD, 3)
    sample = _sample(np.zeros(3), np.zeros(3), 0.9)
    with pytest.raises(AssertionError):
        step_both(fast, ref, 0.0, np.array([0.1, 0.2, 0.05]), np.zeros(3), sample)
