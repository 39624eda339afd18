"""Mission files: YAML → a validated :class:`Mission` and its NED-resolved :class:`LoadedMission`.

Why so strict: a mission file is what a person edits before a real flight. Every problem is
reported at once, each as ``FILE:LINE: key.path[2].sub: what is wrong, got VALUE; allowed:
...``, and nothing in the file can make the loader run code, read other files or use
unbounded memory:

* size is checked before parsing (:data:`MAX_FILE_BYTES`), bytes must be UTF-8 (a bad byte is
  located), YAML is parsed with the safe loader and only the core tags are accepted (a
  ``!!python/...`` tag is an error, located);
* the composed node graph is walked once with a bound on the nodes visited, aliases counted
  each time they are used (:data:`MAX_NODES`): an alias bomb is refused before anything is
  constructed from it; duplicate keys are errors (PyYAML would keep the last silently);
* every mapping key's and sequence item's line is recorded, so a pydantic error's ``loc``
  (and every semantic check's key path) maps to FILE:LINE.

After the schema, the semantic checks: dims agree (2 or 3 everywhere; 2D needs altitude_m),
the profile and its overrides (``core.profiles``), obstacle entries (the simulator's one
parser, ``sim.obstacles.parse_obstacle_entry``), ``log.dir`` relative without ``..``, start and
target inside the geofence, the paper's assumptions per leg (``core.assumptions.
check_mission_assumptions``: k1·t_c > 1, ρ_max ≤ min(d_S, d_T), Γ(0) clear, average speed,
Γ ⊂ X) and the target ball clear of every scripted obstacle at t_c. Legs that do not chain
(leg i+1's start ball misses leg i's target centre) are not errors: a transit is flown, and
:attr:`LoadedMission.notes` says so.

Obstacle clocks: ``virtual`` obstacles run on s since the first leg's clock started; leg i is
checked at its nominal start Σ_{j<i}(t_c,j + stay_j) (a transit or a late start shifts it; the
runtime's per-tick certificate is the real gate). ``simulated`` obstacles run on s since the
fake PX4 booted; the start/target checks evaluate them as if the first leg started at boot.
"""

from __future__ import annotations

import math
import os
import re
import stat
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import TYPE_CHECKING, Any, Union, get_args, get_origin

import numpy as np
import yaml
from pydantic import BaseModel, ValidationError

from stt_offboard.core.assumptions import check_accel_envelope, check_mission_assumptions
from stt_offboard.core.flight_stack import FlightStackParams
from stt_offboard.core.profiles import PROFILES, get_profile, with_overrides
from stt_offboard.core.types import ObstacleSet, ReachAvoidTask, Workspace
from stt_offboard.mission.frames import box_to_ned, spec_to_ned, to_ned
from stt_offboard.mission.schema import Mission
from stt_offboard.sim.obstacles import (
    Bouncing,
    Circular,
    ConstantVelocity,
    ObstacleField,
    ObstacleSpec,
    ObstacleSpecError,
    parse_obstacle_entry,
)

if TYPE_CHECKING:  # fake_px4 and link (asyncio, the codec) only when used: `check` is fast
    from stt_offboard.fake_px4.obstacles import ScenarioObstacle
    from stt_offboard.link.signing import SigningConfig

__all__ = [
    "MAX_FILE_BYTES",
    "MAX_NODES",
    "LegNed",
    "LoadedMission",
    "MissionError",
    "load_mission",
    "load_mission_text",
    "resolve_declared_path",
]

MAX_FILE_BYTES = 1 << 20  # 1 MiB: a dense mission with hundreds of obstacles is ~100 kB
MAX_NODES = 100_000  # YAML nodes visited, aliases counted at every use
MAX_DEPTH = 64  # nesting (a mission is < 10 deep)
_CORE_TAGS = frozenset(f"tag:yaml.org,2002:{t}" for t in (
    "str", "int", "float", "bool", "null", "seq", "map", "merge", "timestamp"))
_NUMBER_TAGS = frozenset(f"tag:yaml.org,2002:{t}" for t in ("int", "float"))
MAX_NUMBER_CHARS = 100  # digits of one number literal

Path_ = tuple[str | int, ...]


class MissionError(ValueError):
    """An invalid mission file. ``problems``: one line per problem, each
    ``FILE:LINE: key.path: what is wrong, got VALUE; allowed: ...``; the message lists all."""

    def __init__(self, source: str, problems: Sequence[str]) -> None:
        self.source = source
        self.problems = tuple(problems)
        n = len(self.problems)
        head = f"{source}: invalid mission ({n} problem{'s' if n != 1 else ''}):"
        super().__init__("\n".join([head, *self.problems]))


@dataclass(frozen=True, slots=True)
class LegNed:
    """One leg as the runtime flies it: the task of Definition 2.1 in PX4 local NED.

    2D missions: ``task`` is 2D in (n, e), flown at ``altitude_ned_m`` (= −altitude_m);
    3D: ``altitude_ned_m`` is None. ``task.workspace`` is the geofence box in NED, if any."""

    name: str
    task: ReachAvoidTask
    stay_s: float
    start_late_margin_s: float
    altitude_ned_m: float | None = None
    # nominal start on the virtual obstacles' clock: Σ_{j<i} (t_c,j + stay_j)
    nominal_start_s: float = 0.0
    # the previous leg's target centre (or, for leg 0, the takeoff point) is outside this
    # leg's start ball: the runtime flies a transit into it before starting the leg clock
    needs_transit: bool = False


