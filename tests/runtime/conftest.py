"""Harness for the end-to-end runtime tests: the app against the fake PX4 over real UDP on
127.0.0.1, on the virtual clock (``stt_offboard.runtime.clock``, ``fast``).

``fly(...)`` runs :func:`stt_offboard.runtime.sim.sim_mission` and returns a :class:`Flight`:
the result JSON, the fake (ground truth), the app, the flight log read back, and a
:class:`FakeTap` that watched the fake's receive path and its mode changes (what reached the
autopilot and when, in loop time). Fault times are seconds since the fake booted
(``Flight.boot_s``); ``Flight.at(t_boot_s)`` converts them to loop time.
"""

from __future__ import annotations

import asyncio
import math
from collections import Counter
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from stt_offboard.fake_px4.autopilot import FakePx4
from stt_offboard.fake_px4.server import FakePx4Server
from stt_offboard.flightlog.reader import FlightLog, read_flight_log
from stt_offboard.flightlog.writer import FlightLogWriter
from stt_offboard.mission.loader import LoadedMission, load_mission
from stt_offboard.runtime.app import App
from stt_offboard.runtime.clock import run
from stt_offboard.runtime.sim import SimOptions, parse_fault_spec, sim_mission

ROOT = Path(__file__).resolve().parents[2]
MISSIONS_DIR = ROOT / "missions"
DATA_DIR = Path(__file__).resolve().parent / "data"
SHORT = DATA_DIR / "short.yaml"
CONTROL_DT_S = 0.02  # the app's 50 Hz tick


class FakeTap:
    """Wraps one FakePx4's ``receive`` and ``_update_nav_mode`` (instance attributes, nothing
    in the fake changes) to record what reached the autopilot and when its mode changed."""

    def __init__(self, fake: FakePx4) -> None:
        self.fake = fake
        self.rx: Counter[str] = Counter()  # message type → count received
        self.setpoint_t_s: list[float] = []  # loop time of every accepted setpoint
        self.named_values: Counter[str] = Counter()  # NAMED_VALUE_FLOAT name → count
        self.statustexts: list[str] = []
        self.commands: list[tuple[float, int]] = []  # (t, MAV_CMD) of COMMAND_LONG/INT
        self.modes: list[tuple[float, str]] = [(fake.boot_s, fake.nav_mode.name)]
        recv, update = fake.receive, fake._update_nav_mode

        def receive(msg: Any, now_s: float) -> None:
            before = fake.counters["setpoint_accepted"]
            recv(msg, now_s)
            get_type = getattr(msg, "get_type", None)
            mtype = get_type() if get_type is not None else "BAD_DATA"
            self.rx[mtype] += 1
            if fake.counters["setpoint_accepted"] > before:
                self.setpoint_t_s.append(now_s)
            if mtype == "NAMED_VALUE_FLOAT":
                name = msg.name
                if isinstance(name, bytes):
                    name = name.decode("ascii", "replace")
                self.named_values[name.split("\x00", 1)[0]] += 1
            elif mtype == "STATUSTEXT":
                text = msg.text
                if isinstance(text, bytes):
                    text = text.decode("utf-8", "replace")
                self.statustexts.append(text.split("\x00", 1)[0])
            elif mtype in ("COMMAND_LONG", "COMMAND_INT"):
                self.commands.append((now_s, int(msg.command)))

        def update_nav_mode() -> None:
            old = fake.nav_mode
            update()
            if fake.nav_mode != old:
                self.modes.append((fake._now_s, fake.nav_mode.name))

        fake.receive = receive  # type: ignore[method-assign]
        fake._update_nav_mode = update_nav_mode  # type: ignore[method-assign]

    def first_mode_after(self, t_s: float, name: str) -> float | None:
        return next((t for t, m in self.modes if t >= t_s and m == name), None)

    def setpoints_after(self, t_s: float) -> list[float]:
        return [t for t in self.setpoint_t_s if t > t_s]


@dataclass
class Flight:
    result: dict[str, Any]
    fake: FakePx4
    app: App
    tap: FakeTap
    log: FlightLog
    boot_s: float
    extra: dict[str, Any] = field(default_factory=dict)

    def at(self, t_boot_s: float) -> float:
        """Loop time of ``t_boot_s`` seconds since the fake booted."""
        return self.boot_s + t_boot_s

    def events(self, kind: str) -> list[dict[str, Any]]:
        return self.log.events_of(kind)

    def commands(self, after_s: float = -math.inf) -> list[tuple[float, str]]:
        return [(e["t_s"], e["name"]) for e in self.events("command") if e["t_s"] >= after_s]

    def leg_start_boot_s(self) -> float:
        return self.events("leg_start")[0]["t_s"] - self.boot_s

    def state_t(self, state: str) -> float | None:
        return next((e["t_s"] for e in self.events("state") if e["state"] == state), None)


def mission(path: str | Path) -> LoadedMission:
    return load_mission(str(path))


