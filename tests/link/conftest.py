"""Shared fakes for the link tests: a codec acting as the vehicle (PX4, sysid 1 comp 1)."""

from __future__ import annotations

import pytest

from stt_offboard.link.codec import MavlinkCodec

VEHICLE_SYSID = 1
VEHICLE_COMPID = 1
GCS_SYSID = 245  # our companion's id in tests
GCS_COMPID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER


@pytest.fixture
def vehicle() -> MavlinkCodec:
    return MavlinkCodec(VEHICLE_SYSID, VEHICLE_COMPID)


@pytest.fixture
def companion() -> MavlinkCodec:
    return MavlinkCodec(GCS_SYSID, GCS_COMPID)