@dataclass(frozen=True, slots=True)
class LoadedMission:
    """A validated mission with everything resolved the way the app uses it (NED)."""

    mission: Mission
    source: str
    profile: FlightStackParams  # the named profile with the file's overrides applied
    legs_ned: tuple[LegNed, ...]
    # ``at(t_s) -> ObstacleSet`` in NED with the file's ids, mission dim; t = s since the
    # first leg's clock started (virtual) / since the fake PX4 booted (simulated)
    virtual_obstacles: ObstacleField
    simulated_obstacles: ObstacleField
    geofence_ned: Workspace | None
    takeoff_altitude_m: float  # above home, up positive (PX4 NAV_TAKEOFF)
    dim: int
    altitude_ned_m: float | None = None  # 2D missions: −altitude_m
    notes: tuple[str, ...] = ()  # not errors: transits that will be flown, etc.
    # MAVLink 2 signing with the key read once here (SigningConfig's repr hides the key); the
    # app sets initial_unix_time_s at start. None: that link is unsigned.
    autopilot_signing: SigningConfig | None = None
    obstacle_signing: SigningConfig | None = None

    def simulated_for_fake(self) -> tuple[ScenarioObstacle, ...]:
        """The simulated obstacles as the fake PX4's scenario obstacles (3D NED; a 2D
        mission's are lifted to its altitude, no vertical motion)."""
        from stt_offboard.fake_px4.obstacles import ScenarioObstacle

        specs = self.simulated_obstacles.specs
        ids = [int(i) for i in self.simulated_obstacles.at(0.0).ids]
        if self.dim == 3:
            return tuple(ScenarioObstacle(i, s) for i, s in zip(ids, specs, strict=True))
        assert self.altitude_ned_m is not None
        return tuple(ScenarioObstacle(i, _lift_to_3d(s, self.altitude_ned_m))
                     for i, s in zip(ids, specs, strict=True))

    def summary(self) -> str:
        """One line for ``stt-offboard check``."""
        m = self.mission
        t_total = sum(leg.task.t_c_s + leg.stay_s for leg in self.legs_ned)
        fence = "geofence" if self.geofence_ned is not None else "no geofence"
        return (f"{self.source}: OK: mission {m.name!r}, {self.dim}D ({m.frame} file), profile "
                f"{m.vehicle.profile!r}, {len(self.legs_ned)} leg(s), {t_total:g} s of legs, "
                f"{self.virtual_obstacles.count} virtual / {self.simulated_obstacles.count} "
                f"simulated obstacle(s), {fence}")


# --------------------------------------------------------------------------- YAML with lines

