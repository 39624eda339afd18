"""core/profiles.py: the named vehicle profiles (the one source of flight defaults) and their
key-by-key overrides."""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest

from stt_offboard.core import profiles
from stt_offboard.core.flight_stack import FlightStack, FlightStackParams
from stt_offboard.core.profiles import (
    FIRST_FLIGHT,
    PROFILES,
    QUAD_2D,
    QUAD_3D,
    get_profile,
    with_overrides,
)
from stt_offboard.core.types import GuardParams, ReachAvoidTask
from stt_offboard.sim import scenarios
from stt_offboard.sim.obstacles import ConstantVelocity, ObstacleField, ObstacleSpec
from stt_offboard.sim.runner import simulate
from stt_offboard.sim.scenarios import arena, paper_case_2d, paper_case_3d, random_scenario
from stt_offboard.sim.stt_method import SttMethod


def _of(sc: scenarios.Scenario) -> FlightStackParams:
    return FlightStackParams(sc.tube_params, sc.funnel_params, sc.limits, sc.lookahead,
                             sc.guard, sc.target_approach)


def test_quad_profiles_are_what_the_simulator_flies() -> None:
    assert _of(paper_case_3d()) == QUAD_3D
    assert _of(random_scenario(3, 3, 10)) == QUAD_3D
    # the 2D quad in the simulator adds the wall twins (simulator-only) to quad_2d
    quad2 = _of(random_scenario(3, 2, 10))
    assert quad2 == replace(QUAD_2D, lookahead=replace(QUAD_2D.lookahead, wall_images=True))
    assert QUAD_2D.lookahead is not None and not QUAD_2D.lookahead.wall_images
    assert _of(paper_case_2d("second_order")).lookahead == scenarios.LOOKAHEAD_QUAD_2D
    assert paper_case_2d().lookahead == QUAD_2D.lookahead  # the robot's, without twins
    # and the values are the old simulator presets (the module names still point at them)
    assert scenarios.TUBE_DEFAULTS is QUAD_3D.tube is QUAD_2D.tube
    assert scenarios.FUNNEL_ORDER2 is QUAD_3D.funnel and scenarios.QUAD_LIMITS is QUAD_3D.limits
    assert scenarios.LOOKAHEAD_3D is QUAD_3D.lookahead
    assert scenarios.LOOKAHEAD_DEFAULTS is QUAD_2D.lookahead
    assert scenarios.GUARD_DEFAULTS is QUAD_3D.guard
    assert scenarios.TARGET_APPROACH_DEFAULTS is QUAD_3D.target_approach
    t = QUAD_3D.tube
    assert (t.k1, t.centre_speed_max_mps, t.activation_distance_m, t.centre_accel_max_mps2) == (
        0.2, 1.5, 2.0, None)
    assert QUAD_3D.limits.accel_max_xy_mps2 == 5.0 and QUAD_3D.funnel.kappa2 == 4.0


def test_first_flight_is_slow_and_has_every_safety_layer() -> None:
    p = get_profile("first_flight")
    assert p is FIRST_FLIGHT
    assert p.tube.centre_speed_max_mps == 0.6 and p.tube.vehicle_radius_m == 0.3
    assert p.tube.centre_accel_max_mps2 is not None  # T11 on
    assert p.tube.centre_accel_max_mps2 < p.limits.accel_max_xy_mps2
    lim = p.limits
    assert (lim.accel_max_xy_mps2, lim.accel_max_up_mps2, lim.accel_max_down_mps2) == (
        2.0, 1.5, 1.0)
    assert (lim.speed_max_xy_mps, lim.speed_max_z_mps) == (1.0, 0.5)
    assert p.guard is not None and p.guard.brake_accel_mps2 <= lim.accel_max_xy_mps2
    # the guard's lag is a real PX4 vehicle's (SITL fit 0.16-0.2 s), not the sim quad's
    assert p.guard.lag_s == 0.2 > profiles.GUARD_DEFAULTS.lag_s
    assert p.target_approach is not None and p.lookahead == profiles.LOOKAHEAD_3D
    assert p.lookahead is not None and not p.lookahead.wall_images
    # the old core.tube.VEHICLE_PARAMS values (now profiles.VEHICLE_TUBE) are its base
    from stt_offboard.core import tube

    assert not hasattr(tube, "VEHICLE_PARAMS")  # one source of flight defaults
    assert replace(p.tube, centre_speed_max_mps=2.0, centre_accel_max_mps2=2.0,
                   vehicle_radius_m=0.0) == profiles.VEHICLE_TUBE


