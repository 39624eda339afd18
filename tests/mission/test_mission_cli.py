"""``stt-offboard check MISSION``: exit codes and output (never connects to anything)."""

from __future__ import annotations

import argparse
import io
import subprocess
import sys
from pathlib import Path

from stt_offboard.mission import cli

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="stt-offboard")
    cli.register(p.add_subparsers(dest="command", required=True))
    return p


def test_check_valid_mission_exit_0_one_line() -> None:
    out, err = io.StringIO(), io.StringIO()
    rc = cli.check(str(MISSIONS / "first_flight.yaml"), out=out, err=err)
    assert rc == cli.EXIT_OK == 0 and err.getvalue() == ""
    lines = out.getvalue().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{MISSIONS / 'first_flight.yaml'}: OK:")
    assert "profile 'first_flight'" in lines[0]


def test_check_notes_transits_unless_quiet() -> None:
    out = io.StringIO()
    assert cli.check(str(MISSIONS / "paper_3d.yaml"), out=out) == 0
    assert "note: legs[0]" in out.getvalue() and "transit" in out.getvalue()
    out = io.StringIO()
    assert cli.check(str(MISSIONS / "paper_3d.yaml"), quiet=True, out=out) == 0
    assert len(out.getvalue().splitlines()) == 1


def test_check_invalid_mission_exit_2_located_on_stderr(tmp_path: Path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("name: t\nlegs:\n  - start: {centre_m: [1, 1, 1], radius_m: 1}\n"
                 "    target: {centre_m: [8, 8, 8], radius_m: 0}\n    t_c_s: 16\n")
    out, err = io.StringIO(), io.StringIO()
    args = _parser().parse_args(["check", str(p)])
    assert args.func is cli.run
    rc = cli.check(args.mission, out=out, err=err)
    assert rc == cli.EXIT_INVALID == 2 and out.getvalue() == ""
    assert f"{p}:4: legs[0].target.radius_m: input should be greater than 0" in err.getvalue()


def test_check_via_subprocess(tmp_path: Path) -> None:
    code = ("import sys, argparse\nfrom stt_offboard.mission import cli\n"
            "p = argparse.ArgumentParser(); cli.register(p.add_subparsers())\n"
            "a = p.parse_args(sys.argv[1:]); sys.exit(a.func(a))\n")
    ok = subprocess.run([sys.executable, "-c", code, "check", str(MISSIONS / "multi_leg.yaml")],
                        capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert "OK: mission 'multi_leg'" in ok.stdout
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: t\nlegs: nope\n")
    res = subprocess.run([sys.executable, "-c", code, "check", str(bad)],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and res.stdout == ""
    assert f"{bad}:2: legs: input should be a valid list" in res.stderr