def fly(
    mission_or_path: LoadedMission | str | Path,
    log_root: Path,
    *,
    faults: Sequence[str] = (),
    seed: int = 0,
    drag_per_s: float | None = None,
    hover_thrust_error: float | None = None,
    response_delay_s: float | None = None,
    extra_params: Sequence[tuple[str, float]] = (),
    during: Callable[[App, FakePx4Server, FakeTap], Awaitable[Any]] | None = None,
    on_event: Callable[[App, float, str, dict[str, Any]], None] | None = None,
) -> Flight:
    """Fly a mission against the fake on the fast clock; ``faults`` are sim fault specs
    (``KIND@AT[+DUR][:k=v]``, AT since fake boot).

    ``on_event(app, t_s, kind, fields)`` is called for every flight-log event as it is
    written (on the loop, inside the app): the way to act at a moment of the flight (stop,
    cancel) without a polling task. A polling task adds timers, and with them different float
    steps of the virtual clock, which can shift the whole flight by a HEARTBEAT period.
    ``during`` runs as a task on the same loop from the moment the app is built (its return
    value lands in ``Flight.extra["during"]``)."""
    m = mission_or_path if isinstance(mission_or_path, LoadedMission) else mission(
        mission_or_path)
    opts = SimOptions(seed=seed, faults=tuple(parse_fault_spec(f) for f in faults),
                      drag_per_s=drag_per_s, hover_thrust_error=hover_thrust_error,
                      response_delay_s=response_delay_s, extra_params=tuple(extra_params),
                      status_line=False, log_root=log_root)
    box: dict[str, Any] = {}

    def on_start(app: App, server: FakePx4Server) -> None:
        assert server.fake is not None
        box["app"], box["server"] = app, server
        box["tap"] = FakeTap(server.fake)
        if during is not None:
            box["task"] = asyncio.get_running_loop().create_task(
                during(app, server, box["tap"]))

    async def main() -> tuple[dict[str, Any], Any]:
        out = await sim_mission(m, opts, on_start=on_start, install_signal_handlers=False)
        task = box.get("task")
        if task is not None:
            if not task.done():
                task.cancel()
            try:
                box["during"] = await task
            except asyncio.CancelledError:
                box["during"] = None
        return out

    original_event = FlightLogWriter.event

    def event(self: FlightLogWriter, t_s: float, kind: str, **fields: Any) -> None:
        original_event(self, t_s, kind, **fields)
        if on_event is not None and "app" in box:
            on_event(box["app"], t_s, kind, fields)

    FlightLogWriter.event = event  # type: ignore[method-assign]
    try:
        result, fake = run(main(), "fast")
    finally:
        FlightLogWriter.event = original_event  # type: ignore[method-assign]
    log = read_flight_log(result["log"])
    return Flight(result=result, fake=fake, app=box["app"], tap=box["tap"], log=log,
                  boot_s=fake.boot_s, extra={"during": box.get("during")})


class E2E:
    """What a test gets from the ``e2e`` fixture (test modules cannot import a conftest:
    several directories have one). ``fly`` writes its flight logs under the test's tmp_path."""

    ROOT = ROOT
    MISSIONS_DIR = MISSIONS_DIR
    DATA_DIR = DATA_DIR
    SHORT = SHORT
    CONTROL_DT_S = CONTROL_DT_S
    Flight = Flight
    FakeTap = FakeTap

    def __init__(self, log_root: Path) -> None:
        self.log_root = log_root

    def fly(self, mission_or_path: LoadedMission | str | Path, **kw: Any) -> Flight:
        return fly(mission_or_path, self.log_root, **kw)

    @staticmethod
    def mission(path: str | Path) -> LoadedMission:
        return mission(path)


@pytest.fixture
def e2e(tmp_path: Path) -> E2E:
    return E2E(tmp_path / "logs")




class NominalFlights:
    """Each mission flown once without faults per session, shared by the tests that need a
    nominal run (the mission suite checks it, the failsafe tests read its leg start)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self._cache: dict[Path, Flight] = {}

    def get(self, path: str | Path) -> Flight:
        key = Path(path).resolve()
        if key not in self._cache:
            self._cache[key] = fly(key, self.root / key.stem)
        return self._cache[key]


@pytest.fixture(scope="session")
def nominal(tmp_path_factory: pytest.TempPathFactory) -> NominalFlights:
    return NominalFlights(tmp_path_factory.mktemp("nominal"))


@pytest.fixture(scope="session")
def short_nominal(nominal: NominalFlights) -> Flight:
    """short.yaml flown once without faults: the reference for fault timing (leg start)."""
    return nominal.get(SHORT)


@pytest.fixture(scope="session")
def short_leg_start_boot_s(short_nominal: Flight) -> float:
    """When short.yaml's leg starts, in seconds since the fake booted (~5 s)."""
    return short_nominal.leg_start_boot_s()
