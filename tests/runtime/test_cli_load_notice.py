"""fly/sim say why validation pauses (the first run compiles the tube's kernels), and only
when it does; a bad mission still exits 2 with its located error."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from stt_offboard.mission import loader
from stt_offboard.runtime import cli


def test_slow_validation_prints_the_notice(monkeypatch: pytest.MonkeyPatch,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    released = threading.Event()
    monkeypatch.setattr(cli, "SLOW_LOAD_NOTICE_S", 0.05)

    def slow(path: str) -> str:
        assert released.wait(5.0)  # held until the notice has been printed
        return f"mission {path}"

    monkeypatch.setattr(loader, "load_mission", slow)
    timer = threading.Timer(0.5, released.set)
    timer.start()
    try:
        assert cli._load("x.yaml") == "mission x.yaml"
    finally:
        timer.cancel()
    assert "first run compiles the tube's kernels" in capsys.readouterr().err


def test_fast_validation_prints_nothing(monkeypatch: pytest.MonkeyPatch,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(cli, "SLOW_LOAD_NOTICE_S", 0.2)
    monkeypatch.setattr(loader, "load_mission", lambda path: "ok")
    assert cli._load("x.yaml") == "ok"
    time.sleep(0.4)  # a notice left running would have fired by now
    assert capsys.readouterr().err == ""


def test_bad_mission_exits_2_with_its_error(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nlegs: 3\n")
    with pytest.raises(SystemExit) as exc:
        cli._load(str(bad))
    assert exc.value.code == 2
    assert "bad.yaml" in capsys.readouterr().err