class _Problems:
    """Collects located problems; ``lines`` maps a key path to its 1-based line."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.items: list[tuple[int, str]] = []
        self.lines: dict[Path_, int] = {}

    def line_of(self, path: Path_) -> int:
        for n in range(len(path), -1, -1):
            line = self.lines.get(tuple(path[:n]))
            if line is not None:
                return line
        return 1

    def add(self, path: Path_, what: str, got: object = None, allowed: object = None, *,
            has_got: bool = True, line: int | None = None, got_text: str | None = None
            ) -> None:
        text = f"{self.source}:{line if line is not None else self.line_of(path)}: "
        text += f"{_path_str(path) or '(top level)'}: {what}"
        if has_got:
            text += f", got {got_text if got_text is not None else _short(got)}"
        if allowed is not None:
            text += f"; allowed: {allowed}"
        self.items.append((line if line is not None else self.line_of(path), text))

    def raise_if_any(self) -> None:
        if self.items:
            raise MissionError(self.source, [t for _, t in sorted(self.items,
                                                                   key=lambda it: it[0])])


def _path_str(path: Path_) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def _short(value: object, limit: int = 80) -> str:
    r = repr(value)
    return r if len(r) <= limit else r[: limit - 3] + "..."


_SAFE_LOADER: Callable[[str], Any] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _TooMany(Exception):
    pass


def _index_nodes(loader: Any, root: yaml.Node, probs: _Problems) -> None:
    """Walk the composed graph once: record lines, refuse non-core tags, duplicate keys,
    complex keys, recursion and more than MAX_NODES visits (aliases re-visit their node)."""
    count = 0
    stack: list[int] = []  # ids of the nodes being walked (a recursive alias revisits one)

    def key_of(k: yaml.Node) -> object:
        if not isinstance(k, yaml.ScalarNode):
            return None
        try:
            return loader.construct_object(k)
        except ValueError:  # e.g. an int key past Python's digit limit: a bad key, reported
            return k.value

    def walk(node: yaml.Node, path: Path_) -> None:
        nonlocal count
        count += 1
        if count > MAX_NODES:
            raise _TooMany
        line = node.start_mark.line + 1
        if node.tag not in _CORE_TAGS:
            tag = node.tag.replace("tag:yaml.org,2002:", "!!")
            probs.add(path, f"YAML tag {tag} is not allowed", node.value
                      if isinstance(node, yaml.ScalarNode) else type(node).__name__,
                      "the safe core tags (str, int, float, bool, null, seq, map)", line=line)
            return
        if isinstance(node, yaml.ScalarNode) and node.tag in _NUMBER_TAGS and \
                len(node.value) > MAX_NUMBER_CHARS:  # int("9" * 5000) raises; no mission needs it
            probs.add(path, f"number literal longer than {MAX_NUMBER_CHARS} characters",
                      node.value, "a number that fits a float", line=line)
            return
        if len(stack) >= MAX_DEPTH or id(node) in stack:
            what = ("recursive alias" if id(node) in stack
                    else f"nested deeper than {MAX_DEPTH} levels")
            probs.add(path, what, has_got=False, line=line)
            return
        stack.append(id(node))
        if isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                probs.lines.setdefault((*path, i), item.start_mark.line + 1)
                walk(item, (*path, i))
        elif isinstance(node, yaml.MappingNode):
            seen: set[object] = set()
            merged: list[yaml.Node] = []
            for k, v in node.value:
                kl = k.start_mark.line + 1
                if not isinstance(k, yaml.ScalarNode):
                    probs.add(path, "a mapping key must be a plain scalar", type(k).__name__,
                              line=kl)
                    continue
                if k.tag == "tag:yaml.org,2002:merge":
                    merged.extend(v.value if isinstance(v, yaml.SequenceNode) else [v])
                    continue
                key = key_of(k)
                if not isinstance(key, str | int | float | bool):  # None (`~:`) too
                    probs.add((*path, str(k.value)), "bad mapping key", k.value, line=kl)
                    continue
                sub = (*path, key if isinstance(key, int) and not isinstance(key, bool)
                       else str(key))
                if key in seen:
                    probs.add(sub, "duplicate key", k.value, line=kl)
                    continue
                seen.add(key)
                probs.lines[sub] = kl
                walk(v, sub)
            for m in merged:  # `<<: *anchor`: keys not given explicitly come from m
                count += 1
                if not isinstance(m, yaml.MappingNode):
                    probs.add(path, "a merge key (<<) needs a mapping", type(m).__name__,
                              line=m.start_mark.line + 1)
                    continue
                for k, v in m.value:
                    if isinstance(k, yaml.ScalarNode) and k.tag != "tag:yaml.org,2002:merge":
                        key = key_of(k)
                        if key in seen:
                            continue
                        seen.add(key)
                        sub = (*path, str(key))
                        probs.lines.setdefault(sub, k.start_mark.line + 1)
                        walk(v, sub)
        stack.pop()

    probs.lines[()] = root.start_mark.line + 1
    walk(root, ())


def _parse_yaml(raw: bytes, probs: _Problems) -> object:
    """Bytes → Python data, with ``probs.lines`` filled; problems raise MissionError."""
    if len(raw) > MAX_FILE_BYTES:
        probs.add((), f"file too large ({len(raw)} bytes)", has_got=False,
                  allowed=f"at most {MAX_FILE_BYTES} bytes", line=1)
        probs.raise_if_any()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        probs.add((), f"not UTF-8 text (byte {exc.start})", raw[exc.start:exc.start + 1],
                  "UTF-8 only", line=line)
        probs.raise_if_any()
    # libyaml's composer when present (10-20x faster on a 1,000-obstacle mission; its nodes
    # carry start_mark.line like the pure-Python ones), else PyYAML's own.
    loader = _SAFE_LOADER(text)
    try:
        try:
            root = loader.get_single_node()
        except yaml.MarkedYAMLError as exc:
            mark = exc.problem_mark or exc.context_mark
            line = mark.line + 1 if mark is not None else 1
            what = " ".join(x for x in (exc.context, exc.problem) if x)
            probs.add((), f"YAML syntax error: {what}", has_got=False, line=line)
            probs.raise_if_any()
        except yaml.YAMLError as exc:  # ReaderError (a control character): no mark, a position
            pos = getattr(exc, "position", None)
            line = text.count("\n", 0, pos) + 1 if isinstance(pos, int) else 1
            what = getattr(exc, "reason", None) or str(exc)
            char = getattr(exc, "character", None)
            code = ord(char) if isinstance(char, str) and len(char) == 1 else char
            probs.add((), f"YAML error: {what}", has_got=code is not None,
                      got_text=f"character #x{code:04x}" if isinstance(code, int)
                      else repr(code), line=line)
            probs.raise_if_any()
        if root is None:
            probs.add((), "empty file", has_got=False, allowed="a mission mapping", line=1)
            probs.raise_if_any()
        assert root is not None
        try:
            _index_nodes(loader, root, probs)
        except _TooMany:
            probs.add((), f"more than {MAX_NODES} YAML nodes (aliases counted at every use: "
                      "an alias bomb?)", has_got=False, line=1)
        probs.raise_if_any()
        try:
            return loader.construct_document(root)
        except yaml.MarkedYAMLError as exc:
            mark = exc.problem_mark or exc.context_mark
            line = mark.line + 1 if mark is not None else 1
            probs.add((), f"YAML error: {exc.problem}", has_got=False, line=line)
            probs.raise_if_any()
            raise AssertionError("unreachable") from exc
        except ValueError as exc:  # a constructor's own limit; the walk above catches known ones
            probs.add((), f"YAML value error: {exc}", has_got=False, line=1)
            probs.raise_if_any()
            raise AssertionError("unreachable") from exc
    finally:
        loader.dispose()


# --------------------------------------------------------------------------- pydantic errors

def _strip_optional(ann: Any) -> Any:
    if get_origin(ann) is Union or type(ann).__name__ == "UnionType":
        args = [a for a in get_args(ann) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return ann


def _model_at(loc: Sequence[str | int]) -> type[BaseModel] | None:
    """The pydantic model class reached by following ``loc`` from Mission (None if not one)."""
    cur: Any = Mission
    for part in loc:
        cur = _strip_optional(cur)
        if isinstance(cur, type) and issubclass(cur, BaseModel):
            field = cur.model_fields.get(str(part))
            if field is None:
                return None
            cur = field.annotation
        elif get_origin(cur) in (list, tuple) and isinstance(part, int):
            cur = get_args(cur)[0]
        else:
            return None
    cur = _strip_optional(cur)
    return cur if isinstance(cur, type) and issubclass(cur, BaseModel) else None


def _data_path(data: object, loc: Sequence[str | int], missing: bool) -> Path_:
    """pydantic's loc → the key path in the file (union-member tags like 'float' dropped)."""
    out: list[str | int] = []
    cur = data
    for i, part in enumerate(loc):
        in_map = isinstance(cur, Mapping) and part in cur
        in_list = isinstance(cur, list) and isinstance(part, int) and 0 <= part < len(cur)
        if in_map or in_list:
            out.append(part)
            cur = cur[part]  # type: ignore[index]
        elif missing and i == len(loc) - 1:
            out.append(part)
        # else: a union member's tag or a model-level location: not a file key
    return tuple(out)


