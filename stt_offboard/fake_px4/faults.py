"""Scripted faults and obstacles for the fake PX4: the scenario file and its schedule (pure).

A scenario is YAML::

    seed: 3                       # optional, seeds loss/latency and the disturbance
    params: {COM_OBL_RC_ACT: 5}   # optional PX4 parameter overrides
    obstacle_rate_hz: 20          # optional STT_OBSTACLE rate
    obstacles:
      - {id: 1, kind: constant_velocity, radius_m: 0.3, start_m: [4, 0, -2],
         velocity_mps: [-0.5, 0, 0]}
      - {id: 2, kind: bounce, radius_m: 0.4, start_m: [2, 1, -2], velocity_mps: [0, 0.6, 0],
         box_min_m: [0, -2, -4], box_max_m: [6, 2, -1]}
      - {id: 3, kind: circle, radius_m: 0.3, centre_m: [3, 0, -2], orbit_radius_m: 1.5,
         period_s: 8, radius_amplitude_m: 0.1, radius_rate_rad_s: 1.0}
      - {id: 4, kind: random_walk, radius_m: 0.3, start_m: [3, 0, -2], speed_max_mps: 0.8,
         box_min_m: [0, -3, -4], box_max_m: [6, 3, -1], seed: 7}
    faults:
      - {at_s: 10, duration_s: 2, kind: packet_loss, percent: 30, direction: both}
      - {at_s: 15, kind: position_jump, offset_m: [1.0, 0, 0]}

``at_s`` is seconds since the fake booted. Faults with a duration are active in
[at_s, at_s + duration_s); without one they stay active (windowed kinds) or happen once at at_s
(one-shot kinds). Obstacle motion and radius laws, and the parser of an obstacle entry, are
the simulator's (stt_offboard/sim/obstacles.py; a circle may also give its orbit plane as
orthonormal ``axis1``/``axis2``). Every validation error names the file, the key path and the value.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from stt_offboard.fake_px4.obstacles import ScenarioObstacle
from stt_offboard.sim.obstacles import (
    OBSTACLE_KINDS,  # noqa: F401  (re-exported: part of this module's API)
    ObstacleSpecError,
    parse_obstacle_entry,
)

# kind -> {arg: (type, default)}; default None means required.
_WINDOWED: dict[str, dict[str, tuple[type, object]]] = {
    "packet_loss": {"percent": (float, None), "direction": (str, "both")},
    "latency": {"ms": (float, None), "direction": (str, "both")},
    "link_cut": {},
    "pose_stream_stop": {},
    "obstacle_stream_stop": {},  # STT_OBSTACLE stops (the obstacle source died)
    "estimator_invalid": {},
    "battery_low": {"remaining_percent": (float, 12.0), "voltage_v": (float, 14.0)},
    "arming_denied": {},
    "offboard_denied": {},
    # datagrams delivered twice; one held back by ms so later ones overtake it (server RNG)
    "duplicate": {"percent": (float, None), "direction": (str, "both")},
    "reorder": {"percent": (float, None), "ms": (float, 50.0), "direction": (str, "both")},
    "takeoff_stall": {},  # takeoff accepted, the vehicle never climbs past ~0.3 m
    "command_refused": {"command": (str, None)},  # COMMAND_ACK DENIED for it (REFUSABLE)
    # LOCAL_POSITION_NED / ODOMETRY keep coming with fresh stamps but the position and
    # velocity latched at the window's start (a stuck estimator output)
    "pose_freeze": {},
    "pose_nan": {"value": (str, "nan")},  # their position/velocity fields are nan / inf / -inf
}
_ONE_SHOT: dict[str, dict[str, tuple[type, object]]] = {
    "position_jump": {"offset_m": (list, None)},
    "pilot_mode_change": {},
    # silent for down_s, then a freshly booted PX4 (disarmed, on the ground, new boot time)
    "reboot": {"down_s": (float, 3.0)},
    # a static ball appears ahead_m ahead of the vehicle (along its velocity; +x NED when
    # slower than 0.1 m/s), i.e. inside the tube
    "obstacle_appear": {"ahead_m": (float, 1.0), "radius_m": (float, 0.3),
                        "obstacle_id": (float, 60000.0)},
    # a ball starts distance_m from where the vehicle will be in distance_m / speed_mps (at
    # its present velocity), off its heading by offset_deg (horizontal), and flies straight
    # there at speed_mps
    "obstacle_fast": {"speed_mps": (float, 4.0), "distance_m": (float, 5.0),
                      "offset_deg": (float, 90.0), "radius_m": (float, 0.3),
                      "obstacle_id": (float, 60001.0)},
    # count static balls at once, seeded uniform in the box [box_min_m, box_max_m] (NED)
    "obstacle_burst": {"count": (float, 1000.0), "radius_m": (float, 0.05),
                       "box_min_m": (list, None), "box_max_m": (list, None),
                       "seed": (float, 0.0), "first_id": (float, 61000.0)},
}
POSE_NAN_VALUES = ("nan", "inf", "-inf")
# command_refused's ``command``: the app's command names (the MAV_CMD / mode each one uses is
# in autopilot.FakePx4._refused)
REFUSABLE = ("arm", "takeoff", "offboard", "hold", "land", "rtl")
FAULT_KINDS: tuple[str, ...] = tuple(sorted({**_WINDOWED, **_ONE_SHOT}))
DIRECTIONS = ("in", "out", "both")


class ScenarioError(ValueError):
    """A scenario file is malformed: the message names the file, key and value."""


@dataclass(frozen=True, slots=True)
class Fault:
    kind: str
    at_s: float
    duration_s: float | None = None
    args: Mapping[str, Any] = field(default_factory=dict)

    @property
    def one_shot(self) -> bool:
        return self.kind in _ONE_SHOT

    def active(self, t_s: float) -> bool:
        """Windowed fault in effect at ``t_s`` (one-shot faults are never 'active')."""
        if self.one_shot or t_s < self.at_s:
            return False
        return self.duration_s is None or t_s < self.at_s + self.duration_s


@dataclass(frozen=True, slots=True)
class LinkEffects:
    """What the datagram path must do right now (applied by the server)."""

    loss_in: float = 0.0  # probability 0..1 of dropping an inbound datagram
    loss_out: float = 0.0
    latency_in_s: float = 0.0
    latency_out_s: float = 0.0
    cut: bool = False
    dup_in: float = 0.0  # probability 0..1 that an inbound datagram is delivered twice
    dup_out: float = 0.0
    reorder_in: float = 0.0  # probability 0..1 that a datagram is held back by reorder_*_s
    reorder_out: float = 0.0
    reorder_in_s: float = 0.0
    reorder_out_s: float = 0.0


class FaultSchedule:
    """Which faults are active when; fires one-shot faults exactly once each."""

    def __init__(self, faults: Sequence[Fault] = ()) -> None:
        self.faults = tuple(sorted(faults, key=lambda f: f.at_s))
        self._fired: set[int] = set()

    def active(self, kind: str, t_s: float) -> list[Fault]:
        return [f for f in self.faults if f.kind == kind and f.active(t_s)]

    def is_active(self, kind: str, t_s: float) -> bool:
        return bool(self.active(kind, t_s))

    def due_one_shots(self, t_s: float) -> list[Fault]:
        """One-shot faults whose time has come and that have not fired yet (marks them fired)."""
        out = []
        for i, f in enumerate(self.faults):
            if f.one_shot and i not in self._fired and t_s >= f.at_s:
                self._fired.add(i)
                out.append(f)
        return out

    def link_effects(self, t_s: float) -> LinkEffects:
        loss_in = loss_out = lat_in = lat_out = 0.0
        for f in self.active("packet_loss", t_s):
            p = float(f.args["percent"]) / 100.0
            d = f.args.get("direction", "both")
            if d in ("in", "both"):
                loss_in = 1.0 - (1.0 - loss_in) * (1.0 - p)
            if d in ("out", "both"):
                loss_out = 1.0 - (1.0 - loss_out) * (1.0 - p)
        for f in self.active("latency", t_s):
            s = float(f.args["ms"]) / 1000.0
            d = f.args.get("direction", "both")
            if d in ("in", "both"):
                lat_in += s
            if d in ("out", "both"):
                lat_out += s
        cut = self.is_active("link_cut", t_s) or any(
            f.kind == "reboot" and f.at_s <= t_s < f.at_s + float(f.args["down_s"])
            for f in self.faults)  # a rebooting PX4 neither hears nor speaks
        dup = {"in": 0.0, "out": 0.0}
        reo = {"in": 0.0, "out": 0.0}
        reo_s = {"in": 0.0, "out": 0.0}
        for kind, prob in (("duplicate", dup), ("reorder", reo)):
            for f in self.active(kind, t_s):
                p = float(f.args["percent"]) / 100.0
                for side in ("in", "out"):
                    if f.args.get("direction", "both") in (side, "both"):
                        prob[side] = 1.0 - (1.0 - prob[side]) * (1.0 - p)
                        if kind == "reorder":
                            reo_s[side] = max(reo_s[side], float(f.args["ms"]) / 1000.0)
        return LinkEffects(loss_in, loss_out, lat_in, lat_out, cut, dup["in"], dup["out"],
                           reo["in"], reo["out"], reo_s["in"], reo_s["out"])


@dataclass(frozen=True, slots=True)
class Scenario:
    faults: tuple[Fault, ...] = ()
    obstacles: tuple[ScenarioObstacle, ...] = ()
    params: Mapping[str, float] = field(default_factory=dict)
    seed: int | None = None
    obstacle_rate_hz: float | None = None


def _num(src: str, key: str, value: object, *, positive: bool = False,
         nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(f"{src}: {key}: expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ScenarioError(f"{src}: {key}: must be finite, got {value!r}")
    if positive and v <= 0.0:
        raise ScenarioError(f"{src}: {key}: must be > 0, got {value!r}")
    if nonneg and v < 0.0:
        raise ScenarioError(f"{src}: {key}: must be ≥ 0, got {value!r}")
    return v


def _vec3(src: str, key: str, value: object) -> tuple[float, float, float]:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise ScenarioError(f"{src}: {key}: expected [x, y, z] in metres (NED), got {value!r}")
    x, y, z = (_num(src, f"{key}[{i}]", v) for i, v in enumerate(value))
    return (x, y, z)


def parse_fault(src: str, key: str, raw: object) -> Fault:
    if not isinstance(raw, Mapping):
        raise ScenarioError(f"{src}: {key}: expected a mapping, got {raw!r}")
    kind = raw.get("kind")
    if kind not in FAULT_KINDS:
        raise ScenarioError(
            f"{src}: {key}.kind: unknown fault kind {kind!r} "
            f"(expected one of {', '.join(FAULT_KINDS)})"
        )
    if "at_s" not in raw:
        raise ScenarioError(f"{src}: {key}.at_s: missing (seconds since boot)")
    at_s = _num(src, f"{key}.at_s", raw["at_s"], nonneg=True)
    duration = raw.get("duration_s")
    dur = None if duration is None else _num(src, f"{key}.duration_s", duration, positive=True)
    spec = {**_WINDOWED, **_ONE_SHOT}[kind]
    allowed = {"kind", "at_s", "duration_s", *spec}
    for k in raw:
        if k not in allowed:
            raise ScenarioError(
                f"{src}: {key}.{k}: unknown key for fault {kind!r} "
                f"(allowed: {', '.join(sorted(allowed))})"
            )
    args: dict[str, Any] = {}
    for name, (typ, default) in spec.items():
        value = raw.get(name, default)
        if value is None:
            raise ScenarioError(f"{src}: {key}.{name}: required for fault {kind!r}")
        if typ is float:
            args[name] = _num(src, f"{key}.{name}", value)
        elif typ is list:
            args[name] = _vec3(src, f"{key}.{name}", value)
        else:
            args[name] = value
    if kind in ("packet_loss", "duplicate", "reorder") and not 0.0 <= args["percent"] <= 100.0:
        raise ScenarioError(f"{src}: {key}.percent: must be in [0, 100], got {args['percent']!r}")
    if kind in ("latency", "reorder") and args["ms"] < 0.0:
        raise ScenarioError(f"{src}: {key}.ms: must be ≥ 0, got {args['ms']!r}")
    if kind == "pose_nan" and isinstance(args["value"], float):  # YAML .nan, --fault value=inf
        args["value"] = str(args["value"])
    if kind == "pose_nan" and args["value"] not in POSE_NAN_VALUES:
        raise ScenarioError(
            f"{src}: {key}.value: expected one of {POSE_NAN_VALUES}, got {args['value']!r}")
    for name in ("ahead_m", "radius_m", "speed_mps", "distance_m"):
        if name in args and not args[name] > 0.0:
            raise ScenarioError(f"{src}: {key}.{name}: must be > 0, got {args[name]!r}")
    for name in ("obstacle_id", "first_id", "count", "seed"):
        if name in args:
            v = args[name]
            top = 65535.0 - (args.get("count", 1.0) - 1.0 if name == "first_id" else 0.0)
            if v != int(v) or not (1.0 if name == "count" else 0.0) <= v <= top:
                raise ScenarioError(f"{src}: {key}.{name}: must be an integer in "
                                    f"[{0 if name != 'count' else 1}, {top:g}], got {v!r}")
            args[name] = int(v)
    if kind == "obstacle_burst" and not all(
            lo < hi for lo, hi in zip(args["box_min_m"], args["box_max_m"], strict=True)):
        raise ScenarioError(f"{src}: {key}.box_max_m: must exceed box_min_m on every axis, "
                            f"got {args['box_min_m']!r} .. {args['box_max_m']!r}")
    if kind == "reboot" and not args["down_s"] > 0.0:
        raise ScenarioError(f"{src}: {key}.down_s: must be > 0, got {args['down_s']!r}")
    if kind == "command_refused" and args["command"] not in REFUSABLE:
        raise ScenarioError(
            f"{src}: {key}.command: expected one of {REFUSABLE}, got {args['command']!r}")
    if "direction" in args and args["direction"] not in DIRECTIONS:
        raise ScenarioError(
            f"{src}: {key}.direction: expected one of {DIRECTIONS}, got {args['direction']!r}"
        )
    return Fault(kind=kind, at_s=at_s, duration_s=dur, args=args)


def parse_obstacle(src: str, key: str, raw: object) -> ScenarioObstacle:
    """One ``obstacles:`` entry (local NED, 3D) → the simulator's :class:`ObstacleSpec` plus
    its wire id; the parser is the simulator's (shared with mission files)."""
    try:
        oid, spec = parse_obstacle_entry(raw, dim=3)
    except ObstacleSpecError as exc:
        where = f"{key}.{exc.key}" if exc.key else key
        raise ScenarioError(f"{src}: {where}: {exc.detail}") from exc
    return ScenarioObstacle(oid, spec)


