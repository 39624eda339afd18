"""How a run ends when it is stopped: SIGINT / SIGTERM mid-leg (hold, confirmed, a failed
result naming the signal, a complete log), and the app killed mid-leg, in-process (its task
cancelled) and as a real process (SIGKILL): nothing resends our last setpoint, so PX4's
offboard-loss failsafe (COM_OF_LOSS_T → COM_OBL_RC_ACT = 5, Hold) takes over within its
bound. And one short mission flown on the realtime clock.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from stt_offboard.fake_px4.autopilot import FakePx4Config
from stt_offboard.fake_px4.server import running_fake_px4
from stt_offboard.flightlog.reader import read_flight_log
from stt_offboard.flightlog.writer import FlightLogWriter
from stt_offboard.runtime.app import App, AppOptions
from stt_offboard.runtime.clock import run
from stt_offboard.runtime.sim import SimOptions, sim_mission

ROOT = Path(__file__).resolve().parents[2]
SHORT = Path(__file__).resolve().parent / "data" / "short.yaml"
OFFBOARD_LOSS_PARAMS = {"COM_OBL_RC_ACT": 5.0, "COM_OF_LOSS_T": 1.0}
TICK_S = 0.02  # one app tick: the slack for where in its period the last setpoint fell
INTO_LEG_S = 1.0


@pytest.mark.parametrize("name", ["SIGINT", "SIGTERM"])
def test_signal_mid_leg_holds_and_reports(e2e: Any, name: str) -> None:
    """request_stop is what the SIGINT/SIGTERM handler calls. In flight: failsafe 'signal',
    hold commanded, confirmed by HEARTBEAT, then the run ends (exit code 1: not a success)."""
    box: dict[str, float] = {}

    def hook(app: App, t_s: float, kind: str, fields: dict[str, Any]) -> None:
        if kind == "leg_start":
            box["t"] = t_s + INTO_LEG_S
            asyncio.get_running_loop().call_at(box["t"], app.request_stop, name)

    f = e2e.fly(e2e.SHORT, on_event=hook)
    r = f.result
    assert not r["success"] and r["failsafe"] == "signal"
    assert r["reason"] == f"signal {name}: hold confirmed"  # names the signal
    (sig,) = f.events("signal")
    assert sig["name"] == name and sig["t_s"] == pytest.approx(box["t"])
    cmds = f.commands(after_s=box["t"])
    assert [n for _, n in cmds] == ["hold"]
    assert cmds[0][0] - box["t"] <= TICK_S + 1e-9  # the next tick
    notes = [e["text"] for e in f.events("notify")]
    assert any(f"{name} received" in n for n in notes) and "hold confirmed (AUTO.LOITER)" in notes
    assert f.tap.setpoints_after(cmds[0][0]) == []
    assert r["final_mode"] == "AUTO.LOITER" and r["truth"]["mode"] == "AUTO.LOITER"
    assert not r["landed"] and r["truth"]["position_ned_m"][2] < -0.5
    assert f.log.summary is not None and f.log.summary["reason"] == r["reason"]
    assert f.events("state")[-1]["state"] == "DONE"
    print(f"\n{name}: hold commanded {(cmds[0][0] - box['t']) * 1e3:.0f} ms after the signal")


def offboard_loss_bound_s(fake: Any) -> float:
    """PX4's (the fake's) offboard-loss reaction after the last accepted setpoint:
    COM_OF_LOSS_T + failsafe_delay_s + one commander period, + one 20 ms app tick."""
    return (fake.params.get("COM_OF_LOSS_T") + fake.cfg.failsafe_delay_s
            + fake.cfg.commander_period_s + TICK_S)


def assert_px4_failsafe_took_over(tap: Any, fake: Any, t_kill_s: float) -> float:
    """After the kill no setpoint reached the fake, and it left OFFBOARD for AUTO.LOITER
    within the bound after its last received setpoint (``fake._last_setpoint_s``, set on
    receipt); returns the measured delay."""
    last_sp = fake._last_setpoint_s
    assert last_sp is not None and last_sp <= t_kill_s + TICK_S
    assert tap.setpoints_after(t_kill_s + TICK_S) == []
    offboard = [t for t, m in tap.modes if m == "OFFBOARD"]
    assert offboard and offboard[-1] < last_sp
    t_hold = tap.first_mode_after(last_sp, "AUTO.LOITER")
    assert t_hold is not None, tap.modes
    delay = t_hold - last_sp
    assert fake.params.get("COM_OF_LOSS_T") <= delay <= offboard_loss_bound_s(fake), delay
    assert [m for t, m in tap.modes if t > t_hold] == []  # and it stays in Hold
    return delay


@pytest.mark.slow
def test_cancelled_app_task_leaves_px4_its_offboard_loss_failsafe(
        tmp_path: Path, e2e: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """The app's task is cancelled mid-leg (as good as killed: its TaskGroup and the control
    loop stop; its finally closes the log and the socket). Nothing sends setpoints after it,
    and the fake falls back to Hold within the bound."""
    mission = e2e.mission(SHORT)
    out: dict[str, Any] = {}

    async def main() -> None:
        cfg = FakePx4Config(params=dict(OFFBOARD_LOSS_PARAMS))
        async with running_fake_px4(cfg) as server:
            assert server.fake is not None
            tap = e2e.FakeTap(server.fake)
            host, port = server.local_address
            loop = asyncio.get_running_loop()
            app = App(mission, AppOptions(connect=f"udpout:{host}:{port}",
                                          log_root=tmp_path, status_line=False,
                                          install_signal_handlers=False))
            leg: asyncio.Future[float] = loop.create_future()
            original = FlightLogWriter.event

            def event(self: FlightLogWriter, t_s: float, kind: str, **kw: Any) -> None:
                original(self, t_s, kind, **kw)
                if kind == "leg_start" and not leg.done():
                    leg.set_result(t_s)

            monkeypatch.setattr(FlightLogWriter, "event", event)
            task = loop.create_task(app.run())
            t_leg = await asyncio.wait_for(leg, 60.0)
            await asyncio.sleep(max(0.0, t_leg + INTO_LEG_S - loop.time()))
            out["t_kill"] = loop.time()
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            await asyncio.sleep(2.5)  # the loop (and the fake) go on
            out.update(tap=tap, fake=server.fake, app=app)

    run(main(), "fast")
    delay = assert_px4_failsafe_took_over(out["tap"], out["fake"], out["t_kill"])
    print(f"\nin-process kill: PX4 Hold {delay * 1e3:.0f} ms after the last setpoint "
          f"(bound {offboard_loss_bound_s(out['fake']) * 1e3:.0f} ms)")
    log = read_flight_log(out["app"].log_dir)
    assert log.summary is not None and log.summary["reason"] == "not finished"
    assert log.events_of("leg_start")


def _stderr_reader(proc: asyncio.subprocess.Process, lines: list[str],
                   leg: asyncio.Future[float]) -> Any:
    async def read() -> None:
        assert proc.stderr is not None
        loop = asyncio.get_running_loop()
        while raw := await proc.stderr.readline():
            line = raw.decode(errors="replace").rstrip()
            lines.append(line)
            if "-> LEG" in line and not leg.done():
                leg.set_result(loop.time())
    return read()


@pytest.mark.slow
def test_sigkilled_fly_process_leaves_px4_its_offboard_loss_failsafe(tmp_path: Path,
                                                                     e2e: Any) -> None:
    """A real ``stt-offboard fly`` process against the fake on the realtime loop, SIGKILLed
    once its stderr shows the leg started: the fake falls back to Hold within the bound
    (measured on the fake's own clock, so a late 250 Hz step does not blur it)."""
    out: dict[str, Any] = {}

    async def main() -> None:
        cfg = FakePx4Config(params=dict(OFFBOARD_LOSS_PARAMS))
        async with running_fake_px4(cfg) as server:
            assert server.fake is not None
            tap = e2e.FakeTap(server.fake)
            host, port = server.local_address
            loop = asyncio.get_running_loop()
            proc = await asyncio.create_subprocess_exec(
                sys.executable, "-m", "stt_offboard", "fly", str(SHORT),
                "--connect", f"udpout:{host}:{port}", "--log-dir", str(tmp_path / "logs"),
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=tmp_path,
                env={**os.environ, "PYTHONUNBUFFERED": "1"})
            lines: list[str] = []
            leg: asyncio.Future[float] = loop.create_future()
            reader = loop.create_task(_stderr_reader(proc, lines, leg))
            try:
                await asyncio.wait_for(asyncio.shield(leg), 60.0)
            except TimeoutError:
                proc.kill()
                raise AssertionError("no leg start within 60 s:\n" + "\n".join(lines)) from None
            await asyncio.sleep(INTO_LEG_S)
            out["t_kill"] = loop.time()
            os.kill(proc.pid, signal.SIGKILL)
            assert await asyncio.wait_for(proc.wait(), 10.0) == -signal.SIGKILL
            await asyncio.sleep(2.5)
            reader.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await reader
            out.update(tap=tap, fake=server.fake, lines=lines)

    run(main(), "realtime")
    delay = assert_px4_failsafe_took_over(out["tap"], out["fake"], out["t_kill"])
    print(f"\nSIGKILL: PX4 Hold {delay * 1e3:.0f} ms after the last setpoint "
          f"(bound {offboard_loss_bound_s(out['fake']) * 1e3:.0f} ms)")
    (log_dir,) = (tmp_path / "logs").iterdir()
    log = read_flight_log(log_dir)  # a killed run's log reads back: no summary, ticks up to it
    assert log.summary is None and log.events_of("leg_start") and len(log) > 100


@pytest.mark.slow
def test_short_mission_on_the_realtime_clock(tmp_path: Path, e2e: Any) -> None:
    """The same app and fake on the ordinary event loop (wall clock): it succeeds too."""
    mission = e2e.mission(SHORT)
    t0 = time.monotonic()
    result, _ = run(sim_mission(mission, SimOptions(status_line=False, log_root=tmp_path),
                                   install_signal_handlers=False), "realtime")
    wall = time.monotonic() - t0
    assert result["success"], result["reason"]
    assert result["reached"] and result["failsafe"] is None and result["landed"]
    assert result["final_mode"] == "AUTO.LAND" and result["collisions"] == 0
    assert result["loop_hz"] == pytest.approx(50.0, abs=1.0)
    log = read_flight_log(result["log"])
    assert log.events_of("start")[0]["speed"] == "realtime"
    run_s = log.events_of("finish")[0]["t_s"] - log.events_of("start")[0]["t_s"]
    assert wall >= run_s  # it really took wall time
    print(f"\nrealtime short mission: {run_s:.1f} s flown in {wall:.1f} s wall, "
          f"jitter p99 {result['jitter_p99_ms']} ms, overruns {result['overruns']}")