def test_first_flight_flies_a_small_3d_mission_in_the_simulator() -> None:
    """6 m in 20 s (0.3 m/s mean, within 0.7 of its 0.6 m/s centre) past a ball on the line
    and a slow crosser, under the simulator's lag, bias, disturbance and noise."""
    task = ReachAvoidTask(start_m=(2.0, 2.0, 2.0), start_radius_m=1.0, target_m=(6.0, 6.0, 4.0),
                          target_radius_m=1.0, t_c_s=20.0, workspace=arena(3))
    specs = [ObstacleSpec(ConstantVelocity((4.0, 4.1, 3.0), (0.0, 0.0, 0.0)), radius_m=0.4),
             ObstacleSpec(ConstantVelocity((6.5, 3.0, 3.5), (-0.15, 0.15, 0.0)), radius_m=0.3)]
    p = FIRST_FLIGHT
    sc = replace(paper_case_3d(), name="first_flight", task=task,
                 obstacles=ObstacleField(specs, 3), tube_params=p.tube, funnel_params=p.funnel,
                 limits=p.limits, lookahead=p.lookahead, guard=p.guard,
                 target_approach=p.target_approach)
    r = simulate(sc, SttMethod.from_params(p))
    tr = r.traces
    assert r.failure == "" and r.reached_on_time and not r.collided
    assert r.min_clearance_m > p.tube.vehicle_radius_m  # the inflated body kept its margin
    assert np.all(tr["certificate_ok"] == 1.0) and tr["e1"].max() < 1.0
    assert tr["active_obstacles"].max() >= 1  # it did have to avoid
    assert np.linalg.norm(tr["centre_velocity_mps"], axis=1).max() <= 0.6 + 1e-9
    assert np.linalg.norm(r.command[:, :2], axis=1).max() <= 2.0 + 1e-9


def test_every_profile_builds_a_stack_and_names_are_listed() -> None:
    assert set(PROFILES) == {"quad_3d", "quad_2d", "first_flight"}
    for name, p in PROFILES.items():
        assert get_profile(name) is p
        FlightStack(p)
    with pytest.raises(ValueError,
                       match=r"unknown vehicle profile 'quad_4d'.*first_flight.*quad_2d"):
        get_profile("quad_4d")
    with pytest.raises(TypeError):
        PROFILES["x"] = QUAD_3D  # type: ignore[index]


def test_overrides_apply_key_by_key_and_leave_the_rest() -> None:
    p = with_overrides(QUAD_3D, tube={"centre_speed_max_mps": 1.0, "k1": 0.3},
                       limits={"speed_max_z_mps": 1.0}, funnel={"kappa1": 2.0},
                       guard={"margin_m": 0.1}, target_approach={"window_s": 3.0},
                       lookahead={"horizon_steps": 10})
    assert p.tube == replace(QUAD_3D.tube, centre_speed_max_mps=1.0, k1=0.3)
    assert p.limits == replace(QUAD_3D.limits, speed_max_z_mps=1.0)
    assert p.funnel == replace(QUAD_3D.funnel, kappa1=2.0)
    assert p.guard == replace(QUAD_3D.guard, margin_m=0.1)  # type: ignore[type-var]
    assert p.target_approach == replace(QUAD_3D.target_approach,  # type: ignore[type-var]
                                        window_s=3.0)
    assert p.lookahead == replace(QUAD_3D.lookahead, horizon_steps=10)  # type: ignore[type-var]
    assert QUAD_3D.tube.centre_speed_max_mps == 1.5  # the profile itself is unchanged
    assert with_overrides(QUAD_3D) == QUAD_3D
    # consistent changes of dependent keys go through together
    wide = with_overrides(QUAD_3D, tube={"rho_min_m": 1.0, "rho_max_m": 2.0})
    assert (wide.tube.rho_min_m, wide.tube.rho_max_m) == (1.0, 2.0)


