"""The command line end to end, as a user runs it (``python -m stt_offboard ...`` in a
subprocess): ``sim --json`` (the last stdout line is the result; exit 0 iff success), ``check``
and ``fly`` on a bad mission (exit 2, and ``fly`` never opens its link), ``plot``; and what
the GCS side of the autopilot link receives from a run (STATUSTEXT, NAMED_VALUE_FLOAT).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

SHORT = Path(__file__).resolve().parent / "data" / "short.yaml"
RESULT_KEYS = {"success", "reached", "t_reach_s", "min_clearance_m", "collisions",
               "tube_exits", "certificate_violations", "failsafe", "final_mode", "landed",
               "loop_hz", "jitter_p99_ms", "tick_us_mean", "log"}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def cli(*args: str, cwd: Path, timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "stt_offboard", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout_s,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"}, check=False)


def last_json(proc: subprocess.CompletedProcess[str]) -> dict[str, Any]:
    lines = proc.stdout.strip().splitlines()
    assert lines, proc.stderr
    result = json.loads(lines[-1])
    assert isinstance(result, dict)
    return result


@pytest.mark.slow
def test_sim_json_success_exit_0_and_plot(tmp_path: Path) -> None:
    proc = cli("sim", str(SHORT), "--json", "--log-dir", str(tmp_path / "logs"), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    r = last_json(proc)
    assert set(r) >= RESULT_KEYS, RESULT_KEYS - set(r)
    assert r["success"] is True and r["reached"] is True and r["failsafe"] is None
    assert r["final_mode"] == "AUTO.LAND" and r["landed"] is True and r["collisions"] == 0
    assert r["loop_hz"] == pytest.approx(50.0, abs=0.1)
    log_dir = Path(r["log"])
    assert log_dir.parent == tmp_path / "logs" and (log_dir / "summary.json").is_file()
    assert "-> LEG" in proc.stderr  # progress goes to stderr, the JSON alone to stdout's end

    png = tmp_path / "x.png"
    proc = cli("plot", str(log_dir), "-o", str(png), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert png.read_bytes()[:8] == PNG_MAGIC and png.stat().st_size > 10_000


@pytest.mark.slow
def test_sim_json_failure_exit_1(tmp_path: Path) -> None:
    proc = cli("sim", str(SHORT), "--json", "--fault", "arming-denied@0+100",
               "--log-dir", str(tmp_path / "logs"), cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr[-2000:]
    r = last_json(proc)
    assert set(r) >= RESULT_KEYS
    assert r["success"] is False and r["reason"].startswith("arming denied")
    assert r["reached"] is False and r["t_reach_s"] is None and r["landed"] is True


def test_sim_bad_fault_spec_exit_2(tmp_path: Path) -> None:
    proc = cli("sim", str(SHORT), "--fault", "link-loss@soon", cwd=tmp_path)
    assert proc.returncode == 2 and "link-loss@soon" in proc.stderr


@pytest.mark.parametrize(("option", "value"), [("--response-delay", "-1"),
                                             ("--drag", "-0.5"), ("--response-delay", "nan"),
                                             ("--drag", "inf"), ("--response-delay", "soon")])
def test_sim_bad_vehicle_option_exit_2_names_it(tmp_path: Path, option: str, value: str) -> None:
    proc = cli("sim", str(SHORT), option, value, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert option in proc.stderr and value in proc.stderr and "Traceback" not in proc.stderr


def bad_mission(tmp_path: Path) -> Path:
    bad = tmp_path / "bad.yaml"
    bad.write_text(SHORT.read_text().replace("t_c_s: 6.0", "t_c_s: 6.0\n    stay_sec: 1"))
    return bad


@pytest.mark.slow
def test_check_bad_mission_exit_2(tmp_path: Path) -> None:
    bad = bad_mission(tmp_path)
    proc = cli("check", str(bad), cwd=tmp_path)
    assert proc.returncode == 2
    line = next(n for n, text in enumerate(bad.read_text().splitlines(), 1) if "stay_sec" in text)
    assert f"{bad}:{line}" in proc.stderr and "stay_sec" in proc.stderr
    assert cli("check", str(SHORT), cwd=tmp_path).returncode == 0


def udp_listener() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    return sock


@pytest.mark.slow
def test_fly_bad_mission_exit_2_never_opens_the_link(tmp_path: Path) -> None:
    """``fly`` validates before anything else: a bad mission exits 2 and not one datagram
    reaches the address it was told to connect to. The control: with a good mission, the
    same listener does receive the app's first datagrams (HEARTBEAT), so the check can fail."""
    with udp_listener() as sock:
        port = sock.getsockname()[1]
        proc = cli("fly", str(bad_mission(tmp_path)), "--connect", f"udpout:127.0.0.1:{port}",
                   cwd=tmp_path)
        assert proc.returncode == 2 and "stay_sec" in proc.stderr
        sock.settimeout(0.5)
        with pytest.raises(TimeoutError):
            sock.recvfrom(4096)

        good = subprocess.Popen(
            [sys.executable, "-m", "stt_offboard", "fly", str(SHORT), "--connect",
             f"udpout:127.0.0.1:{port}", "--log-dir", str(tmp_path / "logs")],
            cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            sock.settimeout(60.0)
            data, _ = sock.recvfrom(4096)
            assert data[:1] == b"\xfd"  # a MAVLink 2 frame
        finally:
            good.kill()
            good.wait(10.0)


def test_gcs_side_receives_statustext_and_named_values(short_nominal: Any) -> None:
    """Over the autopilot link (what a GCS behind PX4 would be forwarded): every Notify
    after discovery as a STATUSTEXT "STT: ...", and stt_rho / stt_clear / stt_t at 5 Hz while
    a stream runs. Counted on the fake's receive path."""
    f = short_nominal
    tap = f.tap
    t_known = f.events("VehicleDiscovered")[0]["t_s"]
    notes = [e["text"] for e in f.events("notify") if e["t_s"] >= t_known]
    stt = [s for s in tap.statustexts if s.startswith("STT: ")]
    assert len(stt) == len(notes) > 5
    assert [s[len("STT: "):] for s in stt] == [n[:50 - len("STT: ")] for n in notes]
    assert tap.rx["STATUSTEXT"] == len(stt) == f.fake.counters["rx_STATUSTEXT"]
    streams = f.events("stream")
    on = next(e["t_s"] for e in streams if e["stream"] != "none")
    off = next(e["t_s"] for e in streams if e["stream"] == "none")
    expected = (off - on) * 5.0
    for name in ("stt_rho", "stt_clear", "stt_t"):
        assert tap.named_values[name] == pytest.approx(expected, abs=2), name
    assert set(tap.named_values) == {"stt_rho", "stt_clear", "stt_t"}
    assert tap.rx["NAMED_VALUE_FLOAT"] == sum(tap.named_values.values()) == (
        f.fake.counters["rx_NAMED_VALUE_FLOAT"])
    assert tap.rx["HEARTBEAT"] >= (f.events("finish")[0]["t_s"] - f.boot_s - 1.0)  # 1 Hz+

