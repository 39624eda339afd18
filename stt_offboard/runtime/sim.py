"""``sim``: the fake PX4 on UDP loopback and the app flying a mission against it, one loop.

The fake is configured like a SITL vehicle set up for this app: the mission's expected PX4
parameters loaded (what `sitl/` does with a parameter file), the mission's ``simulated``
obstacles published as STT_OBSTACLE, optional vehicle drag and hover-thrust error (PX4 SITL's
SIH has both), and the faults given on the command line. Both run on the same event loop —
the real one (``--speed realtime``) or the virtual clock (``--speed fast``) — and talk over real
UDP sockets on 127.0.0.1; nothing in the app knows it is a simulation.

Fault specs: ``KIND@AT[+DURATION][:key=value,...]``, KIND a fake PX4 fault name
(docs/fake_px4.md; dashes or underscores; ``link-loss`` = ``link_cut``), AT seconds since the
fake booted, e.g. ``link-loss@6+2``, ``packet-loss@10+5:percent=20``, ``pilot-mode-change@14``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from stt_offboard.fake_px4.autopilot import FakePx4Config
from stt_offboard.fake_px4.faults import Fault, Scenario, ScenarioError, parse_fault
from stt_offboard.fake_px4.obstacle_link import (
    MAV_COMP_ID_OBSTACLE_AVOIDANCE,
    ObstacleLinkConfig,
)
from stt_offboard.fake_px4.server import FakePx4Server
from stt_offboard.link.signing import SigningConfig
from stt_offboard.mission.loader import LoadedMission
from stt_offboard.runtime.app import App, AppOptions

ALIASES = {"link_loss": "link_cut", "pose_stop": "pose_stream_stop",
           "pilot_takeover": "pilot_mode_change"}


def parse_fault_spec(spec: str) -> Fault:
    """``KIND@AT[+DURATION][:k=v,...]`` → a fake PX4 :class:`Fault` (ValueError naming it)."""
    head, _, extra = spec.partition(":")
    kind, at, timing = head.partition("@")
    if not at:
        raise ValueError(f"--fault {spec!r}: expected KIND@SECONDS[+DURATION][:key=value,...]")
    kind = kind.strip().replace("-", "_")
    kind = ALIASES.get(kind, kind)
    at_s, plus, dur = timing.partition("+")
    raw: dict[str, Any] = {"kind": kind}
    try:
        raw["at_s"] = float(at_s)
        if plus:
            raw["duration_s"] = float(dur)
    except ValueError:
        raise ValueError(f"--fault {spec!r}: time {timing!r} is not a number") from None
    for item in filter(None, extra.split(",")):
        k, eq, v = item.partition("=")
        if not eq:
            raise ValueError(f"--fault {spec!r}: {item!r} is not key=value")
        val: Any
        if "/" in v:
            val = [float(x) for x in v.split("/")]
        else:
            try:
                val = float(v)
            except ValueError:
                val = v
        raw[k.strip()] = val
    try:
        return parse_fault("--fault", spec, raw)
    except ScenarioError as exc:
        raise ValueError(str(exc)) from None


@dataclass(frozen=True, slots=True)
class SimOptions:
    seed: int = 0
    faults: tuple[Fault, ...] = ()
    # None: the fake's defaults (PX4 SITL's SIH vehicle: drag 1/s, a hover-thrust error that
    # climbs; docs/fake_px4.md); a number overrides it (0.0 = none)
    drag_per_s: float | None = None
    hover_thrust_error: float | None = None
    response_delay_s: float | None = None  # None: the fake's default (0: no dead time)
    ekf_converge_s: float = 2.0
    traffic_msgs_per_s: float = 0.0
    extra_params: tuple[tuple[str, float], ...] = ()
    status_line: bool | None = None
    log_root: Any = None
    # The fake's signing key; None: the mission's (SITL with that key installed by
    # SETUP_SIGNING). Tests give another key to show that a wrong key never connects.
    fake_signing_key: bytes | None = None


def fake_config(mission: LoadedMission, opts: SimOptions) -> tuple[FakePx4Config, Scenario]:
    """The fake PX4 as this mission's SITL vehicle would be set up."""
    params = dict(mission.mission.expected_params.values)
    params.update(dict(opts.extra_params))
    cfg_kwargs: dict[str, Any] = {"seed": opts.seed, "params": params,
                                  "ekf_converge_s": opts.ekf_converge_s}
    fields = FakePx4Config.__dataclass_fields__
    for name in ("drag_per_s", "hover_thrust_error", "response_delay_s",
                 "traffic_msgs_per_s"):
        value = getattr(opts, name)
        if value is not None and (value or name != "traffic_msgs_per_s"):
            if name not in fields:
                raise ValueError(f"this fake PX4 has no {name} option")
            cfg_kwargs[name] = value
    cfg = FakePx4Config(**cfg_kwargs)
    scenario = Scenario(faults=tuple(opts.faults), obstacles=mission.simulated_for_fake(),
                        params={}, seed=opts.seed,
                        obstacle_rate_hz=mission.mission.obstacles.simulated_rate_hz)
    return cfg, scenario


