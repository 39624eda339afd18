"""Named vehicle profiles: the one source of flight defaults (FlightStackParams bundles).

The simulator's presets (sim/scenarios.py) are taken from here, so a value tuned there is the
value flown. Profiles:

* ``quad_3d``: what the simulator tunes for the 3D quad (its Table-2/3 tuning is below).
* ``quad_2d``: the simulator's 2D quad without the look-ahead's wall twins (T17): the twins
  model walls obstacles bounce off, true of the simulator's arena, wrong for a geofence; they
  are simulator-only (sim.scenarios.LOOKAHEAD_QUAD_2D adds them back).
* ``first_flight``: conservative, for a first real flight (its comment says why each value).

Every profile a mission flies (``PROFILES``) carries the obstacle cap (deviation T18,
``FlightStackParams.max_obstacles = FLIGHT_MAX_OBSTACLES``): the tube and look-ahead see at
most that many obstacles, the nearest, so a control tick's work is bounded whatever the link
reports. ``QUAD_3D``/``QUAD_2D`` themselves are the simulator's presets, without the cap (its
scenarios unchanged); ``quad_3d``/``quad_2d`` in ``PROFILES`` are them with the cap.

:func:`with_overrides` applies a configuration file's key-by-key changes and validates them
with each layer's own validator, naming ``group.key`` and the value it refuses.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import fields, replace
from types import MappingProxyType
from typing import Any, TypeVar

from stt_offboard.core.flight_stack import FlightStackParams, validate_stack_params
from stt_offboard.core.funnel import validate_funnel_params
from stt_offboard.core.guard import validate_guard_params
from stt_offboard.core.lookahead import LookaheadParams, validate_lookahead
from stt_offboard.core.target_approach import TargetApproachParams, validate_target_approach
from stt_offboard.core.tube import validate_params
from stt_offboard.core.tube_constants import VEHICLE_TUBE
from stt_offboard.core.types import FunnelParams, GuardParams, TubeParams, VehicleLimits

__all__ = [
    "FIRST_FLIGHT",
    "FLIGHT_MAX_OBSTACLES",
    "FLIGHT_MAX_OBSTACLES_2D",
    "FUNNEL_ORDER2",
    "GUARD_DEFAULTS",
    "LOOKAHEAD_2D",
    "LOOKAHEAD_3D",
    "PROFILES",
    "QUAD_2D",
    "QUAD_3D",
    "QUAD_LIMITS",
    "TARGET_APPROACH_DEFAULTS",
    "TUBE_QUAD",
    "VEHICLE_TUBE",
    "FlightStackParams",
    "get_profile",
    "with_overrides",
]

# --- The simulator-tuned quad (sim/scenarios.py re-exports these under its old names) -------
QUAD_LIMITS = VehicleLimits(
    accel_max_xy_mps2=5.0, accel_max_up_mps2=4.0, accel_max_down_mps2=3.0,
    speed_max_xy_mps=2.5, speed_max_z_mps=2.0,
)
# (sim.scenarios.TUBE_DEFAULTS) k1·t_c = 3.6 at t_c = 18 s (the goal term's schedule, eq. (6)):
# the tube keeps a time reserve for the detours the 4 s look-ahead chooses. Table-2 tuning seeds
# 1000-1199 / 1200-1399 with that look-ahead, successes on time (all successes) of 400: k1 =
# 0.125: 378 (394) / 371 (388); 0.16: 383 (391) / 381 (389); 0.2: 387 (395) / 387 (391); 0.25:
# 384 (392) / 383 (387); 0.3: 381 (387) / 386 (393). 3D tuning seeds 1000-1099: 200 / 200
# either way.
TUBE_QUAD = TubeParams(
    rho_max_m=0.9, rho_min_m=0.1, nu_per_m=16.0, k1=0.2, k2=1.0, k3=1.5, mode="vehicle",
    centre_speed_max_mps=1.5, activation_distance_m=2.0, vehicle_radius_m=0.0,
    tangent_relative_weight=1.0, stiffness_step_factor=1.0,
)
# The look-ahead side selection (T14): on in every simulator scenario (docs/tube.md). 3D: only
# while ρ < 0.85 ρ_max, 1 s ahead (the same successes on every 3D table at ~1/40 of the 2D
# preset's decisions: 3D scenes are sparser)
LOOKAHEAD_3D = LookaheadParams(trigger_radius_fraction=0.85)
# (sim.scenarios.LOOKAHEAD_DEFAULTS) 2D: a decision every 5 ticks while ρ < 0.95 ρ_max, each
# label flown 4 s ahead (20 steps of 0.2 s). Chosen on Table-2 tuning seeds 1000-1199 /
# 1200-1399 (successes of 400 each, collisions in brackets): 1 s horizon 382 (16) / 382 (16);
# 2 s 390 / 387; 3 s 386 / 391; 4 s 395 (5) / 392 (6); 6 s 391 / 387; 4 s with trigger 0.95:
# 394 (6) / 388 (10) at ~57 % of the decisions (the per-step time budget); 0.9: 390 / 388;
# 0.75: 385 / 385. Table-3 tuning seeds (2D robot, 300000+ / 400000+): n_o = 50 / 100: 49 / 46
# → 49 / 49 of 50.
# It also predicts detours (T16, docs/tube.md): when every side's predicted min ρ is below
# 0.3 m, the tube pulled toward points 3 m from its centre (7 directions round the way to η).
# Chosen first for the robot on Table-3 tuning seeds (2D robot, disturbed, n_o = 100, seeds
# 300000-300099 / 400000-400099; successes of 200): without 193; distance 3 m 197; 4 m 197; on
# the first 50 of each block 2 m 99, 1.5 m 97 (of 100; 3 m: 99), trigger 0.2 / 0.5 m (3 m): 98
# / 99. With it n_o = 10 (300000+): 50 of 50; n_o = 50: 100 of 100. For the quad since
# 2026-12-18 evening (Table-2 tuning seeds, both conditions, with the target approach C8;
# successes, on time in brackets): 1000-1399 795 (779) without, 796 (782) with; 1400-1999 1179
# (1159) without, 1186 (1166) with (collisions 9 → 2); there 2 m 1186 (1168), 4 m 1188 (1170),
# trigger 0.5 m 1183 (1164). Step time within the noise of a scratch timing (88-98 µs either
# way). 3D Table-3 cells are 50 / 50 without it.
LOOKAHEAD_2D = LookaheadParams(horizon_steps=20, trigger_radius_fraction=0.95,
                               detour_distance_m=3.0, detour_trigger_m=0.3)
FUNNEL_ORDER2 = FunnelParams(order=2, kappa1=1.0, kappa2=4.0, gamma_p_mps=2.5,
                             gamma_q_mps=2.0, gamma_mu_per_s=0.5, feedforward=True,
                             feedforward_smoothing=0.5)
# The vehicle-level collision guard (C7, core/guard.py) in every simulator scenario: a braking
# envelope on the vehicle for when it has lost its tube (the funnel knows no obstacles). Chosen
# on Table-2 tuning seeds 1000-1199 / 1200-1399 (400 runs each, both conditions; successes,
# collisions in brackets): no guard 395 (5) / 391 (9); trigger 0.6, lag 0.07 s, margin 0.05 m
# (the defaults) 398 (2) / 397 (2, + 1 left the arena); trigger 0.3: 396 (4) / 394 (5); lag
# 0.1 s: 397 (3) / 398 (0, + 2 left the arena); margin 0.1 m: 396 (4) / 398 (2); brake
# acceleration 4 / 3 m/s² (below the 5 m/s² limit): 399 (1) / 398 (2) and 399 (1) / 397 (3),
# within the spread of these scenes, so the limit itself stays. The late
# runs are the same with and without it (8 / 8 of 400). 3D tuning seeds 1000-1099: 200 / 200;
# Table-3 tuning seeds (2D robot, n_o = 100, 300000+ / 400000+): 47 / 48 of 50 with and
# without (tubes crushed among 100 obstacles: nothing left to guard); 3D n_o = 100: 50 of 50.
GUARD_DEFAULTS = GuardParams()
# The target approach (C8, core/target_approach.py) in every simulator scenario: from 2 s
# before t_c the funnel tracks the sub-ball of the tube nearest η (the tube is unchanged).
# Table-2 tuning seeds, both conditions, successes (on time): 1000-1399 795 (779) with and
# without; 1400-1999 1179 (1153) without, 1179 (1159) with; larger shifts (α 0.75, γ 0.9,
# 2 m/s, 3 s) 1177 (1158). Table-3 tuning seeds (2D robot, n_o = 100, 300000+ / 400000+) and
# 3D Table-2 tuning seeds 1000-1099: the same runs with and without (docs/funnel.md C8).
TARGET_APPROACH_DEFAULTS = TargetApproachParams()

QUAD_3D = FlightStackParams(
    tube=TUBE_QUAD, funnel=FUNNEL_ORDER2, limits=QUAD_LIMITS, lookahead=LOOKAHEAD_3D,
    guard=GUARD_DEFAULTS, target_approach=TARGET_APPROACH_DEFAULTS,
)
QUAD_2D = replace(QUAD_3D, lookahead=LOOKAHEAD_2D)

# The obstacle cap of every flight profile (T18, docs/deviations.md): the 64 obstacles nearest
# the tube's centre. 64 is about twice the obstacles inside the activation distance in the
# densest simulator scene (Table 3, 3D, 500 balls in a 9 m cube: ~33 within 2.25 m), so it
# binds only in scenes denser than anything tuned; tools/bench_tick_vs_obstacles.py measures
# the worst-case tick with and without it (docs/benchmark.md).
FLIGHT_MAX_OBSTACLES = 64
# 2D (quad_2d): its look-ahead flies 4 s ahead with detours (10 candidates of 20 steps), so
# each obstacle costs ~10× more; with 16 the worst tick of the 2D crowd (500 balls in a 12 m ×
# 8 m band) took 9.3 ms CPU (53 ms without a cap, 24.6 ms with 64). In a plane 16 is about
# the obstacles within reach (d_act + ρ_max = 2.9 m) in Table 2's densest scenes.
FLIGHT_MAX_OBSTACLES_2D = 16

# --- First real flight ----------------------------------------------------------------------
# VEHICLE_TUBE, the tube author's vehicle-mode preset and the base of ``first_flight``, is
# defined (with its reasons) in tube_constants.py, below the tube, whose warm-up flies it.

# first_flight: slow and smooth, with every safety layer on; not tuned in the simulator for
# success rates (none of these values is), chosen so that a first flight stays well inside
# what the airframe and the pilot can follow:
# * tube: VEHICLE_TUBE's tube (its T11 centre acceleration limit is what keeps σ̇ followable
#   by a real quad) with the centre at ≤ 0.6 m/s (a mission then needs ‖η − s‖/t_c ≤ 0.7 ·
#   0.6 = 0.42 m/s, the t = 0 speed check: e.g. 5 m in ≥ 12 s), a_c = 0.8 m/s² (0.4 of the
#   2 m/s² horizontal limit below, VEHICLE_TUBE's ratio: the rest stays with the funnel for
#   wind and lag) and the body inflated by 0.3 m (a ~0.5 m-diagonal quad plus tracking error);
# * limits: 2 m/s² horizontal, 1.5 up, 1.0 down (NED), 1.0 m/s horizontal, 0.5 m/s vertical:
#   gentle attitude changes and a vertical speed PX4's default land/takeoff speeds exceed;
# * guard (C7) on, braking at the 2 m/s² the vehicle can do (GUARD_DEFAULTS brake at the sim
#   quad's 5 m/s² limit; an envelope assuming more than the airframe gives triggers too late),
#   after a lag of 0.2 s: what PX4 SITL's closed loop with the app fits from setpoint to
#   velocity (0.16-0.2 s, docs/fake_px4.md "Response delay"; GUARD_DEFAULTS' 0.07 s is the sim
#   quad's), so the envelope brakes as early as a real PX4 vehicle needs;
# * look-ahead: the 3D preset (1 s, only while the tube is narrowed), no wall twins;
# * target approach (C8) on, the funnel as tuned for the quad (FUNNEL_ORDER2).
FIRST_FLIGHT = FlightStackParams(
    tube=replace(VEHICLE_TUBE, centre_speed_max_mps=0.6, centre_accel_max_mps2=0.8,
                 vehicle_radius_m=0.3),
    funnel=FUNNEL_ORDER2,
    limits=VehicleLimits(accel_max_xy_mps2=2.0, accel_max_up_mps2=1.5, accel_max_down_mps2=1.0,
                         speed_max_xy_mps=1.0, speed_max_z_mps=0.5),
    lookahead=LOOKAHEAD_3D,
    guard=replace(GUARD_DEFAULTS, brake_accel_mps2=2.0, lag_s=0.2),
    target_approach=TARGET_APPROACH_DEFAULTS,
    max_obstacles=FLIGHT_MAX_OBSTACLES,
)

PROFILES: Mapping[str, FlightStackParams] = MappingProxyType({
    "quad_3d": replace(QUAD_3D, max_obstacles=FLIGHT_MAX_OBSTACLES),
    "quad_2d": replace(QUAD_2D, max_obstacles=FLIGHT_MAX_OBSTACLES_2D),
    "first_flight": FIRST_FLIGHT,
})


def get_profile(name: str) -> FlightStackParams:
    """The profile called ``name``; ValueError listing the known names otherwise."""
    try:
        return PROFILES[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown vehicle profile {name!r}; known: "
                         f"{', '.join(sorted(PROFILES))}") from None


_P = TypeVar("_P")


def _funnel_check(params: FlightStackParams) -> None:
    validate_funnel_params(params.funnel, params.limits)


def _apply(group: str, base: _P, changes: Mapping[str, Any],
           check: Any) -> _P:
    """``replace(base, **changes)`` validated by ``check(result)``; ValueError naming
    ``group.key`` and the value (the first key that fails on its own, else all of them)."""
    names = [f.name for f in fields(base)]  # type: ignore[arg-type]
    for key in changes:
        if key not in names:
            raise ValueError(f"unknown key {group}.{key} (= {changes[key]!r}); known keys of "
                             f"{group}: {', '.join(names)}")
    out = replace(base, **changes)  # type: ignore[type-var]
    try:
        check(out)
        return out
    except (TypeError, ValueError) as exc:
        error = exc
    for key, value in changes.items():  # locate: the first change that fails alone
        try:
            check(replace(base, **{key: value}))  # type: ignore[type-var]
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{group}.{key} = {value!r} refused: {exc}") from None
    together = ", ".join(f"{group}.{k} = {v!r}" for k, v in changes.items())
    raise ValueError(f"{together} refused together: {error}") from None


def with_overrides(
    profile: FlightStackParams,
    *,
    tube: Mapping[str, Any] | None = None,
    funnel: Mapping[str, Any] | None = None,
    limits: Mapping[str, Any] | None = None,
    lookahead: Mapping[str, Any] | bool | None = True,
    guard: Mapping[str, Any] | bool | None = True,
    target_approach: Mapping[str, Any] | bool | None = True,
    allow_sim_only: bool = False,
    max_obstacles: int | None = None,
) -> FlightStackParams:
    """``profile`` with key-by-key overrides per group (``dataclasses.replace``), each group
    validated by its layer's own validator; ValueError naming ``group.key`` and the value for
    an unknown key or a refused value.

    ``tube``/``funnel``/``limits``: a mapping of changes (None or {}: unchanged).
    ``lookahead``/``guard``/``target_approach``: True (default) or {} = unchanged, None or
    False = that layer off, a non-empty mapping = changes (applied to the layer's defaults if
    the profile has it off: the layer goes on).
    ``allow_sim_only``: the look-ahead's wall twins (``lookahead.wall_images``, T17) model
    walls obstacles bounce off, a simulator arena's; a flight configuration refuses them
    unless this is True (the simulator's own presets).
    ``max_obstacles``: the obstacle cap (T18; 0 = off), None = unchanged."""
    out = profile
    if max_obstacles is not None:
        out = replace(out, max_obstacles=max_obstacles)
        try:
            validate_stack_params(out)
        except ValueError as exc:
            raise ValueError(f"max_obstacles = {max_obstacles!r} refused: {exc}") from None
    if tube:
        out = replace(out, tube=_apply("tube", out.tube, tube, validate_params))
    if funnel:
        f = _apply("funnel", out.funnel, funnel,
                   lambda p: _funnel_check(replace(out, funnel=p)))
        out = replace(out, funnel=f)
    if limits:
        lim = _apply("limits", out.limits, limits,
                     lambda p: _funnel_check(replace(out, limits=p)))
        out = replace(out, limits=lim)
    layers: tuple[tuple[str, Any, Any, Any], ...] = (
        ("lookahead", lookahead, LookaheadParams(), validate_lookahead),
        ("guard", guard, GuardParams(), validate_guard_params),
        ("target_approach", target_approach, TargetApproachParams(), validate_target_approach),
    )
    for group, change, default, check in layers:
        if change is True or (isinstance(change, Mapping) and not change):
            continue
        off: dict[str, Any] = {group: None}
        if change is None or change is False:
            out = replace(out, **off)
            continue
        if not isinstance(change, Mapping):
            raise ValueError(f"{group} override must be a mapping of keys, None or True, got "
                             f"{change!r}")
        current = getattr(out, group)
        on: dict[str, Any] = {group: _apply(group, default if current is None else current,
                                            change, check)}
        out = replace(out, **on)
    if not allow_sim_only and out.lookahead is not None and out.lookahead.wall_images:
        raise ValueError(
            "lookahead.wall_images = True refused: wall twins (T17) predict obstacles "
            "bouncing off the workspace faces, true of the simulator's arena only (a geofence "
            "is no wall); simulator presets pass allow_sim_only=True")
    return out
