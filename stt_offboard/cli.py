"""Command line: ``stt-offboard fly | sim | demo | check | plot | fake-px4 | lockstep``.

Sub-commands are registered by the modules that implement them, so this file stays a thin
dispatcher.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """All sub-commands, or (``only="check"``) just ``check``: the others' modules pull in
    numba, scipy and asyncio, and ``check`` must answer within a second."""
    parser = argparse.ArgumentParser(prog="stt-offboard", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    from stt_offboard.mission import cli as mission_cli

    if only == "check":
        mission_cli.register(sub)
        return parser
    from stt_offboard.flightlog import plot as plot_cli
    from stt_offboard.runtime import cli as runtime_cli
    from stt_offboard.sim import demo as lockstep

    runtime_cli.register(sub)  # fly, sim, demo
    mission_cli.register(sub)  # check
    plot_cli.register(sub)  # plot
    lockstep.register(sub)  # lockstep (the simulator without MAVLink)
    try:
        from stt_offboard.fake_px4 import cli as fake_cli
    except ImportError:  # pragma: no cover - while the fake is being built
        pass
    else:
        fake_cli.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args_in = sys.argv[1:] if argv is None else list(argv)
    only = "check" if args_in[:1] == ["check"] else None
    if only == "check" and argv is None:  # the process is `stt-offboard check`, nothing else
        from stt_offboard.mission.cli import use_reference_kernels

        use_reference_kernels()
    parser = build_parser(only)
    args = parser.parse_args(argv)
    result: int = args.func(args)
    return result


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