def fake_links(mission: LoadedMission, opts: SimOptions, unix_time_s: float
               ) -> tuple[SigningConfig | None, ObstacleLinkConfig | None]:
    """The fake's signing (the mission's key, or ``opts.fake_signing_key``; unsigned frames
    refused, as PX4 with MAV_SIGN_CFG = 1) and, when the mission has a separate obstacle link,
    the fake's obstacle publisher: a configured source's ids, that link's key."""
    ap = mission.autopilot_signing
    key = opts.fake_signing_key or (ap.key if ap is not None else None)
    signing = None if key is None else SigningConfig(key, require_signed=True,
                                                     initial_unix_time_s=unix_time_s)
    mo = mission.mission.obstacles.mavlink
    if mo.connection is None:
        return signing, None
    sysid, compid = (mo.sources[0] if mo.sources else
                     (mission.mission.connection.autopilot_sysid, MAV_COMP_ID_OBSTACLE_AVOIDANCE))
    ob = mission.obstacle_signing
    link = ObstacleLinkConfig(sysid=int(sysid), compid=int(compid), signing=None if ob is None
                              else dataclasses.replace(ob, initial_unix_time_s=unix_time_s))
    return signing, link


async def sim_mission(mission: LoadedMission, opts: SimOptions | None = None,
                      on_start: Callable[[App, FakePx4Server], None] | None = None,
                      install_signal_handlers: bool = True) -> tuple[dict[str, Any], Any]:
    """Fly ``mission`` against a fake PX4 on 127.0.0.1; returns (result JSON, the fake)."""
    opts = opts or SimOptions()
    cfg, scenario = fake_config(mission, opts)
    signing, obstacle_link = fake_links(mission, opts, time.time())  # the fake's RTC, once
    server = FakePx4Server(listen="udpin:127.0.0.1:0", peer=None, config=cfg, scenario=scenario,
                           signing=signing, obstacle_link=obstacle_link)
    await server.start()
    try:
        host, port = server.local_address
        obstacle_connect = None
        if server.obstacle_publisher is not None:
            oh, op = server.obstacle_publisher.local_address
            obstacle_connect = f"udpout:{oh}:{op}"
        app = App(mission, AppOptions(connect=f"udpout:{host}:{port}", log_root=opts.log_root,
                                      status_line=opts.status_line,
                                      install_signal_handlers=install_signal_handlers,
                                      obstacle_connect=obstacle_connect))
        if on_start is not None:
            on_start(app, server)
        result = await app.run()
        fake = server.fake
        if fake is not None:
            result["truth"] = _truth(fake)
        return result, fake
    finally:
        with contextlib.suppress(Exception):
            await server.close()


def _truth(fake: Any) -> dict[str, Any]:
    """What the fake knows and the app cannot: the vehicle's true state at the end."""
    pos = [round(float(v), 3) for v in fake.vehicle.position_m]
    return {"position_ned_m": pos, "mode": str(getattr(fake, "mode", "")),
            "armed": bool(getattr(fake, "armed", False))}


def parse_faults(specs: Sequence[str]) -> tuple[Fault, ...]:
    return tuple(parse_fault_spec(s) for s in specs)
