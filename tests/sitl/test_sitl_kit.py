"""The SITL kit without PX4: argument handling, the parameter file, the obstacle publisher
(against a session on 127.0.0.1 and through the obstacle mux), and the SITL run itself only
when a build is given (PX4_BUILD_DIR)."""

from __future__ import annotations

import asyncio
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from sitl import fly_sitl, publish_obstacles, px4sitl, start_px4
from stt_offboard.link.events import ObstacleReport
from stt_offboard.link.protocol import MavlinkSession
from stt_offboard.link.transport import open_transport
from stt_offboard.runtime.clock import run

ROOT = Path(__file__).resolve().parents[2]
MISSION = ROOT / "missions" / "sitl_crossing.yaml"


# ----------------------------------------------------------------------------- parameters
def test_stt_params_file_holds_what_the_app_expects() -> None:
    p = px4sitl.load_param_file(px4sitl.DEFAULT_PARAMS)
    assert p == {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 5, "COM_RC_IN_MODE": 4,
                 "COM_RCL_EXCEPT": 4, "NAV_DLL_ACT": 0, "COM_DISARM_PRFLT": 10.0}
    assert isinstance(p["COM_OBL_RC_ACT"], int) and isinstance(p["COM_OF_LOSS_T"], float)
    # every sitl mission's expected_params agree with the file
    from stt_offboard.mission.loader import load_mission

    for m in sorted((ROOT / "missions").glob("*sitl*.yaml")):
        for name, value in load_mission(m).mission.expected_params.values.items():
            assert p[name] == value, (m.name, name)


def test_param_text_formats_and_errors() -> None:
    assert px4sitl.parse_param_text("# c\nMPC_XY_P 0.95\n\n1\t1\tNAV_DLL_ACT\t2\t6\n") == {
        "MPC_XY_P": 0.95, "NAV_DLL_ACT": 2}
    with pytest.raises(px4sitl.KitError, match=r"f.params:2: NAV_DLL_ACT: INT32 value must be "
                                                r"an integer, got '2.5'"):
        px4sitl.parse_param_text("A 1\n1 1 NAV_DLL_ACT 2.5 6\n", "f.params")
    with pytest.raises(px4sitl.KitError, match=r"x:1: expected 'NAME VALUE'"):
        px4sitl.parse_param_text("A B C\n", "x")
    with pytest.raises(px4sitl.KitError, match=r"x:1: A: value is not a number, got 'one'"):
        px4sitl.parse_param_text("A one\n", "x")
    with pytest.raises(px4sitl.KitError, match=r"x:2: A: set twice"):
        px4sitl.parse_param_text("A 1\nA 2\n", "x")
    with pytest.raises(px4sitl.KitError, match=r"type must be 6 \(INT32\) or 9"):
        px4sitl.parse_param_text("1 1 A 1 3\n", "x")
    with pytest.raises(px4sitl.KitError, match=r"name must be 1-16"):
        px4sitl.parse_param_text("lower 1\n", "x")
    with pytest.raises(px4sitl.KitError, match=r"nope.params: cannot read"):
        px4sitl.load_param_file("nope.params")


def test_param_overrides_and_environment() -> None:
    params = px4sitl.collect_params(None, ["COM_OBL_RC_ACT=4", "MPC_XY_P=0.9"])
    assert params["COM_OBL_RC_ACT"] == 4 and params["MPC_XY_P"] == 0.9
    assert px4sitl.collect_params("", ["A=1"]) == {"A": 1}
    for bad, msg in (("COM_OBL_RC_ACT", "expected NAME=VALUE"), ("X=abc", "not a number")):
        with pytest.raises(px4sitl.KitError, match=msg):
            px4sitl.parse_param_override(bad)
    env = px4sitl.px4_env({"COM_OBL_RC_ACT": 5, "COM_OF_LOSS_T": 1.0}, base={})
    assert env == {"PX4_SIM_MODEL": "sihsim_quadx", "PX4_SIMULATOR": "sihsim",
                   "PX4_PARAM_COM_OBL_RC_ACT": "5", "PX4_PARAM_COM_OF_LOSS_T": "1.0"}
    gz = px4sitl.px4_env({}, "gz_x500", base={})
    assert gz["PX4_SIMULATOR"] == "gz" and gz["HEADLESS"] == "1"
    with pytest.raises(px4sitl.KitError, match=r"--model: must be one of .*got 'jmavsim'"):
        px4sitl.px4_env({}, "jmavsim", base={})


