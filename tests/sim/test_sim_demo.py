"""`stt-offboard lockstep` (the lock-step simulator's case study): exit codes, summary, PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stt_offboard.cli import main
from stt_offboard.sim import demo
from stt_offboard.sim.plot import plot_result
from stt_offboard.sim.runner import simulate
from stt_offboard.sim.scenarios import paper_case_2d, paper_case_3d
from stt_offboard.sim.stt_method import stt_for

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_demo_3d_succeeds_prints_a_summary_and_writes_the_plot(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sub" / "demo.png"
    assert main(["lockstep", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "mission paper_3d: SUCCESS" in text and "max e1" in text and "max |σ̇|" in text
    assert out.read_bytes()[:8] == PNG_MAGIC


def test_demo_2d_without_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["lockstep", "--case", "2d", "--no-plot", "--seed", "3",
                 "--out", str(tmp_path / "x.png")]) == 0
    assert "paper_2d" in capsys.readouterr().out
    assert not (tmp_path / "x.png").exists()


def test_demo_exit_code_is_1_when_the_mission_fails(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    class Blind:
        name = "blind"

        def reset(self, task, position_m, velocity_mps):  # type: ignore[no-untyped-def]
            self.goal = np.asarray(task.target_m)

        def step(self, t_s, position_m, velocity_mps, obstacles):  # type: ignore[no-untyped-def]
            return 1.0 * (self.goal - position_m) - 2.0 * velocity_mps

    def fly(case, seed, vehicle=None):  # type: ignore[no-untyped-def]
        sc = paper_case_3d()
        return sc, simulate(sc, Blind())

    monkeypatch.setattr(demo, "fly_in_simulator", fly)
    assert main(["lockstep", "--no-plot"]) == 1
    assert "FAILED (collision)" in capsys.readouterr().out


def test_plot_2d_writes_a_png(tmp_path: Path) -> None:
    sc = paper_case_2d()
    r = simulate(sc, stt_for(sc))
    path = plot_result(sc, r, tmp_path / "p2.png", title="2D")
    assert path.read_bytes()[:8] == PNG_MAGIC and path.stat().st_size > 20_000