def parse_scenario(data: object, src: str = "<scenario>") -> Scenario:
    """Validate a scenario already loaded from YAML; ``src`` names it in errors."""
    if data is None:
        return Scenario()
    if not isinstance(data, Mapping):
        raise ScenarioError(f"{src}: top level: expected a mapping, got {data!r}")
    allowed = {"seed", "params", "faults", "obstacles", "obstacle_rate_hz"}
    for k in data:
        if k not in allowed:
            raise ScenarioError(f"{src}: {k}: unknown key (allowed: {', '.join(sorted(allowed))})")
    faults_raw = data.get("faults") or []
    obst_raw = data.get("obstacles") or []
    if not isinstance(faults_raw, list):
        raise ScenarioError(f"{src}: faults: expected a list, got {faults_raw!r}")
    if not isinstance(obst_raw, list):
        raise ScenarioError(f"{src}: obstacles: expected a list, got {obst_raw!r}")
    faults = tuple(parse_fault(src, f"faults[{i}]", f) for i, f in enumerate(faults_raw))
    obstacles = tuple(parse_obstacle(src, f"obstacles[{i}]", o) for i, o in enumerate(obst_raw))
    ids = [o.obstacle_id for o in obstacles]
    if len(set(ids)) != len(ids):
        raise ScenarioError(f"{src}: obstacles: duplicate id in {ids}")
    params_raw = data.get("params") or {}
    if not isinstance(params_raw, Mapping):
        raise ScenarioError(f"{src}: params: expected a mapping NAME: value, got {params_raw!r}")
    params = {str(k): _num(src, f"params.{k}", v) for k, v in params_raw.items()}
    seed = data.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise ScenarioError(f"{src}: seed: expected an integer, got {seed!r}")
    rate = data.get("obstacle_rate_hz")
    rate_f = None if rate is None else _num(src, "obstacle_rate_hz", rate, positive=True)
    return Scenario(faults, obstacles, params, seed, rate_f)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file."""
    import yaml

    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ScenarioError(f"{p}: cannot read scenario: {exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{p}: not valid YAML: {exc}") from exc
    return parse_scenario(data, str(p))
