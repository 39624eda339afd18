"""``stt-offboard check MISSION``: validate a mission file; never connects to anything.

Exit 0 with a one-line summary (plus any notes, e.g. transits that will be flown) on stdout
when the mission is valid; exit 2 with every problem, located FILE:LINE: key.path, on stderr
when it is not.

Start-up cost: this module imports nothing heavy at import time (the loader is imported when a
file is checked), and the ``stt-offboard check`` process runs the paper's assumption checks on
the core's kernels as plain Python (:func:`use_reference_kernels`), not compiled by numba:
importing numba and loading the kernels from their cache takes 1-2 s, a check evaluates the
tube once. It is the same source either way (tests/core/test_tube_python.py flies it both
ways); the runtime's per-tick certificate (compiled, in flight) remains the real gate.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any, TextIO

EXIT_OK = 0
EXIT_INVALID = 2


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "check", help="validate a mission file (schema, frames, the paper's assumptions)")
    p.add_argument("mission", metavar="MISSION", help="mission YAML file")
    p.add_argument("-q", "--quiet", action="store_true", help="summary line only, no notes")
    p.set_defaults(func=run)


def use_reference_kernels() -> None:
    """Make this process's core run its kernels as plain Python (``STT_OFFBOARD_NO_NUMBA``),
    if the core is not imported yet. Only for a process that does nothing but check: the
    switch is read once, when ``stt_offboard.core._jit`` is first imported."""
    if "stt_offboard.core._jit" not in sys.modules:
        os.environ.setdefault("STT_OFFBOARD_NO_NUMBA", "1")


def check(path: str, *, quiet: bool = False, out: TextIO | None = None,
          err: TextIO | None = None) -> int:
    """Validate ``path``; print the summary to ``out`` or the problems to ``err``."""
    from stt_offboard.mission.loader import MissionError, load_mission

    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    try:
        loaded = load_mission(path)
    except MissionError as exc:
        print(exc, file=err)
        return EXIT_INVALID
    print(loaded.summary(), file=out)
    if not quiet:
        for note in loaded.notes:
            print(f"  note: {note}", file=out)
    return EXIT_OK


def run(args: argparse.Namespace) -> int:
    return check(args.mission, quiet=bool(getattr(args, "quiet", False)))
