#!/usr/bin/env python3
"""Fly a mission end to end against PX4 SITL and print the app's JSON result.

    python3 sitl/fly_sitl.py missions/sitl_hover_s.yaml --build-dir .../build/px4_sitl_default
    python3 sitl/fly_sitl.py missions/sitl_crossing.yaml --running          # PX4 already up
    python3 sitl/fly_sitl.py MISSION --publish-obstacles                     # + obstacle link

Starts PX4 headless with sitl/stt.params (unless ``--running``), waits until it is armable,
runs ``stt-offboard fly MISSION --connect udpin:0.0.0.0:14540 --json``, prints its JSON line
and stops everything it started. With ``--publish-obstacles`` the mission's
``obstacles.simulated`` are published as STT_OBSTACLE on an obstacle link and joined to the
autopilot link by a UDP mux (px4sitl.ObstacleMux; the app then connects to the mux). Exit code:
the app's (0 iff success), 2 bad arguments, 3 PX4 not ready.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import shutil
import sys
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sitl import publish_obstacles as pub
from sitl import px4sitl
from sitl.start_px4 import _positive, add_px4_arguments, interruptible, prepare


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fly_sitl.py", description=__doc__.split("\n\n")[0])
    p.add_argument("mission", help="mission YAML")
    add_px4_arguments(p)
    p.add_argument("--running", action="store_true",
                   help="use a PX4 SITL that is already running (do not start or stop one)")
    p.add_argument("--publish-obstacles", action="store_true",
                   help="publish the mission's obstacles.simulated on an obstacle link")
    p.add_argument("--obstacle-port", type=int, default=px4sitl.OBSTACLE_PORT,
                   help="the obstacle link's UDP port on 127.0.0.1 (default 14541)")
    p.add_argument("--log-dir", help="flight-log root for the app")
    p.add_argument("--timeout-s", type=_positive, default=600.0,
                   help="kill the app after this long (default 600)")
    p.add_argument("--app", default=None,
                   help="the stt-offboard executable (default: next to this Python, or PATH)")
    return p


def app_command(args: argparse.Namespace, connect: str) -> list[str]:
    exe = args.app or _default_app()
    cmd = [exe, "fly", args.mission, "--connect", connect, "--json"]
    if args.log_dir:
        cmd += ["--log-dir", args.log_dir]
    return cmd


def _default_app() -> str:
    here = Path(sys.executable).with_name("stt-offboard")
    if here.is_file():
        return str(here)
    found = shutil.which("stt-offboard")
    return found or "stt-offboard"


def check_args(args: argparse.Namespace) -> None:
    """Everything that can be checked before PX4 starts (KitError naming the option)."""
    from stt_offboard.mission.loader import MissionError, load_mission

    try:
        mission = load_mission(args.mission)
    except MissionError as exc:
        raise px4sitl.KitError(str(exc)) from None
    if not 1024 <= args.obstacle_port <= 65535:
        raise px4sitl.KitError(f"--obstacle-port: must be 1024..65535, got {args.obstacle_port}")
    if args.publish_obstacles and not mission.simulated_for_fake():
        raise px4sitl.KitError(f"{args.mission}: --publish-obstacles: the mission has no "
                               "obstacles.simulated")
    if args.running and (args.params is not None or args.param):
        raise px4sitl.KitError("--running: parameters cannot be set at boot of a running PX4 "
                               "(drop --params/--param)")


async def _fly(args: argparse.Namespace) -> tuple[int, str]:
    mux = None
    pub_task = None
    connect = px4sitl.ONBOARD_CONNECT
    if args.publish_obstacles:
        mux = px4sitl.ObstacleMux(obstacle_listen=("127.0.0.1", args.obstacle_port))
        await mux.start()
        connect = f"udpout:127.0.0.1:{mux.addresses()['app'][1]}"
        script, rate = pub.load_script(argparse.Namespace(
            mission=args.mission, scenario=None, rate_hz=None, duration_s=None, sysid=1,
            compid=pub.MAV_COMP_ID_OBSTACLE_AVOIDANCE))
        pub_task = asyncio.create_task(
            pub.publish(script, rate, f"udpout:127.0.0.1:{args.obstacle_port}"))
    proc = await asyncio.create_subprocess_exec(
        *app_command(args, connect), stdout=asyncio.subprocess.PIPE, env=dict(os.environ))
    try:
        out, _ = await asyncio.wait_for(proc.communicate(), args.timeout_s)
    except TimeoutError:
        proc.kill()
        await proc.wait()
        return 1, json.dumps({"success": False, "reason": f"fly_sitl: app timed out after "
                              f"{args.timeout_s:g} s"})
    finally:
        if pub_task is not None:
            pub_task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await pub_task
        if mux is not None:
            mux.close()
    lines = [ln for ln in out.decode(errors="replace").splitlines() if ln.strip()]
    last = lines[-1] if lines else json.dumps({"success": False, "reason": "no output"})
    return int(proc.returncode or 0), last


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    interruptible()
    px4 = None
    try:
        check_args(args)
        if not args.running:
            px4 = prepare(args)
    except px4sitl.KitError as exc:
        print(f"fly_sitl.py: {exc}", file=sys.stderr)
        return 2
    try:
        if px4 is not None:
            px4.start()
        ready = asyncio.run(px4sitl.wait_ready(args.listen, args.ready_timeout_s,
                                               px4.alive if px4 is not None else None))
        if not ready.ready:
            tail = px4.log_tail() if px4 is not None else ""
            print(f"fly_sitl.py: {ready.why}\n{tail}", file=sys.stderr)
            return 3
        print(f"fly_sitl.py: PX4 ready after {ready.wait_s:.1f} s (mode {ready.mode})",
              file=sys.stderr, flush=True)
        code, line = asyncio.run(_fly(args))
        print(line, flush=True)
        return code
    except KeyboardInterrupt:
        return 130
    finally:
        if px4 is not None:
            px4.stop()


if __name__ == "__main__":
    raise SystemExit(main())