_ALLOWED_BY_TYPE: dict[str, Callable[[Mapping[str, Any]], str]] = {
    "greater_than": lambda c: f"> {c.get('gt')}",
    "greater_than_equal": lambda c: f">= {c.get('ge')}",
    "less_than": lambda c: f"< {c.get('lt')}",
    "less_than_equal": lambda c: f"<= {c.get('le')}",
    "literal_error": lambda c: str(c.get("expected")),
    "finite_number": lambda c: "a finite number",
    "too_short": lambda c: f"at least {c.get('min_length')} item(s)",
    "too_long": lambda c: f"at most {c.get('max_length')} item(s)",
    "string_too_short": lambda c: f"at least {c.get('min_length')} character(s)",
}


def _report_validation(exc: ValidationError, data: object, probs: _Problems) -> None:
    for err in exc.errors(include_url=False):
        etype = err["type"]
        loc = tuple(err["loc"])
        path = _data_path(data, loc, missing=etype == "missing")
        msg = str(err["msg"])
        msg = msg.removeprefix("Value error, ")
        msg = msg[:1].lower() + msg[1:]
        ctx: Mapping[str, Any] = err.get("ctx") or {}
        allowed: str | None = None
        if etype in _ALLOWED_BY_TYPE:
            allowed = _ALLOWED_BY_TYPE[etype](ctx)
        if etype == "extra_forbidden":
            model = _model_at(loc[:-1])
            msg = "unknown key"
            if model is not None:
                allowed = ", ".join(model.model_fields)
        if etype == "missing":
            probs.add(path, "required key missing", has_got=False, allowed=None)
            continue
        if etype == "float_parsing" and isinstance(err.get("input"), str) and \
                err["input"].strip().lower() in ("nan", ".nan", "inf", ".inf", "-.inf"):
            allowed = "a finite number"
        probs.add(path, msg, err.get("input"), allowed)


def _bools_for_numbers(data: object, ann: Any, path: Path_, probs: _Problems) -> None:
    """pydantic's lax mode reads ``true`` as 1 for a float or int field (``radius_m: true``
    would fly a 1 m ball): a YAML boolean where the schema wants a number is refused, located."""
    ann = _strip_optional(ann)
    if isinstance(data, bool):
        if ann in (float, int):
            probs.add(path, "a boolean where a number is expected", data, "a number")
        return
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        if isinstance(data, Mapping):
            for name, field in ann.model_fields.items():
                if name in data:
                    _bools_for_numbers(data[name], field.annotation, (*path, name), probs)
        return
    origin, args = get_origin(ann), get_args(ann)
    if origin in (list, tuple) and isinstance(data, list) and args:
        for i, item in enumerate(data):
            if origin is list or args[-1] is Ellipsis:
                sub = args[0]
            elif i < len(args):
                sub = args[i]
            else:
                break
            _bools_for_numbers(item, sub, (*path, i), probs)
    elif origin is dict and isinstance(data, Mapping) and len(args) == 2:
        for k, v in data.items():
            _bools_for_numbers(v, args[1], (*path, str(k)), probs)


