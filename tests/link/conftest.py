"""Fixtures for the link tests (the fakes themselves live in link_fakes.py)."""

from __future__ import annotations

import pytest
from link_fakes import GCS_COMPID, GCS_SYSID, VEHICLE_COMPID, VEHICLE_SYSID, Pair

from stt_offboard.link.codec import MavlinkCodec


@pytest.fixture
def vehicle() -> MavlinkCodec:
    return MavlinkCodec(VEHICLE_SYSID, VEHICLE_COMPID)


@pytest.fixture
def companion() -> MavlinkCodec:
    return MavlinkCodec(GCS_SYSID, GCS_COMPID)


@pytest.fixture
def pair() -> Pair:
    return Pair().discovered()
