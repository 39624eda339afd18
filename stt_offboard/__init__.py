"""stt-offboard: online spatiotemporal tubes + funnel control for PX4 offboard flight.

Layout (the folder names are the architecture):

- ``core/``      pure numpy: tube (paper §3), funnel controller (paper §4); no I/O, no clock.
- ``sim/``       lock-step vehicle models, scripted obstacles, case studies (tests, demo, bench).
- ``link/``      sans-IO MAVLink protocol core + thin asyncio transports.
- ``fake_px4/``  a scripted fake PX4 autopilot speaking real MAVLink over UDP.
"""

__version__ = "0.1.0"
