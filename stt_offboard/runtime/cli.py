"""``stt-offboard fly | sim | demo``: the app's command line (the shell around runtime.app).

Order of work, whatever the command: load and validate the mission (an invalid one exits 2 and
never opens a link), then fly (the app warms the kernels before it opens the link).
``--json`` prints one JSON object as the last stdout line; the exit code is 0 iff ``success``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

DEFAULT_MISSION = Path(__file__).resolve().parents[2] / "missions" / "paper_3d.yaml"


# Validation evaluates the tube at t = 0 with the compiled kernels, which compile on the first
# run (~1 min, then numba's cache): say so when it takes long, instead of a silent pause.
SLOW_LOAD_NOTICE_S = 2.0


def _load(path: str) -> Any:
    import threading

    from stt_offboard.mission.loader import MissionError, load_mission

    notice = threading.Timer(SLOW_LOAD_NOTICE_S, lambda: print(
        "stt-offboard: validating the mission; the first run compiles the tube's kernels "
        "(about a minute, then loaded from numba's cache)...", file=sys.stderr, flush=True))
    notice.daemon = True
    notice.start()
    try:
        return load_mission(path)
    except MissionError as exc:
        print(str(exc), file=sys.stderr)
        raise SystemExit(2) from None
    finally:
        notice.cancel()
        notice.join()


def _finish(result: dict[str, Any], as_json: bool) -> int:
    from stt_offboard.runtime.app import result_line

    if as_json:
        print(result_line(result), flush=True)
    else:
        ok = "SUCCESS" if result["success"] else "FAILED"
        print(f"mission {result['mission']}: {ok} ({result['reason']}); failsafe "
              f"{result['failsafe']}; min clearance {result['min_clearance_m']} m; "
              f"final mode {result['final_mode']}, landed {result['landed']}; "
              f"loop {result['loop_hz']} Hz; log {result['log']}", flush=True)
    return 0 if result["success"] else 1


def run_fly(args: argparse.Namespace) -> int:
    mission = _load(args.mission)  # first: a bad mission exits 2 before the app is imported
    from stt_offboard.runtime.app import AppOptions, fly_mission
    from stt_offboard.runtime.clock import run as run_loop

    opts = AppOptions(connect=args.connect, log_root=Path(args.log_dir) if args.log_dir else None)
    result = run_loop(fly_mission(mission, opts), "realtime")
    return _finish(result, args.json)


def run_sim(args: argparse.Namespace) -> int:
    mission = _load(args.mission)  # first: a bad mission exits 2 before the app is imported
    from stt_offboard.runtime.clock import run as run_loop
    from stt_offboard.runtime.sim import SimOptions, parse_faults, sim_mission

    try:
        faults = parse_faults(args.fault)
    except ValueError as exc:
        print(f"stt-offboard sim: {exc}", file=sys.stderr)
        return 2
    opts = SimOptions(seed=args.seed, faults=faults, drag_per_s=args.drag,
                      hover_thrust_error=args.hover_error,
                      response_delay_s=args.response_delay,
                      log_root=Path(args.log_dir) if args.log_dir else None)
    result, _ = run_loop(sim_mission(mission, opts), args.speed)
    code = _finish(result, args.json)
    if getattr(args, "plot", None):
        _plot(result["log"], args.plot, quiet=args.json)
    return code


def _plot(log_dir: str, out: str, quiet: bool = False) -> None:
    from stt_offboard.flightlog.plot import plot_flight_log
    from stt_offboard.flightlog.reader import read_flight_log

    path = plot_flight_log(read_flight_log(log_dir), out)
    if not quiet:
        print(f"plot: {path}", flush=True)


def run_demo(args: argparse.Namespace) -> int:
    args.mission = args.mission or str(DEFAULT_MISSION)
    args.fault = []
    args.plot = args.out
    return run_sim(args)


def _non_negative(text: str) -> float:
    """argparse type: a finite number ≥ 0 (the fake refuses others; say so before it starts)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"must be finite and >= 0, got {text!r}")
    return value


def _sim_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=0, help="seed of the fake PX4 (noise, loss)")
    p.add_argument("--speed", choices=("realtime", "fast"), default="fast",
                   help="fast: virtual clock that jumps ahead when idle (default)")
    p.add_argument("--drag", type=_non_negative, default=None, metavar="PER_S",
                   help="linear drag of the fake's vehicle, 1/s (default: PX4 SIH's, 1.0)")
    p.add_argument("--hover-error", type=float, default=None, metavar="FRACTION",
                   help="hover-thrust estimate error of the fake, e.g. 0.1 = 10 %% high "
                        "(default: the fake's SIH-like value)")
    p.add_argument("--response-delay", type=_non_negative, default=None, metavar="S",
                   help="dead time from acceleration setpoint to the fake's vehicle, s "
                        "(default 0; PX4 SITL behaves like 0.1-0.2, docs/fake_px4.md)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON line")
    p.add_argument("--log-dir", help="flight-log root (default: the mission's log.dir)")


def register(sub: Any) -> None:
    p = sub.add_parser("fly", help="fly a mission on a real vehicle or PX4 SITL")
    p.add_argument("mission", help="mission YAML (see missions/README.md)")
    p.add_argument("--connect", help="link address, e.g. udpin:0.0.0.0:14540, "
                   "serial:/dev/ttyTHS1:921600 (default: the mission's connection.address)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON line")
    p.add_argument("--log-dir", help="flight-log root (default: the mission's log.dir)")
    p.set_defaults(func=run_fly)

    p = sub.add_parser("sim", help="fly a mission against the fake PX4 on UDP loopback")
    p.add_argument("mission")
    p.add_argument("--fault", action="append", default=[], metavar="KIND@T[+DUR][:k=v]",
                   help="fake PX4 fault, repeatable, e.g. link-loss@6+2")
    p.add_argument("--plot", metavar="PNG", help="also plot the flight log")
    _sim_arguments(p)
    p.set_defaults(func=run_sim)

    p = sub.add_parser("demo", help="sim of the default example mission, then a plot")
    p.add_argument("--mission", default=None, help=f"default {DEFAULT_MISSION.name}")
    p.add_argument("--out", default="out/demo.png", help="PNG to write (default out/demo.png)")
    _sim_arguments(p)
    p.set_defaults(func=run_demo)
