"""``stt-offboard demo``: the main job (filled in by the simulator work)."""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser("demo", help="fly a simulated mission and plot it")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    raise SystemExit("demo: not implemented yet")