def test_layers_are_switched_off_and_on() -> None:
    off = with_overrides(QUAD_3D, guard=None, lookahead=False, target_approach=None)
    assert off.guard is None and off.lookahead is None and off.target_approach is None
    assert with_overrides(off, guard={}, lookahead={}) == off  # {}: unchanged, stays off
    assert with_overrides(QUAD_3D, guard={}, target_approach={}) == QUAD_3D
    on = with_overrides(off, guard={"lag_s": 0.1}, target_approach={"window_s": 2.5})
    assert on.guard == GuardParams(lag_s=0.1) and on.lookahead is None  # from the defaults
    assert on.target_approach == profiles.TargetApproachParams(window_s=2.5)


@pytest.mark.parametrize(("kwargs", "located"), [
    ({"tube": {"centre_speed_max_mps": -1.0}}, r"tube\.centre_speed_max_mps = -1\.0 refused: "
                                               r"params\.centre_speed_max_mps must be > 0"),
    ({"tube": {"k1": 0.5, "rho_max_m": 0.05}}, r"tube\.rho_max_m = 0\.05 refused"),
    ({"tube": {"mode": "fast"}}, r"tube\.mode = 'fast' refused"),
    ({"tube": {"centre_speed": 1.0}}, r"unknown key tube\.centre_speed \(= 1\.0\).*"
                                      r"centre_speed_max_mps"),
    ({"funnel": {"gamma_p_mps": 1.0}}, r"funnel\.gamma_p_mps = 1\.0 refused: .*gamma_p_mps > "
                                       r"gamma_q_mps"),
    ({"limits": {"accel_max_up_mps2": 0.0}}, r"limits\.accel_max_up_mps2 = 0\.0 refused"),
    ({"limits": {"accel": 1.0}}, r"unknown key limits\.accel"),
    ({"lookahead": {"step_s": 0.5}}, r"lookahead\.step_s = 0\.5 refused: .*\(0, 0\.2\]"),
    ({"lookahead": {"period_ticks": 0}}, r"lookahead\.period_ticks = 0 refused"),
    ({"guard": {"trigger_fraction": 1.5}}, r"guard\.trigger_fraction = 1\.5 refused"),
    ({"guard": {"brake": 1.5}}, r"unknown key guard\.brake"),
    ({"target_approach": {"max_shift_fraction": 1.0}},
     r"target_approach\.max_shift_fraction = 1\.0 refused"),
    ({"guard": 3}, r"guard override must be a mapping"),
])
def test_bad_overrides_are_refused_with_their_location(kwargs: dict[str, object],
                                                        located: str) -> None:
    with pytest.raises(ValueError, match=located):
        with_overrides(QUAD_3D, **kwargs)  # type: ignore[arg-type]


def test_a_pair_refused_only_together_names_both() -> None:
    # each alone is fine (ρ_min 0.5 < ρ_max 0.9; ρ_max 0.4 > ρ_min 0.1), together ρ_min > ρ_max
    with pytest.raises(ValueError, match=r"tube\.rho_min_m = 0\.5, tube\.rho_max_m = 0\.4 "
                                         r"refused together"):
        with_overrides(QUAD_3D, tube={"rho_min_m": 0.5, "rho_max_m": 0.4})


def test_wall_twins_are_refused_on_the_flight_path() -> None:
    with pytest.raises(ValueError, match=r"lookahead\.wall_images = True refused.*simulator"):
        with_overrides(QUAD_2D, lookahead={"wall_images": True})
    sim = with_overrides(QUAD_2D, lookahead={"wall_images": True}, allow_sim_only=True)
    assert sim.lookahead == scenarios.LOOKAHEAD_QUAD_2D
    # a profile that already has them is refused too unless allowed
    with pytest.raises(ValueError, match="wall_images"):
        with_overrides(sim, tube={"k1": 0.3})
    assert with_overrides(sim, lookahead=None).lookahead is None


def test_profiles_module_is_the_only_definition_of_the_quad_values() -> None:
    """sim/scenarios.py holds no TubeParams/FunnelParams/... literal of its own for the quad
    (its robot and wall-twin variants are replace(...) of the profile values)."""
    import inspect

    src = inspect.getsource(scenarios)
    for cls in ("TubeParams(", "FunnelParams(order=2", "GuardParams(", "LookaheadParams(",
                "TargetApproachParams("):
        assert cls not in src, cls
    assert {f.name for f in fields(FlightStackParams)} == {
        "tube", "funnel", "limits", "lookahead", "guard", "target_approach", "max_obstacles"}
