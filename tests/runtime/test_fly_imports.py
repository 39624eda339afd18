"""``stt-offboard fly`` imports what it flies with and nothing else (start-up and RSS, issue 17):
not the fake PX4, the flight-log reader, the plotting or the simulator's demo; and it loads
and validates the mission before it imports the app, so a bad mission exits 2 fast."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from stt_offboard.cli import build_parser

SHORT = Path(__file__).resolve().parent / "data" / "short.yaml"

_CHILD = r"""
import json, sys
from stt_offboard.cli import main
try:
    main(["fly", sys.argv[1]])
except SystemExit as exc:
    code = exc.code
app_before = "stt_offboard.runtime.app" in sys.modules
from stt_offboard.cli import build_parser
build_parser("fly").parse_args(["fly", sys.argv[2]])
import stt_offboard.runtime.app, stt_offboard.runtime.clock  # what run_fly imports next
unwanted = ("stt_offboard.fake_px4", "stt_offboard.flightlog.reader", "stt_offboard.flightlog.plot",
            "stt_offboard.sim.demo", "stt_offboard.sim.runner", "matplotlib", "pandas")
print(json.dumps({"code": code, "app_before": app_before,
                  "unwanted": sorted(m for m in sys.modules if m.startswith(unwanted))}))
"""


def test_fly_validates_before_importing_the_app_and_imports_no_tooling(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(SHORT.read_text().replace("t_c_s: 6.0", "t_c_s: 6.0\n    stay_sec: 1"))
    proc = subprocess.run([sys.executable, "-c", _CHILD, str(bad), str(SHORT)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.splitlines()[-1])
    assert out["code"] == 2 and "stay_sec" in proc.stderr
    assert out["app_before"] is False
    assert out["unwanted"] == []


def test_the_full_parser_still_has_every_sub_command() -> None:
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert set(sub.choices) == {"fly", "sim", "demo", "check", "plot", "lockstep", "fake-px4"}
    only = next(a for a in build_parser("plot")._actions if a.dest == "command")
    assert set(only.choices) == {"plot"}
