"""Command line: ``stt-offboard fly | sim | demo | check | plot | fake-px4 | lockstep``.

Sub-commands are registered by the modules that implement them, so this file stays a thin
dispatcher.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

# Each sub-command and the module that registers it (``register(sub)``). A run of one
# sub-command imports only its module: ``fly`` must not pay for the fake PX4, the flight-log
# reader, the plotting or the simulator (start-up to ready-to-arm ≤ 3 s, RSS, issue 17), and
# ``check`` must answer within a second.
_COMMAND_MODULES: dict[str, str] = {
    "fly": "stt_offboard.runtime.cli",
    "sim": "stt_offboard.runtime.cli",
    "demo": "stt_offboard.runtime.cli",
    "check": "stt_offboard.mission.cli",
    "plot": "stt_offboard.flightlog.plot",
    "lockstep": "stt_offboard.sim.demo",
    "fake-px4": "stt_offboard.fake_px4.cli",
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """All sub-commands, or (``only``, a sub-command's name) just those of the module that
    implements it (``fly``/``sim``/``demo`` share one), so a run imports nothing else."""
    parser = argparse.ArgumentParser(prog="stt-offboard", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    if only is not None:
        importlib.import_module(_COMMAND_MODULES[only]).register(sub)
        return parser
    for module in dict.fromkeys(_COMMAND_MODULES.values()):  # once each, in --help order
        try:
            mod = importlib.import_module(module)
        except ImportError:  # pragma: no cover - while the fake is being built
            if module != _COMMAND_MODULES["fake-px4"]:
                raise
            continue
        mod.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args_in = sys.argv[1:] if argv is None else list(argv)
    only = args_in[0] if args_in[:1] and args_in[0] in _COMMAND_MODULES else None
    if only == "check" and argv is None:  # the process is `stt-offboard check`, nothing else
        from stt_offboard.mission.cli import use_reference_kernels

        use_reference_kernels()
    parser = build_parser(only)
    args = parser.parse_args(argv)
    result: int = args.func(args)
    return result


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
