#!/usr/bin/env python3
"""Publish scripted moving obstacles as STT_OBSTACLE (id 59200) on an obstacle link.

    python3 sitl/publish_obstacles.py missions/sitl_crossing.yaml        # obstacles.simulated
    python3 sitl/publish_obstacles.py --scenario missions/fake_px4/crossing_obstacles.yaml

The motion laws are the simulator's (stt_offboard/sim/obstacles.py via the fake PX4's
ObstacleScript), the wire format the project's dialect; so what the app sees from this
publisher in SITL is what it sees from the fake PX4 in ``stt-offboard sim``. Time is seconds
since the publisher started (the fake uses seconds since its boot); ``--t0-s`` shifts it.
Default destination: fly_sitl.py's obstacle mux, udpout:127.0.0.1:14541.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sitl import px4sitl

MAV_COMP_ID_OBSTACLE_AVOIDANCE = 196
MAV_FRAME_LOCAL_NED = 1


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="publish_obstacles.py", description=__doc__.split("\n\n")[0])
    p.add_argument("mission", nargs="?", help="mission YAML: publish its obstacles.simulated")
    p.add_argument("--scenario", help="fake PX4 scenario YAML: publish its obstacles")
    p.add_argument("--to", default=f"udpout:127.0.0.1:{px4sitl.OBSTACLE_PORT}",
                   help="obstacle link (default udpout:127.0.0.1:14541)")
    p.add_argument("--rate-hz", type=float, default=None,
                   help="messages per obstacle per second (default: the file's, else 20)")
    p.add_argument("--duration-s", type=float, default=None, help="stop after (default: never)")
    p.add_argument("--t0-s", type=float, default=0.0, help="script time at start (default 0)")
    p.add_argument("--sysid", type=int, default=1)
    p.add_argument("--compid", type=int, default=MAV_COMP_ID_OBSTACLE_AVOIDANCE)
    return p


def load_script(args: argparse.Namespace) -> tuple[Any, float]:
    """(ObstacleScript in local NED, rate in Hz) from a mission or a scenario (KitError)."""
    from stt_offboard.fake_px4.faults import ScenarioError, load_scenario
    from stt_offboard.fake_px4.obstacles import ObstacleScript
    from stt_offboard.mission.loader import MissionError, load_mission

    if (args.mission is None) == (args.scenario is None):
        raise px4sitl.KitError("give exactly one of MISSION or --scenario FILE")
    if args.mission is not None:
        try:
            m = load_mission(args.mission)
        except MissionError as exc:
            raise px4sitl.KitError(str(exc)) from None
        obstacles, rate = m.simulated_for_fake(), m.mission.obstacles.simulated_rate_hz
        if not obstacles:
            raise px4sitl.KitError(f"{args.mission}: obstacles.simulated: empty, nothing to "
                                   "publish")
    else:
        try:
            sc = load_scenario(args.scenario)
        except ScenarioError as exc:
            raise px4sitl.KitError(str(exc)) from None
        obstacles, rate = sc.obstacles, sc.obstacle_rate_hz or 20.0
        if not obstacles:
            raise px4sitl.KitError(f"{args.scenario}: obstacles: empty, nothing to publish")
    if args.rate_hz is not None:
        if not 0 < args.rate_hz <= 500:
            raise px4sitl.KitError(f"--rate-hz: must be in (0, 500], got {args.rate_hz}")
        rate = args.rate_hz
    if args.duration_s is not None and args.duration_s <= 0:
        raise px4sitl.KitError(f"--duration-s: must be > 0, got {args.duration_s}")
    for name in ("sysid", "compid"):
        v = getattr(args, name)
        if not 1 <= v <= 255:
            raise px4sitl.KitError(f"--{name}: must be 1..255, got {v}")
    return ObstacleScript(obstacles), float(rate)


def obstacle_messages(mav: Any, script: Any, t_s: float, announced: set[int]) -> list[Any]:
    """STT_OBSTACLE for every scripted obstacle at script time ``t_s`` (ADD first, then
    UPDATE), as the fake PX4 publishes them (fake_px4/autopilot.py _emit_obstacles)."""
    from stt_offboard.link.dialect import load_dialect

    d = load_dialect()
    s = script.at(t_s)
    out = []
    for j in range(s.count):
        oid = int(s.ids[j])
        action = (d.STT_OBSTACLE_ACTION_UPDATE if oid in announced
                  else d.STT_OBSTACLE_ACTION_ADD)
        announced.add(oid)
        p, v = s.centres_m[j], s.velocities_mps[j]
        out.append(mav.stt_obstacle_encode(
            int(max(t_s, 0.0) * 1e6), float(p[0]), float(p[1]), float(p[2]), float(v[0]),
            float(v[1]), float(v[2]), float(s.radii_m[j]), float(s.radius_rates_mps[j]),
            float("nan"), oid, MAV_FRAME_LOCAL_NED, action))
    return out


async def publish(script: Any, rate_hz: float, to: str, duration_s: float | None = None,
                  t0_s: float = 0.0, sysid: int = 1,
                  compid: int = MAV_COMP_ID_OBSTACLE_AVOIDANCE) -> int:
    """Send the script at ``rate_hz`` to ``to`` until ``duration_s`` (or cancelled); returns
    the number of messages sent."""
    from stt_offboard.link.codec import MavlinkCodec
    from stt_offboard.link.transport import open_transport

    codec = MavlinkCodec(sysid, compid)
    link = await open_transport(to)
    loop = asyncio.get_running_loop()
    start = loop.time()
    announced: set[int] = set()
    sent = 0
    next_t = start
    try:
        while duration_s is None or loop.time() - start < duration_s:
            t = t0_s + loop.time() - start
            for msg in obstacle_messages(codec.mav, script, t, announced):
                link.send(codec.encode(msg))
                sent += 1
            next_t += 1.0 / rate_hz
            await asyncio.sleep(max(0.0, next_t - loop.time()))
    finally:
        link.close()
    return sent


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        script, rate = load_script(args)
        from stt_offboard.link.transport import AddressError, parse_address

        try:
            if parse_address(args.to).scheme not in ("udpout", "udpin"):
                raise px4sitl.KitError(f"--to: must be a UDP address, got {args.to!r}")
        except AddressError as exc:
            raise px4sitl.KitError(f"--to: {exc}") from None
    except px4sitl.KitError as exc:
        print(f"publish_obstacles.py: {exc}", file=sys.stderr)
        return 2
    print(f"publishing {len(script)} obstacle(s) at {rate:g} Hz to {args.to}", file=sys.stderr)
    try:
        n = asyncio.run(publish(script, rate, args.to, args.duration_s, args.t0_s, args.sysid,
                                args.compid))
    except KeyboardInterrupt:
        return 0
    print(f"sent {n} STT_OBSTACLE", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