# --------------------------------------------------------------------------- semantic checks

def _resolve_profile(m: Mission, probs: _Problems) -> FlightStackParams | None:
    """The named profile with the overrides applied group by group (each error located at
    its group, or at the key the error names)."""
    base: Path_ = ("vehicle", "profile")
    names = tuple(PROFILES)
    try:
        prof = get_profile(m.vehicle.profile)
    except (KeyError, ValueError) as exc:
        probs.add(base, f"unknown profile ({_exc_text(exc)})", m.vehicle.profile,
                  ", ".join(names) if names else None)
        return None
    ov = m.vehicle.overrides
    for group in ("tube", "funnel", "limits", "lookahead", "guard", "target_approach"):
        value = getattr(ov, group)
        if value == {}:  # {} = no change; None = stage off
            continue
        try:
            prof = with_overrides(prof, **{group: value})
        except (ValueError, TypeError, KeyError) as exc:
            text = _exc_text(exc)
            where: Path_ = ("vehicle", "overrides", group)
            for key in (value or {}):
                if re.search(rf"\b{re.escape(str(key))}\b", text):
                    where = (*where, str(key))
                    break
            got = value.get(where[-1]) if isinstance(value, dict) and len(where) == 4 else value
            probs.add(where, f"invalid override ({text})", got)
    _check_speed_under_drag(m, prof, probs)
    return prof


DRAG_ACCEL_SHARE = 0.5  # of accel_max_xy_mps2 that holding the top speed against drag may use


def _check_speed_under_drag(m: Mission, prof: FlightStackParams, probs: _Problems) -> None:
    """The tube's centre may run at centre_speed_max_mps; a vehicle following it against
    linear drag k needs k·v of acceleration just to hold that speed (PX4 does not compensate
    drag in acceleration mode). More than DRAG_ACCEL_SHARE of the limit leaves the funnel too
    little to converge, so the plan is infeasible."""
    k = m.vehicle.drag_per_s
    v = prof.tube.centre_speed_max_mps
    budget = DRAG_ACCEL_SHARE * prof.limits.accel_max_xy_mps2
    if k * v > budget:
        in_file = "centre_speed_max_mps" in m.vehicle.overrides.tube
        where: Path_ = (("vehicle", "overrides", "tube", "centre_speed_max_mps") if in_file
                        else ("vehicle", "drag_per_s"))
        probs.add(where, f"speed plan infeasible under drag: drag_per_s·centre_speed_max_mps = "
                  f"{k:g}·{v:g} = {k * v:g} m/s² > {DRAG_ACCEL_SHARE:g}·accel_max_xy_mps2 = "
                  f"{budget:g} m/s²", v if in_file else k,
                  f"centre_speed_max_mps ≤ {budget / k if k else float('inf'):.3g} m/s")


def _exc_text(exc: BaseException) -> str:
    return str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)


def _obstacle_specs(m: Mission, data: Mapping[str, Any], dim: int, group: str,
                    probs: _Problems) -> list[tuple[int, ObstacleSpec]]:
    """Each entry through the one parser (raw YAML mapping, so every key is seen), → NED."""
    raw_list = ((data.get("obstacles") or {}).get(group)) or []
    out: list[tuple[int, ObstacleSpec]] = []
    for i, raw in enumerate(raw_list):
        base: Path_ = ("obstacles", group, i)
        try:
            oid, spec = parse_obstacle_entry(raw, dim)
        except ObstacleSpecError as exc:
            key = exc.key
            path: Path_ = base
            if key:
                mt = re.fullmatch(r"(\w+)(?:\[(\d+)\])?", key)
                if mt:
                    path = (*base, mt.group(1)) + ((int(mt.group(2)),) if mt.group(2) else ())
            detail, got_text = exc.detail, None
            mg = re.search(r",? got (.*)$", detail)
            if mg:
                detail, got_text = detail[: mg.start()], mg.group(1)
            allowed = None
            ma = re.search(r" \(allowed: (.*)\)$", detail)
            if ma:
                detail, allowed = detail[: ma.start()], ma.group(1)
            if got_text is None and key and isinstance(raw, Mapping) and key in raw:
                got_text = _short(raw[key])
            probs.add(path, detail, allowed=allowed, got_text=got_text,
                      has_got=got_text is not None)
            continue
        out.append((oid, spec_to_ned(spec, m.frame, dim)))
    return out


def _lift_to_3d(spec: ObstacleSpec, d_ned_m: float) -> ObstacleSpec:
    """A 2D (n, e) obstacle script → 3D at down-coordinate ``d_ned_m``, no vertical motion."""
    mo = spec.motion
    z = (d_ned_m,)
    if isinstance(mo, ConstantVelocity):
        new: Any = ConstantVelocity(mo.start_m + z, (*mo.velocity_mps, 0.0))
    elif isinstance(mo, Bouncing):
        new = Bouncing(mo.start_m + z, (*mo.velocity_mps, 0.0), mo.box_lo_m + z,
                       mo.box_hi_m + z)
    elif isinstance(mo, Circular):
        a1 = (*(mo.axis1 or (1.0, 0.0)), 0.0)
        a2 = (*(mo.axis2 or (0.0, 1.0)), 0.0)
        new = replace(mo, centre_m=mo.centre_m + z, axis1=a1, axis2=a2)
    else:
        raise ValueError("a 2D random-walk obstacle cannot be lifted to 3D exactly")
    return replace(spec, motion=new)


