"""Compiled (numba) kernel of ``FunnelController.update`` (paper §4, eq. (18)).

A line-by-line translation of the float path in ``stt_offboard/core/funnel.py``
(``FunnelController._update_float``): same order of operations, same clamps, caps, guards and
saturation order, so that the two agree to the last bit wherever libm's ``log``/``exp`` do (the
equivalence tests allow 1e-12). **Any change to the law in funnel.py must be mirrored here**;
the comments name the place in funnel.py each block translates.

Everything the kernel reads about the controller lives in one float64 array ``buf`` built by
``FunnelController`` (layout below): the constants of a tick (funnel.py ``self._constants`` plus
p, the p margin and the p cap, so that a change in funnel.py cannot leave a stale value in
numba's on-disk cache) and the state the float path keeps in attributes (γ's time origin t₀,
the re-seeded p, the last γ and the last velocity reference r₂). The kernel writes the command
into ``out`` (allocated by the caller: cheaper than returning a numba-allocated array) and
returns ``(status, e1, e2_max, outside_tube, velocity_funnel_violated, reference_saturated,
command_saturated)``. ``status`` ≠ 0 means an input the float path rejects (t_s or a vector
component non-finite, a vector without ``dim`` components): nothing was computed or changed,
and the caller re-runs the float path's validation for its error message.

Norms: ``math.hypot`` in the float path is CPython's ``vector_norm`` (correctly rounded in
nearly every case); numba's ``math.hypot`` is libm's and can differ in the last bit, which
could flip a flag exactly at a threshold. ``_hypot3`` is CPython 3.11's algorithm
(Modules/mathmodule.c, ``vector_norm``), ported: bit-identical on 3.11 (tested), within an ulp
of later versions' variant.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from math import copysign, exp, frexp, isfinite, isinf, isnan, ldexp, log, sqrt

import numpy as np

from stt_offboard.core._jit import HAVE_NUMBA, kernel
from stt_offboard.core.types import FloatArray

# --- layout of ``buf`` ----------------------------------------------------------------------
# constants (written once by FunnelController.__init__), funnel.py ``self._constants`` order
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
# state (funnel.py: self._t0_s, self._p_eff, self.last_gamma_mps, self._last_reference)
T0_SET = 17  # 0.0: self._t0_s is None
T0 = 18
P_EFF = 19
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
def funnel_update(
    t_s: float, x: FloatArray, v: FloatArray, c: FloatArray, cv: FloatArray, rho: float,
    buf: FloatArray, out: FloatArray,
) -> tuple[int, float, float, bool, bool, bool, bool]:
    """One tick of eq. (18); see the module docstring for the arguments and the result."""
    # --- funnel.py update: isfinite(t_s), then _inputs (shape, finiteness; 2D: z ≡ 0) ------
    dim = 3 if buf[DIM] == 3.0 else 2
    bad = (STATUS_BAD_INPUT, 0.0, 0.0, False, False, False, False)
    if not isfinite(t_s):
        return bad
    if (x.shape[0] != dim or v.shape[0] != dim or c.shape[0] != dim or cv.shape[0] != dim
            or out.shape[0] != dim):
        return bad
    x0, x1, v0, v1, s0, s1, d0, d1 = x[0], x[1], v[0], v[1], c[0], c[1], cv[0], cv[1]
    if dim == 3:
        x2, v2, s2, d2 = x[2], v[2], c[2], cv[2]
    else:
        x2 = v2 = s2 = d2 = 0.0
    if not (isfinite(x0) and isfinite(x1) and isfinite(x2) and isfinite(v0) and isfinite(v1)
            and isfinite(v2) and isfinite(s0) and isfinite(s1) and isfinite(s2)
            and isfinite(d0) and isfinite(d1) and isfinite(d2)):
        return bad
    feedforward = buf[FEEDFORWARD] != 0.0
    k1 = buf[KAPPA1]
    neg_k2 = buf[NEG_KAPPA2]
    q = buf[GAMMA_Q]
    mu = buf[GAMMA_MU]
    e_max = buf[E_MAX]
    cap = buf[CAP]
    v_xy = buf[SPEED_XY]
    v_z = buf[SPEED_Z]
    a_xy = buf[ACCEL_XY]
    a_up = buf[ACCEL_UP]
    a_down = buf[ACCEL_DOWN]

    # --- Stage 1 (funnel.py "Stage 1"): ball funnel, r₂ = −κ₁ ε₁ (x − σ) [+ σ̇] -------------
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
        r0 = f0 + magnitude * (-err0 / unit)
        r1 = f1 + magnitude * (-err1 / unit)
        r2 = f2 + magnitude * (-err2 / unit)
    else:  # x = σ: no direction, r₂ = σ̇ (or 0)
        r0, r1, r2 = f0, f1, f2

    # --- funnel.py "Speed saturation of r₂": horizontal norm, then |v_z| (3D) -------------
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
    outside = e1 >= e_max

    if buf[ORDER] == 1.0:  # funnel.py "if order == 1"
        out[0] = r0
        out[1] = r1
        if dim == 3:
            out[2] = r2
        buf[REF] = r0
        buf[REF + 1] = r1
        buf[REF + 2] = r2
        return STATUS_OK, e1, 0.0, outside, False, ref_sat, ref_sat

    buf[REF] = r0
    buf[REF + 1] = r1
    buf[REF + 2] = r2
    # --- Stage 2 (funnel.py "Stage 2"): box funnel on the velocity error, per axis ---------
    w0, w1, w2 = v0 - r0, v1 - r1, v2 - r2
    if buf[T0_SET] == 0.0:  # γ's origin; p re-seeded so that |x₂(0) − r₂(0)| ≤ p holds
        buf[T0_SET] = 1.0
        buf[T0] = t_s
        t0_s = t_s
        # worst = max(abs(w0), abs(w1), abs(w2)): builtin max keeps the first of equals
        worst = abs(w0)
        if abs(w1) > worst:
            worst = abs(w1)
        if abs(w2) > worst:
            worst = abs(w2)
        # p = min(max(gamma_p_mps, _P_MARGIN * worst), _P_MAX), builtin min/max semantics
        p_eff = buf[GAMMA_P]
        seeded = buf[P_MARGIN] * worst
        if seeded > p_eff:
            p_eff = seeded
        if buf[P_MAX] < p_eff:
            p_eff = buf[P_MAX]
        buf[P_EFF] = p_eff
    else:
        t0_s = buf[T0]
    # γ(t) = (p − q) e^{−μ (t − t₀)} + q, as funnel.py gamma()
    elapsed = t_s - t0_s
    decay = exp(-mu * elapsed) if mu > 0.0 and elapsed > 0.0 else 1.0
    g = (buf[P_EFF] - q) * decay + q
    buf[LAST_GAMMA] = g
    e20, e21, e22 = w0 / g, w1 / g, w2 / g
    m0, m1, m2 = abs(e20), abs(e21), abs(e22)
    e2_max = m0 if m0 >= m1 and m0 >= m2 else (m1 if m1 >= m2 else m2)
    lo = -e_max
    c0 = lo if e20 < lo else (e_max if e20 > e_max else e20)
    c1 = lo if e21 < lo else (e_max if e21 > e_max else e21)
    c2 = lo if e22 < lo else (e_max if e22 > e_max else e22)
    # u = −κ₂ ξ₂ ε₂ per axis, ξ₂ = 4 / (γ (1 − e²)), ε₂ = ln((1 + e) / (1 − e))
    u0 = neg_k2 * (4.0 / (g * (1.0 - c0 * c0))) * log((1.0 + c0) / (1.0 - c0))
    u1 = neg_k2 * (4.0 / (g * (1.0 - c1 * c1))) * log((1.0 + c1) / (1.0 - c1))
    u2 = neg_k2 * (4.0 / (g * (1.0 - c2 * c2))) * log((1.0 + c2) / (1.0 - c2))

    # --- funnel.py "Acceleration saturation": per horizontal axis, then the horizontal
    # norm, then up/down separately (NED: up is −z), 3D only
    a0 = -a_xy if u0 < -a_xy else (a_xy if u0 > a_xy else u0)
    a1 = -a_xy if u1 < -a_xy else (a_xy if u1 > a_xy else u1)
    cmd_sat = a0 != u0 or a1 != u1
    nxy = _hypot3(a0, a1, 0.0)
    if nxy > a_xy:
        scale = a_xy / nxy
        a0 *= scale
        a1 *= scale
        cmd_sat = True
    out[0] = a0
    out[1] = a1
    if dim == 3:
        a2 = a_up if u2 < a_up else (a_down if u2 > a_down else u2)
        cmd_sat = cmd_sat or a2 != u2
        out[2] = a2
    return STATUS_OK, e1, e2_max, outside, e2_max >= e_max, ref_sat, cmd_sat


_warm = False
_entry: Callable[..., tuple[int, float, float, bool, bool, bool, bool]] = funnel_update


def warm_up() -> None:
    """Compile (or load from numba's disk cache) the one specialisation ``FunnelController``
    uses, then freeze the dispatcher: from then on an argument of another type (float32
    arrays, lists, ...) raises ``TypeError`` instead of compiling at run time, and
    ``FunnelController`` takes its converting path. Idempotent; a no-op without numba.

    The specialisation takes the four vectors as read-only float64 1-d arrays of any stride,
    so writable, read-only, contiguous and strided vectors all fit it.
    """
    global _warm, _entry
    if _warm or not HAVE_NUMBA:
        return
    vecs = []
    for _ in range(4):
        a = np.zeros(6)[::2]
        a.flags.writeable = False
        vecs.append(a)
    buf = np.zeros(BUF_SIZE)
    buf[DIM] = 3.0
    funnel_update(0.0, vecs[0], vecs[1], vecs[2], vecs[3], 1.0, buf, np.empty(3))
    _hypot3(3.0, 4.0, 0.0)
    getattr(funnel_update, "disable_compile")()  # noqa: B009 - numba Dispatcher, not typed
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
