"""Model-free funnel controller that keeps the vehicle inside the tube (paper §4, eq. (18)).

Stage 1 (position, ball funnel). With Γ(t) = B(σ, ρ) from eq. (10)::

    e₁ = ‖x − σ‖ / ρ,   ε₁ = ln((1 + e₁)/(1 − e₁)),   r₂ = −κ₁ ε₁ (x − σ)  [+ σ̇]

Stage 2 (velocity, box funnel, order N = 2 only). γ_i(t) = (p − q) e^{−μ t} + q::

    e₂ = (x₂ − r₂) / γ,   ε₂ = ln((1 + e₂)/(1 − e₂)),
    ξ₂ = 4 diag(γ)⁻¹ (I − diag(e₂∘e₂))⁻¹,   u = −κ₂ ξ₂ ε₂

For N = 1 the output is the velocity reference r₂; for N = 2 it is the gravity-excluded
acceleration u (PX4 local NED: up is −z).

Why the implementation differs from the bare formulas (Theorem 4.1 holds for the continuous,
ideal loop; a 50 Hz loop with actuator lag and saturation is neither):

* **No NaN by construction.** e is clamped to [0, 1 − ε_b] (box: [−(1 − ε_b), 1 − ε_b]) before
  the logarithms, and the *unclamped* e₁ and max|e₂| are reported with explicit flags. The
  authors' MATLAB wraps the result in ``real(...)``, which silently hides a violation; here a
  violation is visible to the supervisor on the very tick it happens.
* **Degenerate tube.** ρ ≤ 0 or non-finite is treated as "outside": the reference points at σ
  with the full speed limit. x = σ needs no guard (r₂ = 0 there, no division by ‖x − σ‖).
* **Saturation.** r₂ is clipped to the speed limits (horizontal norm, |v_z|) and u to the
  acceleration limits (per horizontal axis, then horizontal norm; up/down separately); both
  are reported. Huge inputs are handled with overflow-safe norms (``math.hypot``) and capped
  intermediates, so the output is finite for any finite input (also past ~1e308, where x − σ,
  the p re-seed or t − t₀ overflow: guarded explicitly).
* **Feedforward** (``FunnelParams.feedforward``): r₂ += σ̇. Not in the paper's law; it removes
  the tracking lag the pure error feedback needs to move with the tube (Φ₁ in the proof).
* **Velocity-funnel origin.** γ's time origin is the first ``update`` after ``reset`` and p is
  raised to 1.25·max|x₂ − r₂| if the initial error would not fit, so |x₂(0) − r₂(0)| ≤ p holds
  as Theorem 4.1 requires.

Discrete-time note: near e₂ = 0 the stage-2 law is a velocity loop with gain
k_v = 8 κ₂ / γ² [1/s]; stage 1 is a position loop with local gain κ₁ (ε₁ + e₁ ε₁′(e₁)),
ε₁′ = 2/(1 − e₁²) (≈ 2.4 κ₁ at e₁ = 0.5). Gains must keep k_v·dt ≪ 1, k_v·τ_lag ≲ 0.3 and the
position loop a few times slower than the velocity loop (docs/funnel.md).

One implementation: the law is ``stt_offboard/core/funnel_kernel.py`` (compiled with numba,
plain Python without it); this module validates and converts the inputs, keeps the kernel's
constants and state, low-passes σ̇ (C6) and builds the output. Its test oracle is
``tests/core/_funnel_reference.py`` (docs/funnel.md, "Performance").
"""

from __future__ import annotations

import math
import sys
from dataclasses import fields
from math import exp, isfinite
from typing import Literal

import numpy as np

from stt_offboard.core import funnel_kernel as _fk
from stt_offboard.core._jit import HAVE_NUMBA
from stt_offboard.core.types import (
    FloatArray,
    FunnelOutput,
    FunnelParams,
    TubeSample,
    VehicleLimits,
    make_tube_sample,
)

