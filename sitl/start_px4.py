#!/usr/bin/env python3
"""Start an existing PX4 SITL build headless with the app's parameters; wait until armable.

    python3 sitl/start_px4.py --build-dir PX4-Autopilot/build/px4_sitl_default
    PX4_BUILD_DIR=... python3 sitl/start_px4.py --param COM_OBL_RC_ACT=4

Prints ``ready: connect with --connect udpin:0.0.0.0:14540`` once PX4 would arm (HEARTBEAT,
SYS_STATUS prearm check, ESTIMATOR_STATUS), then keeps PX4 running until Ctrl-C (PX4 is
stopped cleanly, SIGINT to its own process group). Exit 3 if it is not ready in time.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import signal
import subprocess
import sys
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sitl import px4sitl


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="start_px4.py", description=__doc__.split("\n\n")[0])
    add_px4_arguments(p)
    p.add_argument("--json", action="store_true", help="print readiness as one JSON line")
    return p


def add_px4_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--build-dir", help="PX4 SITL build dir with bin/px4 and etc/ "
                   "(default: $PX4_BUILD_DIR)")
    p.add_argument("--model", default="sihsim_quadx", choices=px4sitl.MODELS,
                   help="PX4_SIM_MODEL (default sihsim_quadx: SIH, no Gazebo)")
    p.add_argument("--params", default=None, metavar="FILE",
                   help=f"parameter file (default {px4sitl.DEFAULT_PARAMS.name}; '' for none)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="extra PX4 parameter at boot, repeatable")
    p.add_argument("--rootfs", help="PX4 working dir (default: a fresh temp dir)")
    p.add_argument("--ready-timeout-s", type=_positive, default=90.0,
                   help="give up if PX4 is not armable after this long (default 90)")
    p.add_argument("--listen", default=px4sitl.ONBOARD_LISTEN,
                   help="where to watch the onboard link (default udpin:0.0.0.0:14540)")


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return v


def prepare(args: argparse.Namespace) -> px4sitl.Px4Process:
    """Validate the arguments into a (not yet started) :class:`Px4Process` (KitError if bad)."""
    build = px4sitl.resolve_build_dir(args.build_dir)
    params = px4sitl.collect_params(args.params, args.param)
    px4sitl.px4_env(params, args.model, base={})  # validates the model
    return px4sitl.Px4Process(build, params, args.model,
                              Path(args.rootfs) if args.rootfs else None)


def start_and_wait(args: argparse.Namespace) -> tuple[px4sitl.Px4Process, px4sitl.Readiness]:
    px4 = prepare(args)
    px4.start()
    ready = asyncio.run(px4sitl.wait_ready(args.listen, args.ready_timeout_s, px4.alive))
    return px4, ready


def interruptible() -> None:
    """Ctrl-C and SIGTERM raise KeyboardInterrupt, also when started in the background
    (a non-interactive shell starts background jobs with SIGINT ignored)."""
    def _raise(*_: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, _raise)
    signal.signal(signal.SIGTERM, _raise)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    interruptible()
    try:
        px4, ready = start_and_wait(args)
    except px4sitl.KitError as exc:
        print(f"start_px4.py: {exc}", file=sys.stderr)
        return 2
    try:
        if args.json:
            print(json.dumps({**ready.__dict__, "connect": px4sitl.ONBOARD_CONNECT,
                              "rootfs": str(px4.rootfs), "log": str(px4.log_path)}), flush=True)
        if not ready.ready:
            print(f"start_px4.py: {ready.why}; PX4 log {px4.log_path}:\n{px4.log_tail()}",
                  file=sys.stderr)
            return 3
        print(f"ready after {ready.wait_s:.1f} s (mode {ready.mode}): connect with "
              f"--connect {px4sitl.ONBOARD_CONNECT}; PX4 log {px4.log_path}; Ctrl-C stops PX4",
              flush=True)
        try:
            while px4.alive():
                assert px4.proc is not None
                try:
                    px4.proc.wait(1.0)
                except subprocess.TimeoutExpired:
                    continue
            print(f"start_px4.py: PX4 exited ({px4.proc.returncode if px4.proc else '?'})",
                  file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            return 0
    finally:
        code = px4.stop()
        print(f"PX4 stopped (exit {code})", file=sys.stderr)


if __name__ == "__main__":
    raise SystemExit(main())
