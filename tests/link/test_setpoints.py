"""Setpoint encoders: decode what we encoded; type masks; frame 1; NaN/inf refused."""

from __future__ import annotations

import math

import pytest
from link_fakes import Pair

from stt_offboard.link import setpoints as sp


def _decode(pair: Pair, setpoint: sp.PositionTargetLocalNed):
    (m,) = pair.vehicle.read(pair.session.encode_setpoint(setpoint))
    assert m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
    return m


def test_mask_constants_match_px4_facts() -> None:
    assert sp.TYPE_MASK_ACCEL == 3135 == 0x0C3F
    assert sp.TYPE_MASK_ACCEL_YAW == 2111
    assert sp.TYPE_MASK_ACCEL_YAW_RATE == 1087
    # Each mask ignores exactly what its name says.
    assert sp.TYPE_MASK_VEL & sp.IGNORE_VEL == 0 and sp.TYPE_MASK_VEL & sp.IGNORE_ACCEL
    assert sp.TYPE_MASK_POS & sp.IGNORE_POS == 0 and sp.TYPE_MASK_POS & sp.IGNORE_VEL
    assert sp.TYPE_MASK_POS_YAW & sp.IGNORE_YAW == 0


def test_acceleration_roundtrip(pair: Pair) -> None:
    m = _decode(pair, sp.accel_setpoint(12.345, (0.5, -1.25, -0.75)))
    assert (m.type_mask, m.coordinate_frame, m.time_boot_ms) == (3135, 1, 12345)
    assert (m.afx, m.afy, m.afz) == (0.5, -1.25, -0.75)
    assert (m.x, m.y, m.z, m.vx, m.vy, m.vz, m.yaw, m.yaw_rate) == (0,) * 8  # no NaN on the wire
    assert (m.target_system, m.target_component) == (1, 1)


def test_yaw_variants(pair: Pair) -> None:
    m = _decode(pair, sp.accel_setpoint(1.0, (0, 0, 0), yaw_rad=1.5))
    assert m.type_mask == 2111 and m.yaw == pytest.approx(1.5)
    m = _decode(pair, sp.accel_setpoint(1.0, (0, 0, 0), yaw_rate_rps=-0.25))
    assert m.type_mask == 1087 and m.yaw_rate == pytest.approx(-0.25)
    with pytest.raises(ValueError, match="not both"):
        sp.accel_setpoint(1.0, (0, 0, 0), yaw_rad=0.0, yaw_rate_rps=0.0)


def test_velocity_and_position(pair: Pair) -> None:
    m = _decode(pair, sp.velocity_setpoint(2.0, (1.0, 2.0, -0.5)))
    assert m.type_mask == sp.TYPE_MASK_VEL and (m.vx, m.vy, m.vz) == (1.0, 2.0, -0.5)
    m = _decode(pair, sp.velocity_setpoint(2.0, (1.0, 2.0, -0.5), yaw_rad=0.3))
    assert m.type_mask == sp.TYPE_MASK_VEL_YAW == 2503 and m.yaw == pytest.approx(0.3)
    m = _decode(pair, sp.velocity_setpoint(2.0, (1.0, 2.0, -0.5), yaw_rate_rps=0.2))
    assert m.type_mask == sp.TYPE_MASK_VEL_YAW_RATE == 1479 and m.yaw_rate == pytest.approx(0.2)
    with pytest.raises(ValueError, match="not both"):
        sp.velocity_setpoint(2.0, (1.0, 2.0, -0.5), yaw_rad=0.3, yaw_rate_rps=0.2)
    m = _decode(pair, sp.position_setpoint(2.0, (3.0, 4.0, -5.0), yaw_rad=0.5))
    assert m.type_mask == sp.TYPE_MASK_POS_YAW and (m.x, m.y, m.z) == (3.0, 4.0, -5.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="accel_ned_mps2 must be finite"):
        sp.accel_setpoint(1.0, (0.0, bad, 0.0))
    with pytest.raises(ValueError, match="vel_ned_mps must be finite"):
        sp.velocity_setpoint(1.0, (bad, 0.0, 0.0))
    with pytest.raises(ValueError, match="yaw_rad must be finite"):
        sp.accel_setpoint(1.0, (0.0, 0.0, 0.0), yaw_rad=bad)
    with pytest.raises(ValueError, match="t_s"):
        sp.accel_setpoint(bad, (0.0, 0.0, 0.0))


def test_invalid_shapes_masks_and_frames() -> None:
    with pytest.raises(ValueError, match="3 components"):
        sp.accel_setpoint(0.0, (1.0, 2.0))
    with pytest.raises(ValueError, match="FORCE_SET"):
        sp.PositionTargetLocalNed(0, sp.TYPE_MASK_ACCEL | sp.IGNORE_FORCE)
    with pytest.raises(ValueError, match="ignores every field"):
        sp.PositionTargetLocalNed(0, sp.IGNORE_POS | sp.IGNORE_VEL | sp.IGNORE_ACCEL | 1024 | 2048)
    with pytest.raises(ValueError, match="LOCAL_NED"):
        sp.PositionTargetLocalNed(0, sp.TYPE_MASK_ACCEL, frame=8)
    with pytest.raises(ValueError, match="t_s"):
        sp.time_boot_ms(-1.0)


def test_time_boot_ms_wraps_at_uint32() -> None:
    assert sp.time_boot_ms(0.0) == 0
    assert sp.time_boot_ms(2**32 / 1000 + 0.005) == 5