# Intermediate magnitudes are capped at this multiple of the relevant limit: anything above it is
# saturated anyway, and capping keeps huge (finite) inputs from overflowing to inf/NaN.
_CAP_FACTOR = 1.0e3
# p is raised to this factor times the initial velocity error when that error does not fit.
_P_MARGIN = 1.25
# Upper bound on the re-seeded p: (p − q) e^{−μt} + q stays finite (|x₂ − r₂| ≳ 1.4e308 would
# make 1.25·|x₂ − r₂| overflow, and inf·e^{−μt} is NaN once the exponential underflows).
_P_MAX = 0.25 * sys.float_info.max
_ND = np.ndarray
_F64 = np.dtype(np.float64)

# Performance: the kernel (funnel_kernel.py) removes the interpreter from the law itself; what is
# left of a tick is the call, one array for the command and the FunnelOutput (docs/funnel.md,
# "Performance").


# FunnelOutput without its generated __init__: the frozen dataclass's __init__ costs ~0.85 µs
# (seven object.__setattr__ calls, each looking the name up); setting the slots through their
# member descriptors builds the same object in ~0.45 µs. Only used while FunnelOutput is what
# this was written for: exactly these slots, in this order, and no __post_init__ (else the
# ordinary constructor is used).
_OUTPUT_FIELDS = ("command", "e1", "e2_max", "outside_tube", "velocity_funnel_violated",
                  "reference_saturated", "command_saturated")
_FAST_OUTPUT = (
    tuple(f.name for f in fields(FunnelOutput)) == _OUTPUT_FIELDS
    and getattr(FunnelOutput, "__slots__", None) == _OUTPUT_FIELDS
    and not hasattr(FunnelOutput, "__post_init__")
    and all(type(vars(FunnelOutput)[n]).__name__ == "member_descriptor" for n in _OUTPUT_FIELDS))
_new_output = object.__new__
# (the no-op setters are never called: without _FAST_OUTPUT update() uses the constructor)
(_set_command, _set_e1, _set_e2_max, _set_outside, _set_violated, _set_ref_sat,
 _set_cmd_sat) = (vars(FunnelOutput)[n].__set__ for n in _OUTPUT_FIELDS) if _FAST_OUTPUT else (
    (lambda o, v: None,) * 7)
_empty = np.empty


def warm_up() -> None:
    """Compile the funnel's numba kernel (or load it from numba's disk cache) now.

    The runtime calls this before arming; ``FunnelController`` also calls it (idempotent), so
    no update ever compiles. A no-op without numba.
    """
    _fk.warm_up()


def _validated(name: str, v: FloatArray, dim: int) -> list[float]:
    """The input's components as floats; ValueError naming it if its shape or a value is bad."""
    arr = np.asarray(v, dtype=np.float64).reshape(-1)
    if arr.shape != (dim,):
        raise ValueError(f"funnel {name} must have {dim} components, got shape {arr.shape}")
    vals: list[float] = arr.tolist()
    if not all(map(isfinite, vals)):
        raise ValueError(f"funnel {name} must be finite, got {vals}")
    return vals


def validate_funnel_params(params: FunnelParams, limits: VehicleLimits) -> None:
    """ValueError naming the field for gains, funnel shape or vehicle limits the law cannot use
    (the constructor's checks, without building a controller)."""
    if params.order not in (1, 2):
        raise ValueError(f"funnel order must be 1 or 2, got {params.order}")
    for name in ("kappa1", "kappa2", "gamma_p_mps", "gamma_q_mps"):
        value = getattr(params, name)
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"funnel {name} must be finite and > 0, got {value}")
    if params.gamma_p_mps <= params.gamma_q_mps:
        raise ValueError(
            f"funnel needs gamma_p_mps > gamma_q_mps, got p={params.gamma_p_mps} "
            f"q={params.gamma_q_mps}")
    if not (math.isfinite(params.gamma_mu_per_s) and params.gamma_mu_per_s >= 0.0):
        raise ValueError(f"funnel gamma_mu_per_s must be ≥ 0, got {params.gamma_mu_per_s}")
    if not (0.0 < params.boundary_eps < 0.5):
        raise ValueError(f"funnel boundary_eps must be in (0, 0.5), got {params.boundary_eps}")
    alpha = params.feedforward_smoothing
    if not (math.isfinite(alpha) and 0.0 < alpha <= 1.0):
        raise ValueError(f"funnel feedforward_smoothing must be in (0, 1], got {alpha}")
    for name in ("accel_max_xy_mps2", "accel_max_up_mps2", "accel_max_down_mps2",
                 "speed_max_xy_mps", "speed_max_z_mps"):
        value = getattr(limits, name)
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"vehicle limit {name} must be finite and > 0, got {value}")


