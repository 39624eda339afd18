"""SupervisorConfig is validated where it is built: every time, age and tolerance is finite and
positive (the stream lead and the battery margin may be 0), so a bad value fails at start-up
instead of firing a timeout at once, or never."""

from __future__ import annotations

import math
from dataclasses import fields

import pytest

from stt_offboard.supervisor.states import SupervisorConfig

FLOATS = [f.name for f in fields(SupervisorConfig)
          if isinstance(getattr(SupervisorConfig(), f.name), float)]


def test_the_defaults_are_valid_and_every_float_is_checked() -> None:
    SupervisorConfig()
    assert "link_lost_exit_s" in FLOATS and "heartbeat_loss_s" in FLOATS and len(FLOATS) >= 12


@pytest.mark.parametrize("name", FLOATS)
@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf])
def test_a_negative_or_non_finite_value_is_refused_by_name(name: str, bad: float) -> None:
    with pytest.raises(ValueError, match=f"SupervisorConfig.{name}: "):
        SupervisorConfig(**{name: bad})


@pytest.mark.parametrize("name", FLOATS)
def test_zero_only_where_it_means_something(name: str) -> None:
    if name in ("stream_before_offboard_s", "preflight_battery_margin_pct"):
        assert getattr(SupervisorConfig(**{name: 0.0}), name) == 0.0
    else:
        with pytest.raises(ValueError, match="> 0"):
            SupervisorConfig(**{name: 0.0})


def test_an_int_in_a_float_field_is_checked_too() -> None:
    assert SupervisorConfig(preflight_timeout_s=5).preflight_timeout_s == 5
    with pytest.raises(ValueError, match=r"SupervisorConfig\.heartbeat_loss_s: -1 "):
        SupervisorConfig(heartbeat_loss_s=-1)
