"""The flight-log row of a tick, built positionally (``App._log_row`` → ``tick_values``), is byte
for byte the row the per-tick dict (``FlightLogWriter.tick``) wrote before: 3D and 2D missions,
ticks with and without a control tick, with and without obstacles, NaN and ±inf cells."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from stt_offboard.core.types import ObstacleSet
from stt_offboard.flightlog.writer import TICKS_FILE, FlightLogWriter
from stt_offboard.link.events import EstimatorFlags
from stt_offboard.link.state import TelemetryState
from stt_offboard.mission.loader import load_mission
from stt_offboard.runtime import app as app_mod
from stt_offboard.runtime.controller import ControlTick, MissionController
from stt_offboard.runtime.stats import LoopStats
from stt_offboard.supervisor import State

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def _dict_row(run: Any, now: float, s: TelemetryState, pos: np.ndarray, vel: np.ndarray,
              ct: ControlTick | None, pose_age: float, tick_us: float) -> dict[str, float]:
    """The dict ``App._log_row`` built per tick before it wrote positionally (reference)."""
    nan = math.nan
    row: dict[str, float] = {
        "t_s": now, "state": app_mod.STATE_CODES[run.supervisor.state],
        "leg": -1 if ct is None or ct.kind != "leg" else ct.leg_index,
        "stream": app_mod.STREAM_CODES[run.stream],
        "pos_n_m": pos[0], "pos_e_m": pos[1], "pos_d_m": pos[2],
        "vel_n_mps": vel[0], "vel_e_mps": vel[1], "vel_d_mps": vel[2],
        "period_ms": run.stats.last_period_ms, "pose_age_ms": pose_age * 1e3,
        "link_age_ms": nan if s.heartbeat_t_s is None else (now - s.heartbeat_t_s) * 1e3,
        "tick_us": tick_us,
        "pose_boot_ms": nan if s.pos_ned_m is None else float(s.position_time_boot_ms),
        "yaw_rad": nan if s.yaw_rad is None else s.yaw_rad,
        "estimator_flags": float(int(s.estimator_flags)),
    }
    if ct is not None:
        st = ct.stack
        centre = np.full(3, nan)
        centre[: st.sample.centre_m.shape[0]] = st.sample.centre_m
        row.update({
            "mission_t_s": ct.mission_t_s, "centre_n_m": centre[0], "centre_e_m": centre[1],
            "centre_d_m": centre[2], "radius_m": st.sample.radius_m,
            "clearance_m": ct.clearance_m if math.isfinite(ct.clearance_m) else nan,
            "certificate_ok": float(st.sample.certificate.ok),
            "tube_exit_m": ct.tube_exit_m, "e1": st.funnel.e1, "e2_max": st.funnel.e2_max,
            "accel_n_mps2": ct.accel_ned_mps2[0], "accel_e_mps2": ct.accel_ned_mps2[1],
            "accel_d_mps2": ct.accel_ned_mps2[2], "guard_active": float(st.guard_active),
            "obstacles": float(ct.obstacles.count),
        })
        for i in range(3):
            n, e, d, r = ct.nearest[i]
            row.update({f"obs{i}_n_m": n, f"obs{i}_e_m": e, f"obs{i}_d_m": d,
                        f"obs{i}_r_m": r})
    return row


def _balls(n: int, rng: np.random.Generator) -> ObstacleSet:
    return ObstacleSet(t_s=0.0, ids=np.arange(n, dtype=np.int64),
                       centres_m=rng.uniform(-8.0, 8.0, (n, 3)) + np.array([0.0, 0.0, -2.0]),
                       velocities_mps=rng.uniform(-0.3, 0.3, (n, 3)),
                       radii_m=rng.uniform(0.1, 0.4, n), radius_rates_mps=np.zeros(n))


@pytest.mark.parametrize("mission", ["paper_3d.yaml", "paper_2d.yaml"])
def test_positional_row_is_the_dict_row_byte_for_byte(mission: str, tmp_path: Path) -> None:
    m = load_mission(MISSIONS / mission)
    ctl = MissionController(m)
    leg = m.legs_ned[0].task
    start = np.zeros(3)
    start[: m.dim] = leg.start_m
    if m.dim == 2:
        start[2] = m.legs_ned[0].altitude_ned_m
    ctl.begin("leg", 10.0, start, leg_index=0, leg_t0_s=10.0)
    app = app_mod.App(m)
    run = SimpleNamespace(supervisor=SimpleNamespace(state=State.PREFLIGHT), stream="none",
                          stats=LoopStats())
    new = FlightLogWriter(tmp_path / "new", app_mod.TICK_COLUMNS, "")
    old = FlightLogWriter(tmp_path / "old", app_mod.TICK_COLUMNS, "")
    rng = np.random.default_rng(3)
    ticks = 0
    for k, n_obs in enumerate([0, 0, 1, 2, 5, 40, 0, 3]):
        now = 10.0 + 0.02 * k
        pos = start + rng.normal(0.0, 0.05, 3)
        s = TelemetryState(heartbeat_t_s=None if k == 0 else now - 0.3,
                           pos_ned_m=None if k in (0, 3) else tuple(pos.tolist()),
                           position_time_boot_ms=123_456 + 20 * k,
                           yaw_rad=None if k == 2 else 0.25 * k - 1.0,
                           estimator_flags=EstimatorFlags(0x3F if k else 0))
        vel = rng.normal(0.0, 0.2, 3)
        ct = None
        if k % 4:
            run.stream, run.supervisor.state = "leg", State.LEG
            ct = ctl.step(now, pos, vel, _balls(n_obs, rng))
            ticks += 1
        else:
            run.stream, run.supervisor.state = "none", State.PREFLIGHT
        pose_age = math.inf if k == 0 else 0.004 * k
        tick_us = 123.456789 * (k + 1)
        run.logw = new
        app._log_row(run, now, s, pos, vel, ct, pose_age, tick_us)  # type: ignore[arg-type]
        old.tick(_dict_row(run, now, s, pos, vel, ct, pose_age, tick_us))
        run.stats.tick(now, tick_us, pose_age, ct is not None)
    new.close()
    old.close()
    got = (tmp_path / "new" / TICKS_FILE).read_bytes()
    assert ticks >= 4 and got.count(b"\n") == 9
    assert got == (tmp_path / "old" / TICKS_FILE).read_bytes()
    boot = [line.split(b",")[app_mod.TICK_COLUMNS.index("pose_boot_ms")]
            for line in got.splitlines()[1:]]
    assert boot[0] == b"" and boot[3] == b"" and boot[1] == b"123476.000000"
    rows = [line.split(b",") for line in got.splitlines()[1:]]
    yaw = [r[app_mod.TICK_COLUMNS.index("yaw_rad")] for r in rows]
    flags = [r[app_mod.TICK_COLUMNS.index("estimator_flags")] for r in rows]
    assert yaw[2] == b"" and yaw[1] == b"-0.750000" and flags[:2] == [b"0.000000", b"63.000000"]


def test_tick_values_checks_its_length(tmp_path: Path) -> None:
    w = FlightLogWriter(tmp_path / "w", ("t_s", "a_m"), "")
    w.tick_values((1.0, math.nan))
    with pytest.raises(ValueError, match="1 values for 2 columns"):
        w.tick_values((1.0,))
    with pytest.raises(ValueError, match="non-numeric"):
        w.tick_values((1.0, "x"))  # type: ignore[arg-type]
    w.close()
    assert (tmp_path / "w" / TICKS_FILE).read_text() == "t_s,a_m\n1.000000,\n"