# ----------------------------------------------------------------------------- build dir
def _fake_build(tmp_path: Path) -> Path:
    b = tmp_path / "build" / "px4_sitl_default"
    (b / "bin").mkdir(parents=True)
    (b / "bin" / "px4").write_text("#!/bin/sh\n")
    (b / "etc").mkdir()
    return b


def test_build_dir_from_argument_env_or_checkout(tmp_path: Path) -> None:
    b = _fake_build(tmp_path)
    assert px4sitl.resolve_build_dir(str(b), env={}) == b
    assert px4sitl.resolve_build_dir(None, env={"PX4_BUILD_DIR": str(b)}) == b
    assert px4sitl.resolve_build_dir(str(tmp_path), env={}) == b  # a checkout
    with pytest.raises(px4sitl.KitError, match=r"set PX4_BUILD_DIR"):
        px4sitl.resolve_build_dir(None, env={})
    with pytest.raises(px4sitl.KitError, match=r"PX4_BUILD_DIR: no bin/px4 in '/nonexistent'"):
        px4sitl.resolve_build_dir(None, env={"PX4_BUILD_DIR": "/nonexistent"})
    assert px4sitl.px4_command(b, tmp_path / "r") == [
        str(b / "bin" / "px4"), "-d", "-w", str(tmp_path / "r"), str(b / "etc")]


