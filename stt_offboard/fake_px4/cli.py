"""``stt-offboard fake-px4``: run the fake PX4 on UDP until Ctrl-C.

Defaults mirror PX4 SITL's onboard (API) link: the fake binds 127.0.0.1:14580 and sends to
127.0.0.1:14540, where a companion (our link, MAVSDK ``udpin://0.0.0.0:14540``) listens.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
from typing import Any

from stt_offboard.fake_px4.autopilot import FakePx4Config
from stt_offboard.fake_px4.faults import ScenarioError, load_scenario
from stt_offboard.fake_px4.params import ParamError, ParamStore


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "fake-px4", help="run a fake PX4 autopilot on UDP (PX4 SITL's onboard link ports)")
    p.add_argument("--listen", default="udpin:127.0.0.1:14580",
                   help="local UDP address (PX4 SITL: 14580)")
    p.add_argument("--peer", default="udpout:127.0.0.1:14540",
                   help="where to send telemetry (PX4 SITL: 14540); replies follow the last sender")
    p.add_argument("--scenario", help="YAML with faults/obstacles/params (docs/fake_px4.md)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="PX4 parameter override, repeatable (e.g. COM_OBL_RC_ACT=5)")
    p.add_argument("--ekf-converge-s", type=float, default=2.0,
                   help="seconds until the EKF 'converges' (real SITL: ~10-15 s)")
    p.set_defaults(func=run)


def _parse_params(items: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    probe = ParamStore()
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"fake-px4: --param {item!r}: expected NAME=VALUE")
        try:
            out[name] = probe.set(name, float(value))
        except ValueError as exc:  # ParamError is a ValueError; float() too
            raise SystemExit(f"fake-px4: --param {item!r}: {exc}") from None
    return out


def run(args: argparse.Namespace) -> int:
    from stt_offboard.fake_px4.server import FakePx4Server

    try:
        scenario = load_scenario(args.scenario) if args.scenario else None
    except ScenarioError as exc:
        raise SystemExit(f"fake-px4: {exc}") from None
    params = _parse_params(args.param)
    try:
        config = FakePx4Config(seed=args.seed, params=params, ekf_converge_s=args.ekf_converge_s)
        server = FakePx4Server(listen=args.listen, peer=args.peer, config=config,
                               scenario=scenario)
    except (ParamError, ValueError) as exc:
        raise SystemExit(f"fake-px4: {exc}") from None
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.add_signal_handler(sig, stop.set)
        await server.start()
        print(f"fake PX4 on {server.local_address}, sending to {args.peer}; Ctrl-C to stop",
              flush=True)
        try:
            await stop.wait()
        finally:
            await server.close()
            print(f"fake PX4 stopped: {server.stats}", flush=True)

    with contextlib.suppress(KeyboardInterrupt):
        asyncio.run(main())
    return 0