def _at(field: ObstacleField, t_s: float, relabel_s: float) -> ObstacleSet:
    s = field.at(t_s)
    return replace(s, t_s=relabel_s)


def _assumption_path(i: int, message: str) -> Path_:
    leg: Path_ = ("legs", i)
    if message.startswith(("k1*t_c", "average speed")):
        return (*leg, "t_c_s")
    if message.startswith("rho_max_m"):
        return (*leg, "start", "radius_m")
    if message.startswith("start not clear") or message.startswith("start s"):
        return (*leg, "start", "centre_m")
    if message.startswith("target"):
        return (*leg, "target", "centre_m")
    return leg


def _check_semantics(m: Mission, data: Mapping[str, Any], probs: _Problems) -> LoadedMission:
    """Everything the per-key schema cannot see; raises MissionError with all problems."""
    dim = len(m.legs[0].start.centre_m)
    frame = m.frame
    # --- dims
    vectors: list[tuple[Path_, tuple[float, ...]]] = []
    for i, leg in enumerate(m.legs):
        vectors += [(("legs", i, "start", "centre_m"), leg.start.centre_m),
                    (("legs", i, "target", "centre_m"), leg.target.centre_m)]
    if m.geofence is not None:
        vectors += [(("geofence", "lo_m"), m.geofence.lo_m), (("geofence", "hi_m"),
                                                               m.geofence.hi_m)]
    dims_ok = True
    for path, v in vectors:
        if len(v) != dim:
            dims_ok = False
            probs.add(path, f"has {len(v)} components but legs[0].start.centre_m has {dim} "
                      "(a mission is all 2D or all 3D)", list(v), f"{dim} components")
    if dim == 2 and m.altitude_m is None:
        probs.add(("altitude_m",), "required for a 2D mission (the fixed flight altitude, "
                  "up positive)", has_got=False, line=probs.line_of(("legs", 0, "start")))
    if dim == 3 and m.altitude_m is not None:
        probs.add(("altitude_m",), "only for 2D missions (a 3D mission's z is its altitude)",
                  m.altitude_m)
    # --- log.dir: the only path a mission names
    d = m.log.dir
    if PurePosixPath(d).is_absolute() or PureWindowsPath(d).is_absolute() or \
            PureWindowsPath(d).drive or ".." in re.split(r"[\\/]", d):
        probs.add(("log", "dir"), "must be a relative path without '..'", d,
                  "a relative directory such as logs or logs/first_flight")
    # --- signing keys and the obstacle link
    autopilot_signing, obstacle_signing = _check_links(m, probs)
    # --- profile
    prof = _resolve_profile(m, probs)
    # --- obstacles (the one parser; NED)
    virt = _obstacle_specs(m, data, dim, "virtual", probs)
    simu = _obstacle_specs(m, data, dim, "simulated", probs)
    seen: dict[int, Path_] = {}
    for group, entries in (("virtual", m.obstacles.virtual), ("simulated",
                                                              m.obstacles.simulated)):
        for i, o in enumerate(entries):
            here: Path_ = ("obstacles", group, i, "id")
            if o.id in seen:
                probs.add(here, f"duplicate obstacle id (also {_path_str(seen[o.id])})", o.id,
                          "ids unique over virtual and simulated obstacles")
            else:
                seen[o.id] = here
            if dim == 2 and group == "simulated" and o.kind == "random_walk":
                probs.add(("obstacles", group, i, "kind"), "a 2D mission's simulated obstacles "
                          "are published in 3D, and a random walk cannot be lifted exactly",
                          o.kind, "constant_velocity, bounce, circle")
    if not dims_ok or len(probs.items):
        probs.raise_if_any()
    v_field = ObstacleField([s for _, s in virt], dim, ids=[i for i, _ in virt])
    s_field = ObstacleField([s for _, s in simu], dim, ids=[i for i, _ in simu])
    # --- geofence
    fence_ned: Workspace | None = None
    if m.geofence is not None:
        lo, hi = box_to_ned(m.geofence.lo_m, m.geofence.hi_m, frame)
        fence_ned = Workspace(lo_m=lo, hi_m=hi)
        g = m.geofence
        outside_legs: set[int] = set()
        for i, leg in enumerate(m.legs):
            for which, ball in (("start", leg.start), ("target", leg.target)):
                c = ball.centre_m
                if not all(a <= x <= b for a, x, b in zip(g.lo_m, c, g.hi_m, strict=True)):
                    outside_legs.add(i)
                    probs.add(("legs", i, which, "centre_m"), f"{which} centre outside the "
                              "geofence", list(c), f"inside [{list(g.lo_m)}, {list(g.hi_m)}]")
    else:
        outside_legs = set()
    # --- legs: NED tasks, chaining, the paper's assumptions (not for a leg already reported
    # outside the geofence: its workspace verdicts would only repeat that)
    alt_ned = -m.altitude_m if (dim == 2 and m.altitude_m is not None) else None
    takeoff_enu = (0.0, 0.0, m.takeoff.altitude_m)
    takeoff_ned = to_ned(takeoff_enu, "enu")[:dim]  # home = the local origin
    notes: list[str] = []
    legs_ned: list[LegNed] = []
    t0 = 0.0
    prev_ned: tuple[float, ...] = takeoff_ned
    for i, leg in enumerate(m.legs):
        s_ned = to_ned(leg.start.centre_m, frame)
        eta_ned = to_ned(leg.target.centre_m, frame)
        task = ReachAvoidTask(start_m=s_ned, start_radius_m=leg.start.radius_m,
                              target_m=eta_ned, target_radius_m=leg.target.radius_m,
                              t_c_s=leg.t_c_s, workspace=fence_ned)
        gap = math.dist(prev_ned, s_ned)
        transit = not gap < leg.start.radius_m
        if transit:
            frm = "the takeoff point" if i == 0 else f"legs[{i - 1}]'s target centre"
            notes.append(f"legs[{i}] ({leg.name or 'unnamed'}): {frm} is {gap:.3g} m from the "
                         f"start centre (start radius {leg.start.radius_m:g} m): a transit "
                         "will be flown into the start ball before the leg clock starts")
        legs_ned.append(LegNed(name=leg.name or f"leg{i}", task=task, stay_s=leg.stay_s,
                               start_late_margin_s=leg.start_late_margin_s,
                               altitude_ned_m=alt_ned, nominal_start_s=t0,
                               needs_transit=transit))
        if prof is not None and i not in outside_legs:
            tube = prof.tube
            v0 = _at(v_field, t0, 0.0)
            obs0 = ObstacleSet.concat((v0, _at(s_field, t0, 0.0)), v0.t_s)
            try:
                verdict = check_mission_assumptions(task, tube, obs0)
            except ValueError as exc:
                probs.add(("legs", i), f"unusable task ({exc})", has_got=False)
            else:
                for msg in verdict.messages:
                    probs.add(_assumption_path(i, msg), f"paper assumption fails: {msg}",
                              has_got=False)
            # Assumption 3.1 at t_c: B(η, ρ_max) clear of every obstacle (inflated)
            v_tc = _at(v_field, t0 + leg.t_c_s, leg.t_c_s)
            obs_tc = ObstacleSet.concat((v_tc, _at(s_field, t0 + leg.t_c_s, leg.t_c_s)),
                                        v_tc.t_s)
            if obs_tc.count:
                gaps = (np.linalg.norm(obs_tc.centres_m - np.asarray(eta_ned), axis=1)
                        - obs_tc.radii_m - tube.vehicle_radius_m)
                for j in np.flatnonzero(gaps <= tube.rho_max_m):
                    probs.add(("legs", i, "target", "centre_m"),
                              f"target not clear at t_c = {leg.t_c_s:g} s: obstacle id "
                              f"{int(obs_tc.ids[j])} is {gaps[j]:.3g} m from the target "
                              f"centre (surface, vehicle radius included)", list(
                                  leg.target.centre_m),
                              f"> rho_max_m = {tube.rho_max_m:g} m")
        prev_ned = eta_ned
        t0 += leg.t_c_s + leg.stay_s
    if prof is not None:
        speeds = [float(np.max(np.linalg.norm(f.at(t).velocities_mps, axis=1), initial=0.0))
                  for f in (v_field, s_field) for t in np.linspace(0.0, t0, 9)]
        try:
            warn = check_accel_envelope(prof.tube, max(speeds, default=0.0))
        except ValueError:
            warn = None
        if warn is not None:
            notes.append(f"vehicle.profile {m.vehicle.profile!r}: {warn}")
    probs.raise_if_any()
    assert prof is not None  # else a problem was reported
    return LoadedMission(
        mission=m, source=probs.source, profile=prof, legs_ned=tuple(legs_ned),
        virtual_obstacles=v_field, simulated_obstacles=s_field, geofence_ned=fence_ned,
        takeoff_altitude_m=m.takeoff.altitude_m, dim=dim, altitude_ned_m=alt_ned,
        notes=tuple(notes), autopilot_signing=autopilot_signing,
        obstacle_signing=obstacle_signing)