def test_start_px4_arguments(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                             capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.delenv("PX4_BUILD_DIR", raising=False)
    assert start_px4.main([]) == 2
    assert "set PX4_BUILD_DIR" in capsys.readouterr().err
    b = _fake_build(tmp_path)
    args = start_px4.build_parser().parse_args(["--build-dir", str(b), "--param", "A_B=2"])
    px4 = start_px4.prepare(args)
    assert px4.params["A_B"] == 2 and px4.params["COM_OBL_RC_ACT"] == 5 and not px4.alive()
    with pytest.raises(SystemExit):
        start_px4.build_parser().parse_args(["--ready-timeout-s", "0"])
    with pytest.raises(SystemExit):
        start_px4.build_parser().parse_args(["--model", "jmavsim"])
    assert start_px4.main(["--build-dir", str(b), "--params", str(tmp_path / "x")]) == 2
    assert "cannot read parameter file" in capsys.readouterr().err


def test_fly_sitl_arguments(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = fly_sitl.build_parser().parse_args([str(MISSION), "--running", "--log-dir", "L"])
    fly_sitl.check_args(args)
    assert fly_sitl.app_command(args, px4sitl.ONBOARD_CONNECT)[1:] == [
        "fly", str(MISSION), "--connect", "udpin:0.0.0.0:14540", "--json", "--log-dir", "L"]
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nlegs: 3\n")
    assert fly_sitl.main([str(bad), "--running"]) == 2
    assert "bad.yaml" in capsys.readouterr().err
    assert fly_sitl.main([str(MISSION), "--running", "--param", "A=1"]) == 2
    assert "--running: parameters cannot be set" in capsys.readouterr().err
    hover = ROOT / "missions" / "sitl_hover_s.yaml"
    assert fly_sitl.main([str(hover), "--running", "--publish-obstacles"]) == 2
    assert "no obstacles.simulated" in capsys.readouterr().err


def test_publisher_arguments(capsys: pytest.CaptureFixture[str]) -> None:
    p = publish_obstacles.build_parser()
    assert publish_obstacles.main([]) == 2
    assert "exactly one of MISSION or --scenario" in capsys.readouterr().err
    assert publish_obstacles.main([str(MISSION), "--rate-hz", "0"]) == 2
    assert "--rate-hz: must be in (0, 500], got 0.0" in capsys.readouterr().err
    assert publish_obstacles.main([str(MISSION), "--to", "tcp:1.2.3.4:5"]) == 2
    assert publish_obstacles.main([str(MISSION), "--to", "udpout:x:y"]) == 2
    script, rate = publish_obstacles.load_script(p.parse_args([str(MISSION)]))
    assert len(script) == 1 and rate == 20.0
    sc = ROOT / "missions" / "fake_px4" / "crossing_obstacles.yaml"
    script, _ = publish_obstacles.load_script(p.parse_args(["--scenario", str(sc)]))
    assert len(script) >= 1


# ----------------------------------------------------------------------------- publishing
async def _receive_published(via_mux: bool) -> list[ObstacleReport]:
    """Publish sitl_crossing's simulated obstacle for 0.5 s and collect what a session sees."""
    args = publish_obstacles.build_parser().parse_args([str(MISSION)])
    script, _ = publish_obstacles.load_script(args)
    session = MavlinkSession()
    reports: list[ObstacleReport] = []
    loop = asyncio.get_running_loop()
    mux = None
    if via_mux:
        # PX4 side: a stand-in socket; the app connects to the mux's app port.
        mux = px4sitl.ObstacleMux(px4_listen=("127.0.0.1", 0), app_listen=("127.0.0.1", 0),
                                  obstacle_listen=("127.0.0.1", 0))
        await mux.start()
        addr = mux.addresses()
        app = await open_transport(f"udpout:127.0.0.1:{addr['app'][1]}")
        app.send(b"hello")  # the mux learns the app's address from its first datagram
        to = f"udpout:127.0.0.1:{addr['obstacles'][1]}"
    else:
        app = await open_transport("udpin:127.0.0.1:0")
        to = f"udpout:127.0.0.1:{app.local_address[1]}"
    await asyncio.sleep(0.05)
    task = asyncio.create_task(publish_obstacles.publish(script, 20.0, to, duration_s=0.5))
    deadline = loop.time() + 1.0
    while loop.time() < deadline:
        try:
            chunk = await asyncio.wait_for(app.recv(), 0.1)
        except TimeoutError:
            continue
        session.receive_data(chunk, loop.time(), datagram=True)
        reports += [e for e in session.events() if isinstance(e, ObstacleReport)]
    sent = await task
    app.close()
    if mux is not None:
        assert mux.counts["obstacles"] == sent
        mux.close()
    assert sent >= 9
    return reports


@pytest.mark.parametrize("via_mux", [False, True], ids=["direct", "mux"])
def test_publisher_reaches_a_session(via_mux: bool) -> None:
    reports = run(_receive_published(via_mux), "fast")
    assert len(reports) >= 9
    balls = [b for r in reports for b in r.balls]
    assert {b.obstacle_id for b in balls} == {3}
    first = balls[0]
    # sitl_crossing: bounce from ENU (-2, 6, 4) east at 0.4 m/s, radius 0.4 -> NED (6, -2, -4)
    assert first.centre_ned_m == pytest.approx((6.0, -2.0, -4.0), abs=0.05)
    assert first.velocity_ned_mps == pytest.approx((0.0, 0.4, 0.0), abs=1e-6)
    assert first.radius_m == pytest.approx(0.4)
    last = balls[-1]
    assert last.centre_ned_m[1] > first.centre_ned_m[1] + 0.1  # it moved east


def test_mux_forwards_both_ways() -> None:
    async def go() -> tuple[bytes, bytes, bytes]:
        mux = px4sitl.ObstacleMux(("127.0.0.1", 0), ("127.0.0.1", 0), ("127.0.0.1", 0))
        await mux.start()
        a = mux.addresses()
        px4 = await open_transport(f"udpout:127.0.0.1:{a['px4'][1]}")
        app = await open_transport(f"udpout:127.0.0.1:{a['app'][1]}")
        obs = await open_transport(f"udpout:127.0.0.1:{a['obstacles'][1]}")
        app.send(b"app-hello")
        px4.send(b"px4-telemetry")
        got_app = await asyncio.wait_for(app.recv(), 1.0)
        app.send(b"setpoint")
        got_px4 = await asyncio.wait_for(px4.recv(), 1.0)
        obs.send(b"obstacle")
        got_obs = await asyncio.wait_for(app.recv(), 1.0)
        assert mux.counts["dropped"] == 1  # app-hello: PX4 not yet known
        for t in (px4, app, obs):
            t.close()
        mux.close()
        return got_app, got_px4, got_obs

    assert run(go(), "fast") == (b"px4-telemetry", b"setpoint", b"obstacle")


# ----------------------------------------------------------------------------- real SITL
def test_fly_sitl_against_px4(tmp_path: Path) -> None:
    build = os.environ.get("PX4_BUILD_DIR")
    if not build:
        pytest.skip("no PX4 SITL build: set PX4_BUILD_DIR")
    out = subprocess.run(
        [sys.executable, str(ROOT / "sitl" / "fly_sitl.py"),
         str(ROOT / "missions" / "sitl_hover_s.yaml"), "--build-dir", build,
         "--log-dir", str(tmp_path)], capture_output=True, text=True, timeout=300, check=False)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["success"], out.stderr[-2000:]
    assert math.isfinite(result["min_clearance_m"]) and result["collisions"] == 0