class FunnelController:
    """Eq. (18) for N ∈ {1, 2} in 2D or 3D, with saturation and violation reporting.

    ``params``, ``limits`` and ``dim`` are fixed at construction (read-only). The law runs in
    ``funnel_kernel.funnel_update`` (compiled, or plain Python without numba: ``.kernel``).
    """

    def __init__(self, params: FunnelParams, limits: VehicleLimits, dim: int) -> None:
        if dim not in (2, 3):
            raise ValueError(f"funnel dim must be 2 or 3, got {dim}")
        validate_funnel_params(params, limits)
        self._params = params
        self._limits = limits
        self._dim = dim
        self._shape = (dim,)
        # feedforward low-pass (C6): α and the filtered σ̇ (None until the first update)
        self._ff_alpha = float(params.feedforward_smoothing)
        self._ff_prev: FloatArray | None = None
        # the kernel's constants and state (layout: funnel_kernel.py)
        buf = np.zeros(_fk.BUF_SIZE)
        buf[_fk.DIM], buf[_fk.ORDER] = float(dim), float(params.order)
        buf[_fk.FEEDFORWARD] = float(params.feedforward)
        buf[_fk.KAPPA1], buf[_fk.NEG_KAPPA2] = params.kappa1, -params.kappa2
        buf[_fk.GAMMA_Q], buf[_fk.GAMMA_MU] = params.gamma_q_mps, params.gamma_mu_per_s
        buf[_fk.E_MAX] = 1.0 - params.boundary_eps
        buf[_fk.CAP] = _CAP_FACTOR * max(limits.speed_max_xy_mps, limits.speed_max_z_mps)
        buf[_fk.SPEED_XY], buf[_fk.SPEED_Z] = limits.speed_max_xy_mps, limits.speed_max_z_mps
        buf[_fk.ACCEL_XY] = limits.accel_max_xy_mps2
        buf[_fk.ACCEL_UP] = -limits.accel_max_up_mps2  # NED: up is −z
        buf[_fk.ACCEL_DOWN] = limits.accel_max_down_mps2
        buf[_fk.GAMMA_P] = params.gamma_p_mps
        buf[_fk.P_MARGIN] = _P_MARGIN
        buf[_fk.P_MAX] = _P_MAX
        buf[_fk.P_EFF] = params.gamma_p_mps
        buf[_fk.LAST_GAMMA] = params.gamma_p_mps
        self._buf = buf
        _fk.warm_up()
        self._entry = _fk.fast_entry()

    def __getstate__(self) -> dict[str, object]:
        """Picklable (the compiled entry point is not): it is looked up again on load."""
        state = dict(self.__dict__)
        del state["_entry"]
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        _fk.warm_up()
        self._entry = _fk.fast_entry()

    @property
    def params(self) -> FunnelParams:
        return self._params

    @property
    def limits(self) -> VehicleLimits:
        return self._limits

    @property
    def dim(self) -> int:
        return self._dim

    @property
    def kernel(self) -> Literal["numba", "python"]:
        """How the law runs: compiled, or as plain Python (no numba)."""
        return "numba" if HAVE_NUMBA else "python"

    @property
    def last_reference_mps(self) -> FloatArray:
        """The velocity reference r₂ of the last update (after speed saturation)."""
        return self._buf[_fk.REF:_fk.REF + self._dim].copy()

    @property
    def last_gamma_mps(self) -> float:
        """γ of the last order-2 update (p before the first one)."""
        return float(self._buf[_fk.LAST_GAMMA])

    def reset(self) -> None:
        """Forget the velocity funnel's origin (the next update starts γ at p) and the
        feedforward filter's state."""
        self._ff_prev = None
        buf = self._buf
        buf[_fk.T0_SET] = 0.0
        buf[_fk.P_EFF] = self._params.gamma_p_mps
        buf[_fk.REF:_fk.REF + 3] = 0.0

    def gamma(self, t_s: float) -> float:
        """γ(t) = (p − q) e^{−μ (t − t₀)} + q (same for every axis)."""
        buf = self._buf
        t0_s = float(buf[_fk.T0]) if buf[_fk.T0_SET] else None
        p = float(buf[_fk.P_EFF])
        q, mu = self._params.gamma_q_mps, self._params.gamma_mu_per_s
        elapsed = 0.0 if t0_s is None else max(0.0, t_s - t0_s)
        # μ = 0 is a constant funnel; the guard keeps 0·inf (t − t₀ overflowing) from NaN.
        decay = exp(-mu * elapsed) if mu > 0.0 else 1.0
        return (p - q) * decay + q

    def _inputs(
        self, x: FloatArray, v: FloatArray, c: FloatArray, cv: FloatArray
    ) -> tuple[float, float, float, float, float, float, float, float, float, float, float, float]:
        """x, v, σ, σ̇ as 12 floats (2D: z ≡ 0), validated in order; errors name the first bad
        input."""
        dim = self._dim
        vals = (_validated("position_m", x, dim) + _validated("velocity_mps", v, dim)
                + _validated("tube centre_m", c, dim)
                + _validated("tube centre_velocity_mps", cv, dim))
        if dim == 2:
            for i in (2, 5, 8, 11):
                vals.insert(i, 0.0)
        x0, x1, x2, v0, v1, v2, s0, s1, s2, d0, d1, d2 = vals
        return x0, x1, x2, v0, v1, v2, s0, s1, s2, d0, d1, d2

    # --- the law -------------------------------------------------------------------------
    def update(
        self, t_s: float, position_m: FloatArray, velocity_mps: FloatArray, tube: TubeSample
    ) -> FunnelOutput:
        """One tick of eq. (18): command for the measured state and the current tube sample.

        Non-finite or malformed input raises ``ValueError`` naming it.
        With ``feedforward_smoothing`` α < 1 the tube's σ̇ is low-passed first (C6; the
        filter state advances only on a successful update).
        """
        if self._ff_alpha < 1.0:
            smoothed = self._smoothed(tube)
            if smoothed is not None:
                out = self._update(t_s, position_m, velocity_mps, smoothed)
                self._ff_prev = smoothed.centre_velocity_mps
                return out
        return self._update(t_s, position_m, velocity_mps, tube)

    def _smoothed(self, tube: TubeSample) -> TubeSample | None:
        """``tube`` with σ̇ replaced by α σ̇ + (1 − α) σ̇_ff,prev (σ̇ itself on the first
        update); None when σ̇ is not a finite float64 (dim,) array (the update then raises
        on it, or converts it, as without the filter)."""
        cv = tube.centre_velocity_mps
        if not (type(cv) is _ND and cv.dtype is _F64 and cv.shape == self._shape):
            return None
        prev = self._ff_prev
        cl = cv.tolist()  # Python floats: n = 2-3, where numpy's per-call overhead dominates
        if prev is not None:
            alpha = self._ff_alpha
            beta = 1.0 - alpha
            cl = [alpha * a + beta * b for a, b in zip(cl, prev.tolist(), strict=True)]
        if not isfinite(sum(cl)):
            return None
        return make_tube_sample(tube.t_s, tube.centre_m, np.array(cl),  # the filtered σ̇
                                tube.radius_m, tube.radius_rate_mps, tube.phase,
                                tube.active_obstacles, tube.certificate)

    def _update(
        self, t_s: float, position_m: FloatArray, velocity_mps: FloatArray, tube: TubeSample
    ) -> FunnelOutput:
        command = _empty(self._dim)
        c, cv = tube.centre_m, tube.centre_velocity_mps
        x, v = position_m, velocity_mps
        # Float64 (native byte order) 1-d ndarrays, of any stride, go to the kernel's entry
        # point as they are: it reads them without checking dtype or ndim, so this check is
        # what makes the call safe (~0.2 µs). Anything else would reach numba's dispatcher
        # and its error reporting (~0.1-0.3 ms) before the conversion below.
        if (type(x) is _ND and type(v) is _ND and type(c) is _ND and type(cv) is _ND
                and x.dtype is _F64 and v.dtype is _F64 and c.dtype is _F64
                and cv.dtype is _F64 and x.ndim == 1 and v.ndim == 1 and c.ndim == 1
                and cv.ndim == 1):
            try:
                status, e1, e2_max, outside, violated, ref_sat, cmd_sat = self._entry(
                    t_s, x, v, c, cv, tube.radius_m, self._buf, command)
            except Exception:  # t_s or ρ not convertible to float (raised before the kernel
                # changes anything): converted, or rejected, by _converted
                status, e1, e2_max, outside, violated, ref_sat, cmd_sat = (
                    self._kernel_converted(t_s, x, v, tube, command))
        else:  # lists, other dtypes or shapes: converted (or rejected) by _converted
            status, e1, e2_max, outside, violated, ref_sat, cmd_sat = self._kernel_converted(
                t_s, x, v, tube, command)
        if status != _fk.STATUS_OK:  # rejected by the kernel: _converted's error message
            self._converted(t_s, position_m, velocity_mps, tube)
            raise AssertionError("funnel kernel rejected an input _converted accepts")
        if _FAST_OUTPUT:
            out: FunnelOutput = _new_output(FunnelOutput)
            _set_command(out, command)
            _set_e1(out, e1)
            _set_e2_max(out, e2_max)
            _set_outside(out, outside)
            _set_violated(out, violated)
            _set_ref_sat(out, ref_sat)
            _set_cmd_sat(out, cmd_sat)
            return out
        return FunnelOutput(command, e1, e2_max, outside, violated, ref_sat, cmd_sat)

    def _converted(
        self, t_s: float, position_m: FloatArray, velocity_mps: FloatArray, tube: TubeSample
    ) -> tuple[float, FloatArray, FloatArray, FloatArray, FloatArray, float]:
        """The kernel's arguments validated (in order, the first bad one named) and converted:
        t_s, x, v, σ, σ̇ (float64 (dim,) arrays), ρ."""
        if not isfinite(t_s):
            raise ValueError(f"funnel t_s must be finite, got {t_s}")
        vals = self._inputs(position_m, velocity_mps, tube.centre_m, tube.centre_velocity_mps)
        rho = float(tube.radius_m)
        d = self._dim
        x, v, c, cv = (np.array(vals[i:i + d]) for i in (0, 3, 6, 9))
        return float(t_s), x, v, c, cv, rho

    def _kernel_converted(
        self, t_s: float, position_m: FloatArray, velocity_mps: FloatArray, tube: TubeSample,
        command: FloatArray,
    ) -> tuple[int, float, float, bool, bool, bool, bool]:
        """The kernel for anything it does not take as it is (lists, other dtypes, shapes or
        layouts, ints beyond float range, ...): on ``_converted``'s float64 (dim,) arrays, which
        the fast entry point takes."""
        t, x, v, c, cv, rho = self._converted(t_s, position_m, velocity_mps, tube)
        return self._entry(t, x, v, c, cv, rho, self._buf, command)
