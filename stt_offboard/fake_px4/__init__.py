"""A fake PX4 autopilot that behaves, as far as a companion computer can tell, like PX4.

``FakePx4`` is the pure state machine (``receive(msg, now_s)`` / ``step(now_s)``);
``FakePx4Server`` / ``running_fake_px4`` put it on UDP; ``load_scenario`` reads the YAML fault
and obstacle script. See docs/fake_px4.md.
"""

from stt_offboard.fake_px4.autopilot import FakePx4, FakePx4Config
from stt_offboard.fake_px4.faults import Fault, Scenario, ScenarioError, load_scenario
from stt_offboard.fake_px4.server import FakePx4Server, running_fake_px4

__all__ = [
    "FakePx4",
    "FakePx4Config",
    "FakePx4Server",
    "Fault",
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "running_fake_px4",
]