# --------------------------------------------------------------------------- links and keys

def resolve_declared_path(value: str, mission_dir: Path) -> Path:
    """A path a mission names: relative ones resolve against the mission file's directory and
    may not climb out of it with ``..`` (checked on the text, symlinks are not followed);
    absolute ones are taken as written. Raises ValueError saying why (the caller locates it)."""
    if "\x00" in value:  # os.stat would raise ValueError later, unlocated
        raise ValueError("a path may not contain a NUL character")
    if value.startswith("~"):  # not expanded: mission_dir/~/... is never what was meant
        raise ValueError("'~' is not expanded in a mission; write the absolute path")
    p = Path(value)
    if p.is_absolute():
        return p
    joined = Path(os.path.normpath(mission_dir / p))
    base = Path(os.path.normpath(mission_dir))
    if joined != base and base not in joined.parents:
        raise ValueError("a relative path may not leave the mission file's directory")
    return joined


def _mission_dir(source: str) -> Path:
    """The directory relative paths in the mission resolve against (the cwd for text)."""
    src = Path(source)
    return src.resolve().parent if src.is_file() else Path.cwd()


def _signing_config(sig: Any, base: Path_, mission_dir: Path,
                    probs: _Problems) -> SigningConfig | None:
    """Read and check one link's key file (exists, owner-only, 32 bytes / 64 hex) and its
    unsigned-allowed message names. Never puts the key in a message."""
    from stt_offboard.link.dialect import load_dialect
    from stt_offboard.link.signing import SigningConfig, SigningError, load_key

    dialect = load_dialect()
    ids: set[int] = set()
    for i, name in enumerate(sig.unsigned_allowed):
        mid = getattr(dialect, f"MAVLINK_MSG_ID_{name}", None)
        if not isinstance(mid, int):
            probs.add((*base, "unsigned_allowed", i), "unknown MAVLink message name", name,
                      "message names such as RADIO_STATUS, HEARTBEAT")
        else:
            ids.add(mid)
    where: Path_ = (*base, "key_file")
    try:
        path = resolve_declared_path(sig.key_file, mission_dir)
    except ValueError as exc:
        probs.add(where, str(exc), sig.key_file, "a path inside the mission's directory, or "
                  "an absolute path")
        return None
    try:
        st = path.stat()  # follows a symlink: the target's mode is what protects the key
    except OSError as exc:
        probs.add(where, f"signing key file {path} cannot be read ({exc.strerror or exc})",
                  sig.key_file, "an existing owner-only file")
        return None
    if not stat.S_ISREG(st.st_mode):
        probs.add(where, f"signing key file {path} is not a regular file", sig.key_file)
        return None
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077:
        link = " (through a symlink)" if path.is_symlink() else ""
        probs.add(where, f"signing key file {path}{link} is accessible by group or others "
                  f"(mode {mode:04o})", sig.key_file, "owner-only: chmod 600 (mode & 0o077 == 0)")
        return None
    try:
        key = load_key(path)
    except SigningError as exc:
        probs.add(where, str(exc), sig.key_file, "32 raw bytes or 64 hex digits")
        return None
    return SigningConfig(key, link_id=sig.link_id, require_signed=sig.require_signed,
                         unsigned_allowed_msg_ids=frozenset(ids))


