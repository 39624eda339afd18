"""The flight-log plot: a synthetic log gives a real PNG; missing columns do not break it."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from stt_offboard.flightlog import FlightLogWriter, read_flight_log
from stt_offboard.flightlog.plot import plot_flight_log, register

COLS = ["t_s", "mission_t_s", "state", "pos_n_m", "pos_e_m", "pos_d_m", "vel_n_mps",
        "vel_e_mps", "vel_d_mps", "centre_n_m", "centre_e_m", "centre_d_m", "radius_m",
        "clearance_m", "certificate_ok", "e1", "e2_max", "accel_n_mps2", "accel_e_mps2",
        "accel_d_mps2", "period_ms", "pose_age_ms", "tick_us"]
COLS += [f"obs{k}_{a}" for k in range(3) for a in ("n_m", "e_m", "d_m", "r_m")]


def synthetic_log(path, *, three_d: bool = True, obstacles: bool = True):
    rng = np.random.default_rng(3)
    with FlightLogWriter(path, COLS, "name: synthetic\n") as w:
        for i in range(600):  # 12 s at 50 Hz
            t = 0.02 * i
            s = t / 12.0
            row = {"t_s": 5000.0 + t, "mission_t_s": t, "state": 1 + (t > 2) + (t > 10),
                   "pos_n_m": 6 * s + 0.1 * math.sin(3 * t), "pos_e_m": 1.5 * math.sin(math.pi * s),
                   "pos_d_m": -2.0 - (1.0 * s if three_d else 0.0),
                   "centre_n_m": 6 * s, "centre_e_m": 1.5 * math.sin(math.pi * s),
                   "centre_d_m": -2.0 - 1.0 * s if three_d else math.nan,
                   "radius_m": 0.8 - 0.3 * math.sin(math.pi * s), "clearance_m": 1.0 - s,
                   "certificate_ok": 1.0, "e1": 0.3 + 0.2 * math.sin(t), "e2_max": 0.1,
                   "accel_n_mps2": math.cos(t), "accel_e_mps2": math.sin(t),
                   "accel_d_mps2": 0.1 * rng.standard_normal(),
                   "period_ms": 20.0 + rng.standard_normal() * 0.3, "pose_age_ms": 15.0,
                   "tick_us": 300.0}
            if obstacles:
                for k in range(3):
                    row |= {f"obs{k}_n_m": 3.0 + k, f"obs{k}_e_m": 2.0 - 0.3 * t + k,
                            f"obs{k}_d_m": -2.5, f"obs{k}_r_m": 0.4}
            w.tick(row)
            if i in (100, 500):
                w.event(5000.0 + t, "supervisor_transition", to="TRACK" if i == 100 else "LAND")
            if i == 300:
                w.event(5000.0 + t, "ack", command=176, result=0)
        w.summary({"reached": True, "min_clearance_m": 0.2})
    return read_flight_log(path)


def test_plot_of_a_synthetic_3d_log(tmp_path) -> None:
    log = synthetic_log(tmp_path / "log")
    out = plot_flight_log(log, tmp_path / "out" / "plot.png")
    assert out.exists() and out.stat().st_size > 10_000
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_of_a_2d_log_without_obstacles_or_some_columns(tmp_path) -> None:
    log = synthetic_log(tmp_path / "log", three_d=False, obstacles=False)
    for c in ("e1", "e2_max", "period_ms"):
        del log.ticks[c]  # as an older log without these columns
    out = plot_flight_log(log, tmp_path / "plot.png")
    assert out.stat().st_size > 10_000


def test_plot_command(tmp_path, capsys) -> None:
    synthetic_log(tmp_path / "log")
    parser = argparse.ArgumentParser()
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["plot", str(tmp_path / "log")])
    assert args.func(args) == 0
    assert (tmp_path / "log" / "plot.png").stat().st_size > 10_000
    args = parser.parse_args(["plot", str(tmp_path), "-o", str(tmp_path / "x.png")])
    assert args.func(args) == 2
    assert "not a flight log" in capsys.readouterr().out


@pytest.mark.parametrize("n_rows", [0, 1])
def test_plot_of_an_almost_empty_log(tmp_path, n_rows: int) -> None:
    with FlightLogWriter(tmp_path / "log", COLS, "") as w:
        for i in range(n_rows):
            w.tick({"t_s": float(i), "pos_n_m": 0.0, "pos_e_m": 0.0})
    out = plot_flight_log(read_flight_log(tmp_path / "log"), tmp_path / "p.png")
    assert out.exists()
