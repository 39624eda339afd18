"""The funnel law, ``FunnelController.update``'s one implementation (paper §4, eq. (18)).

Compiled with numba when it imports (``_jit.kernel``); without numba
(``STT_OFFBOARD_NO_NUMBA=1`` or not installed) the same functions run as plain Python on
Python floats, with the same results (tests/core/test_funnel_kernel.py, the subprocess
test). ``funnel.py`` wraps it: validation and conversion of odd inputs, the output object,
the feedforward filter (C6). The test oracle is ``tests/core/_funnel_reference.py`` (numpy,
independent); a change to the law goes here and is checked against it.

The pieces, in the order of a tick: ``_all_finite`` (the inputs), ``_position_reference``
(stage 1), ``_speed_limits``, ``_reseeded_p`` and ``_gamma`` (the velocity funnel γ(t)),
``_box_funnel_axis`` (stage 2 per axis), ``_accel_limits``.

Everything the kernel reads about the controller lives in one float64 array ``buf`` built by
``FunnelController`` (layout below): the constants of a tick (the gains, limits, p, the p
margin and the p cap: passed in, so that a change in funnel.py cannot leave a stale value in
numba's on-disk cache) and the state (γ's time origin t₀, the re-seeded p, the last γ and the
last velocity reference r₂). The kernel writes the command into ``out`` (allocated by the
caller: cheaper than returning a numba-allocated array) and returns ``(status, e1, e2_max,
outside_tube, velocity_funnel_violated, reference_saturated, command_saturated)``.
``status`` ≠ 0 means an input the controller rejects (t_s or a vector component non-finite, a
vector without ``dim`` components): nothing was computed or changed, and the caller runs its
validation for the error message.

Norms: ``_hypot3`` is CPython 3.11's ``math.hypot`` (Modules/mathmodule.c, ``vector_norm``),
ported: numba's ``math.hypot`` is libm's and can differ in the last bit, which could flip a
flag exactly at a threshold; the port gives the compiled and the plain-Python run the same
norm (bit-identical to ``math.hypot`` on 3.11, tested, within an ulp of later versions).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from math import copysign, exp, frexp, isfinite, isinf, isnan, ldexp, log, sqrt

import numpy as np

from stt_offboard.core._jit import HAVE_NUMBA, kernel, release_link_ir, widest_array
from stt_offboard.core.types import FloatArray

# --- layout of ``buf`` ----------------------------------------------------------------------
# constants (written once by FunnelController.__init__)
DIM = 0  # 2.0 or 3.0
ORDER = 1  # 1.0 or 2.0
FEEDFORWARD = 2  # 1.0 / 0.0
KAPPA1 = 3
NEG_KAPPA2 = 4  # −κ₂
GAMMA_Q = 5
GAMMA_MU = 6
E_MAX = 7  # 1 − boundary_eps
CAP = 8  # _CAP_FACTOR · max(speed limits)
SPEED_XY = 9
SPEED_Z = 10
ACCEL_XY = 11
ACCEL_UP = 12  # −accel_max_up (NED: up is −z)
ACCEL_DOWN = 13
GAMMA_P = 14  # params.gamma_p_mps
P_MARGIN = 15  # funnel.py _P_MARGIN
P_MAX = 16  # funnel.py _P_MAX
# state (reset by FunnelController.reset)
T0_SET = 17  # 0.0: no update since the reset (γ's origin t₀ not set)
T0 = 18  # t₀
P_EFF = 19  # p, re-seeded on the first update (C4)
LAST_GAMMA = 20
REF = 21  # r₂ of the last update: REF, REF + 1, REF + 2 (z = 0 in 2D)
BUF_SIZE = 24

STATUS_OK = 0
STATUS_BAD_INPUT = 1

_T27 = 134217729.0  # 2**27 + 1, Veltkamp's splitting constant


@kernel
def _hypot3(a: float, b: float, c: float) -> float:
    """``math.hypot(a, b, c)`` as CPython 3.11 computes it (``vector_norm``); c = 0 gives
    ``math.hypot(a, b)`` (a zero component adds exact zeros to every accumulator)."""
    a, b, c = abs(a), abs(b), abs(c)
    found_nan = isnan(a) or isnan(b) or isnan(c)
    mx = 0.0
    if a > mx:
        mx = a
    if b > mx:
        mx = b
    if c > mx:
        mx = c
    if isinf(mx):
        return mx
    if found_nan:
        return math.nan
    if mx == 0.0:
        return mx
    max_e = frexp(mx)[1]
    csum = 1.0
    frac1 = 0.0
    frac2 = 0.0
    frac3 = 0.0
    if max_e < -1023:  # ldexp(1.0, -max_e) would overflow: divide by max instead
        for x in (a, b, c):
            x = x / mx
            x = x * x
            oldcsum = csum
            csum += x
            frac1 += (oldcsum - csum) + x
        return mx * sqrt(csum - 1.0 + frac1)
    scale = ldexp(1.0, -max_e)
    for x in (a, b, c):
        x = x * scale  # lossless scaling
        t = x * _T27
        hi = t - (t - x)
        lo = x - hi
        x = hi * hi
        oldcsum = csum
        csum += x
        frac1 += (oldcsum - csum) + x
        x = 2.0 * hi * lo
        oldcsum = csum
        csum += x
        frac2 += (oldcsum - csum) + x
        frac3 += lo * lo
    h = sqrt(csum - 1.0 + (frac1 + frac2 + frac3))
    x = h
    t = x * _T27
    hi = t - (t - x)
    lo = x - hi
    x = -hi * hi
    oldcsum = csum
    csum += x
    frac1 += (oldcsum - csum) + x
    x = -2.0 * hi * lo
    oldcsum = csum
    csum += x
    frac2 += (oldcsum - csum) + x
    x = -lo * lo
    oldcsum = csum
    csum += x
    frac3 += (oldcsum - csum) + x
    x = csum - 1.0 + (frac1 + frac2 + frac3)
    return (h + x / (2.0 * h)) / scale  # differential correction


@kernel
def _all_finite(x0: float, x1: float, x2: float, v0: float, v1: float, v2: float, s0: float,
                s1: float, s2: float, d0: float, d1: float, d2: float) -> bool:
    """Whether x, v, σ, σ̇ (12 components) are all finite."""
    return (isfinite(x0) and isfinite(x1) and isfinite(x2) and isfinite(v0) and isfinite(v1)
            and isfinite(v2) and isfinite(s0) and isfinite(s1) and isfinite(s2)
            and isfinite(d0) and isfinite(d1) and isfinite(d2))


@kernel
def _position_reference(
    x0: float, x1: float, x2: float, s0: float, s1: float, s2: float, d0: float, d1: float,
    d2: float, rho: float, feedforward: bool, k1: float, cap: float, e_max: float,
) -> tuple[float, float, float, float]:
    """Stage 1, the ball funnel (eq. (18), first line): r₂ = −κ₁ ε₁ (x − σ) [+ σ̇] with
    ε₁ = ln((1 + e₁)/(1 − e₁)), e₁ = ‖x − σ‖/ρ clamped to 1 − ε_b; magnitude and σ̇ capped
    at ``cap``. Returns (r₂ before the speed limits, e₁ unclamped; ∞ for a degenerate ρ)."""
    err0, err1, err2 = x0 - s0, x1 - s1, x2 - s2
    dist = _hypot3(err0, err1, err2)
    if dist == math.inf:  # x − σ overflowed: its direction from the halved inputs
        err0, err1, err2 = 0.5 * x0 - 0.5 * s0, 0.5 * x1 - 0.5 * s1, 0.5 * x2 - 0.5 * s2
        unit = _hypot3(err0, err1, err2)
    else:
        unit = dist
    if feedforward:
        f0 = -cap if d0 < -cap else (cap if d0 > cap else d0)
        f1 = -cap if d1 < -cap else (cap if d1 > cap else d1)
        f2 = -cap if d2 < -cap else (cap if d2 > cap else d2)
    else:
        f0 = f1 = f2 = 0.0
    if not (isfinite(rho) and rho > 0.0):  # degenerate tube: "outside", full speed to σ
        e1 = math.inf
        magnitude = cap
    else:
        e1 = dist / rho
        e1c = e_max if e1 > e_max else e1
        eps1 = log((1.0 + e1c) / (1.0 - e1c))
        magnitude = k1 * eps1 * dist
        if magnitude > cap:
            magnitude = cap
    if unit > 0.0:
        return (f0 + magnitude * (-err0 / unit), f1 + magnitude * (-err1 / unit),
                f2 + magnitude * (-err2 / unit), e1)
    return f0, f1, f2, e1  # x = σ: no direction, r₂ = σ̇ (or 0)


@kernel
def _speed_limits(r0: float, r1: float, r2: float, v_xy: float, v_z: float,
                  dim: int) -> tuple[float, float, float, bool]:
    """r₂ within the speed limits: horizontal norm, then |v_z| (3D); True when clipped."""
    ref_sat = False
    nxy = _hypot3(r0, r1, 0.0)
    if nxy > v_xy:
        scale = v_xy / nxy
        r0 *= scale
        r1 *= scale
        ref_sat = True
    if dim == 3 and abs(r2) > v_z:
        r2 = copysign(v_z, r2)
        ref_sat = True
    return r0, r1, r2, ref_sat


@kernel
def _reseeded_p(w0: float, w1: float, w2: float, p: float, margin: float,
                p_max: float) -> float:
    """p for γ's first update: min(max(p, 1.25·max|w|), P_MAX), w = x₂ − r₂, so that
    |x₂(0) − r₂(0)| ≤ p (Theorem 4.1); builtin min/max semantics (the first of equals)."""
    worst = abs(w0)
    if abs(w1) > worst:
        worst = abs(w1)
    if abs(w2) > worst:
        worst = abs(w2)
    seeded = margin * worst
    if seeded > p:
        p = seeded
    if p_max < p:
        p = p_max
    return p


@kernel
def _gamma(t_s: float, t0_s: float, p: float, q: float, mu: float) -> float:
    """γ(t) = (p − q) e^{−μ (t − t₀)} + q, as ``FunnelController.gamma``."""
    elapsed = t_s - t0_s
    decay = exp(-mu * elapsed) if mu > 0.0 and elapsed > 0.0 else 1.0
    return (p - q) * decay + q


@kernel
def _box_funnel_axis(w: float, g: float, e_max: float, neg_k2: float) -> float:
    """Stage 2 on one axis (eq. (18), second line): e₂ = w/γ clamped to ±(1 − ε_b),
    u = −κ₂ ξ₂ ε₂ with ξ₂ = 4/(γ (1 − e₂²)), ε₂ = ln((1 + e₂)/(1 − e₂))."""
    e2 = w / g
    lo = -e_max
    c = lo if e2 < lo else (e_max if e2 > e_max else e2)
    return neg_k2 * (4.0 / (g * (1.0 - c * c))) * log((1.0 + c) / (1.0 - c))


@kernel
def _accel_limits(u0: float, u1: float, u2: float, a_xy: float, a_up: float, a_down: float,
                  dim: int) -> tuple[float, float, float, bool]:
    """u within the acceleration limits; True when clipped. Per horizontal axis first, then
    the horizontal norm: at a clamped box funnel one axis' raw command is ~10⁴ m/s², and
    scaling the raw vector would zero the other axis even if its error is large too. Then
    up/down separately (NED: up is −z, ``a_up`` < 0), 3D only."""
    a0 = -a_xy if u0 < -a_xy else (a_xy if u0 > a_xy else u0)
    a1 = -a_xy if u1 < -a_xy else (a_xy if u1 > a_xy else u1)
    cmd_sat = a0 != u0 or a1 != u1
    nxy = _hypot3(a0, a1, 0.0)
    if nxy > a_xy:
        scale = a_xy / nxy
        a0 *= scale
        a1 *= scale
        cmd_sat = True
    a2 = u2
    if dim == 3:
        a2 = a_up if u2 < a_up else (a_down if u2 > a_down else u2)
        cmd_sat = cmd_sat or a2 != u2
    return a0, a1, a2, cmd_sat


@kernel
def funnel_update(
    t_s: float, x: FloatArray, v: FloatArray, c: FloatArray, cv: FloatArray, rho: float,
    buf: FloatArray, out: FloatArray,
) -> tuple[int, float, float, bool, bool, bool, bool]:
    """One tick of eq. (18); see the module docstring for the arguments and the result.
    The pieces take and return floats (no arrays: no reference counting between them);
    ``float()`` is a no-op compiled and gives the plain-Python run Python floats."""
    dim = 3 if buf[DIM] == 3.0 else 2
    bad = (STATUS_BAD_INPUT, 0.0, 0.0, False, False, False, False)
    if not isfinite(t_s) or (x.shape[0] != dim or v.shape[0] != dim or c.shape[0] != dim
                             or cv.shape[0] != dim or out.shape[0] != dim):
        return bad
    x0, x1, v0, v1 = float(x[0]), float(x[1]), float(v[0]), float(v[1])
    s0, s1, d0, d1 = float(c[0]), float(c[1]), float(cv[0]), float(cv[1])
    if dim == 3:
        x2, v2, s2, d2 = float(x[2]), float(v[2]), float(c[2]), float(cv[2])
    else:
        x2 = v2 = s2 = d2 = 0.0
    if not _all_finite(x0, x1, x2, v0, v1, v2, s0, s1, s2, d0, d1, d2):
        return bad
    t_s = float(t_s)
    e_max = float(buf[E_MAX])
    r0, r1, r2, e1 = _position_reference(
        x0, x1, x2, s0, s1, s2, d0, d1, d2, float(rho), buf[FEEDFORWARD] != 0.0,
        float(buf[KAPPA1]), float(buf[CAP]), e_max)
    r0, r1, r2, ref_sat = _speed_limits(r0, r1, r2, float(buf[SPEED_XY]), float(buf[SPEED_Z]),
                                        dim)
    outside = e1 >= e_max
    buf[REF] = r0
    buf[REF + 1] = r1
    buf[REF + 2] = r2
    if buf[ORDER] == 1.0:  # order 1: the velocity reference r₂ is the command
        u0, u1, u2, e2_max, cmd_sat = r0, r1, r2, 0.0, ref_sat
    else:  # stage 2: box funnel on the velocity error w = x₂ − r₂, per axis
        w0, w1, w2 = v0 - r0, v1 - r1, v2 - r2
        if buf[T0_SET] == 0.0:  # γ's time origin: this update
            buf[T0_SET] = 1.0
            buf[T0] = t_s
            buf[P_EFF] = _reseeded_p(w0, w1, w2, float(buf[GAMMA_P]), float(buf[P_MARGIN]),
                                     float(buf[P_MAX]))
        g = _gamma(t_s, float(buf[T0]), float(buf[P_EFF]), float(buf[GAMMA_Q]),
                   float(buf[GAMMA_MU]))
        buf[LAST_GAMMA] = g
        m0, m1, m2 = abs(w0 / g), abs(w1 / g), abs(w2 / g)
        e2_max = m0 if m0 >= m1 and m0 >= m2 else (m1 if m1 >= m2 else m2)
        neg_k2 = float(buf[NEG_KAPPA2])
        u0, u1, u2, cmd_sat = _accel_limits(
            _box_funnel_axis(w0, g, e_max, neg_k2), _box_funnel_axis(w1, g, e_max, neg_k2),
            _box_funnel_axis(w2, g, e_max, neg_k2), float(buf[ACCEL_XY]),
            float(buf[ACCEL_UP]), float(buf[ACCEL_DOWN]), dim)
    out[0] = u0
    out[1] = u1
    if dim == 3:
        out[2] = u2
    return STATUS_OK, e1, e2_max, outside, e2_max >= e_max, ref_sat, cmd_sat


_warm = False
_entry: Callable[..., tuple[int, float, float, bool, bool, bool, bool]] = funnel_update


def warm_up() -> None:
    """Compile (or load from numba's disk cache) the one specialisation ``FunnelController``
    uses, then freeze the dispatcher: from then on an argument of another type (float32
    arrays, lists, ...) raises ``TypeError`` instead of compiling at run time, and
    ``FunnelController`` takes its converting path. Idempotent; a no-op without numba (then
    ``fast_entry`` is the plain-Python ``funnel_update``).

    The specialisation takes the four vectors as read-only float64 1-d arrays of any stride,
    so writable, read-only, contiguous and strided vectors all fit it.
    """
    global _warm, _entry
    if _warm or not HAVE_NUMBA:
        return
    vecs = [widest_array(np.zeros(3)) for _ in range(4)]
    buf = np.zeros(BUF_SIZE)
    buf[DIM] = 3.0
    funnel_update(0.0, vecs[0], vecs[1], vecs[2], vecs[3], 1.0, buf, np.empty(3))
    _hypot3(3.0, 4.0, 0.0)
    getattr(funnel_update, "disable_compile")()  # noqa: B009 - numba Dispatcher, not typed
    release_link_ir(funnel_update)
    # The compiled specialisation's own entry point (what the dispatcher calls once it has
    # matched the argument types) skips the dispatcher's type matching, ~0.2 µs of a ~0.7 µs
    # call. It converts its arguments as the signature says without checking an array's
    # dtype or ndim: ``fast_entry`` callers guarantee float64 1-d ndarrays (funnel.py).
    overloads = getattr(funnel_update, "overloads", {})
    entry = getattr(next(iter(overloads.values())), "entry_point", None) if len(
        overloads) == 1 else None
    _entry = entry if callable(entry) else funnel_update
    _warm = True


def fast_entry() -> Callable[..., tuple[int, float, float, bool, bool, bool, bool]]:
    """``funnel_update`` for exact float64 1-d ndarray vectors (see ``warm_up``); any argument
    it cannot convert (a scalar that is not a number, ...) raises before the kernel runs."""
    return _entry