def _check_links(m: Mission, probs: _Problems
                 ) -> tuple[SigningConfig | None, SigningConfig | None]:
    """Signing keys of the autopilot link and of the optional obstacle link, and that link's
    address (parsable, not the autopilot's)."""
    mission_dir = _mission_dir(probs.source)
    conn = m.connection
    ap = (None if conn.signing is None else
          _signing_config(conn.signing, ("connection", "signing"), mission_dir, probs))
    ol = m.obstacles.mavlink.connection
    if ol is None:
        return ap, None
    base: Path_ = ("obstacles", "mavlink", "connection")
    from stt_offboard.link.transport import parse_address

    try:
        parse_address(ol.address)
    except ValueError as exc:
        probs.add((*base, "address"), f"bad link address ({exc})", ol.address,
                  "udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, serial:DEVICE:BAUD")
    if ol.address == conn.address:
        probs.add((*base, "address"), "the obstacle link must not be the autopilot link "
                  "(connection.address)", ol.address, "another port or device")
    ob = (None if ol.signing is None else
          _signing_config(ol.signing, (*base, "signing"), mission_dir, probs))
    return ap, ob


# --------------------------------------------------------------------------- public API

def _load(raw: bytes, source: str) -> LoadedMission:
    probs = _Problems(source)
    data = _parse_yaml(raw, probs)
    if not isinstance(data, Mapping):
        probs.add((), "expected a mapping of mission keys at the top level", data,
                  ", ".join(Mission.model_fields))
        probs.raise_if_any()
    assert isinstance(data, Mapping)
    _bools_for_numbers(data, Mission, (), probs)
    try:
        mission = Mission.model_validate(data)
    except ValidationError as exc:
        _report_validation(exc, data, probs)
        probs.raise_if_any()
        raise AssertionError("unreachable") from exc
    probs.raise_if_any()
    return _check_semantics(mission, data, probs)


def load_mission_text(text: str | bytes, source: str = "<string>") -> LoadedMission:
    """Validate a mission given as text (or raw bytes); ``source`` names it in errors.
    Raises :class:`MissionError` listing every problem, located."""
    raw = text.encode("utf-8") if isinstance(text, str) else bytes(text)
    return _load(raw, source)


def load_mission(path: str | Path) -> LoadedMission:
    """Read and validate a mission file (size checked before reading it all)."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise MissionError(str(p), [f"{p}:1: (top level): file too large ({size} bytes); "
                                        f"allowed: at most {MAX_FILE_BYTES} bytes"])
        with p.open("rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise MissionError(str(p), [f"{p}:1: (top level): cannot read the file ({exc})"]
                           ) from exc
    return _load(raw, str(p))
