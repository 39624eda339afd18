"""MAVLink 2 signing and the separate obstacle link, end to end: the app against the fake PX4
over UDP on 127.0.0.1 (virtual clock), missions written to tmp_path from short.yaml with
owner-only key files. docs/security.md is the reference.

Three flights, each checked for several things: a signed mission (with frames injected into
the link during the leg: unsigned, signed with another key, replayed), a fake with another
key (never connects, never arms), and a mission whose obstacles come on their own signed link
(obstacles on the autopilot link are ignored, unsigned ones on the obstacle link rejected)."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from stt_offboard.fake_px4.server import FakePx4Server
from stt_offboard.flightlog.reader import FlightLog, read_flight_log
from stt_offboard.link.codec import MavlinkCodec
from stt_offboard.link.signing import SigningConfig
from stt_offboard.mission.loader import load_mission
from stt_offboard.runtime.app import App
from stt_offboard.runtime.clock import run
from stt_offboard.runtime.sim import SimOptions, sim_mission

SHORT = Path(__file__).resolve().parent / "data" / "short.yaml"
KEY = bytes(range(0x40, 0x60))
OBSTACLE_KEY = bytes(range(0x70, 0x90))
OTHER_KEY = bytes(range(0x01, 0x21))
INJECT_AT_BOOT_S = 6.5  # short.yaml's leg runs from ~5 s to ~11 s after the fake's boot
N_UNSIGNED, N_FORGED, N_REPLAYED, N_SPOOFED = 4, 3, 5, 6


@dataclass
class Run:
    result: dict[str, Any]
    server: FakePx4Server
    app: App
    log: FlightLog
    box: dict[str, Any]


def _write(tmp_path: Path, extra: str, keys: dict[str, bytes]) -> Path:
    for name, key in keys.items():
        k = tmp_path / name
        k.write_text(key.hex() + "\n")
        k.chmod(0o600)
    p = tmp_path / "mission.yaml"
    p.write_text(SHORT.read_text().replace("log:\n", extra + "log:\n", 1))
    return p


def _fly(path: Path, tmp_path: Path, inject: Callable[[FakePx4Server, dict[str, Any]], None]
         | None = None, **opts: Any) -> Run:
    """sim_mission on the fast clock; ``inject(server, box)`` runs once at INJECT_AT_BOOT_S
    (a timer on the same loop). ``box["sent"]``: datagrams the fake sent once it had a peer."""
    box: dict[str, Any] = {"sent": []}

    def on_start(app: App, server: FakePx4Server) -> None:
        box["app"], box["server"] = app, server
        send = server._send

        def record(data: bytes) -> None:
            if server._transport is not None and server._transport.peer is not None:
                box["sent"].append(data)
            send(data)

        server._send = record  # type: ignore[method-assign]
        if inject is not None:
            assert server.fake is not None
            asyncio.get_running_loop().call_at(server.fake.boot_s + INJECT_AT_BOOT_S,
                                               inject, server, box)

    sim = SimOptions(status_line=False, log_root=tmp_path / "logs", **opts)
    result, _ = run(sim_mission(load_mission(path), sim, on_start=on_start,
                                install_signal_handlers=False), "fast")
    return Run(result, box["server"], box["app"], read_flight_log(result["log"]), box)


def _heartbeat(codec: MavlinkCodec) -> bytes:
    return codec.encode(codec.mav.heartbeat_encode(2, 12, 0, 0, 3))  # a PX4 quadrotor


def test_signed_mission_flies_and_rejects_unsigned_forged_and_replayed(tmp_path: Path) -> None:
    path = _write(tmp_path, "connection:\n  signing: {key_file: ap.key, link_id: 2}\n",
                  {"ap.key": KEY})

    def inject(server: FakePx4Server, box: dict[str, Any]) -> None:
        """From the fake's own socket and ids (1, 1): a spoofer and a replayer on the link."""
        plain = MavlinkCodec(1, 1)
        forger = MavlinkCodec(1, 1, signing=SigningConfig(OTHER_KEY,
                                                          initial_unix_time_s=4e9))
        # Old LOCAL_POSITION_NED frames the app accepted earlier (a replayed pose is the
        # dangerous replay; ids the app has no handler for are dropped on the header first)
        poses = [d for d in box["sent"] if d[0] == 0xFD and d[7:10] == bytes((32, 0, 0))]
        box["replayed"] = poses[:N_REPLAYED]
        assert len(box["replayed"]) == N_REPLAYED
        for _ in range(N_UNSIGNED):
            server._send(_heartbeat(plain))
        for _ in range(N_FORGED):
            server._send(_heartbeat(forger))
        for frame in box["replayed"]:
            server._send(frame)
        box["injected"] = True

    f = _fly(path, tmp_path, inject)
    r = f.result
    assert f.box.get("injected")
    assert r["success"] and r["reached"] and r["failsafe"] is None, r["reason"]
    codec = r["codec"]
    assert codec["rx_rejected_unsigned"] == N_UNSIGNED
    assert codec["rx_rejected_signature"] == N_FORGED + N_REPLAYED  # bad signature or replay
    assert codec["rx_messages"] > 1000
    assert f.log.summary is not None  # the counts are in the flight log's summary
    assert f.log.summary["codec"]["rx_rejected_unsigned"] == N_UNSIGNED
    # The fake (PX4 with the key, unsigned refused) accepted every frame the app sent:
    fc = f.server.codec.counters
    assert fc.rx_rejected_unsigned == 0 and fc.rx_rejected_signature == 0
    assert fc.rx_messages > 500 and f.server.fake is not None
    assert f.server.fake.counters["setpoint_accepted"] > 200
    assert all(d[0] == 0xFD and d[2] & 0x01 for d in f.box["sent"][:50])  # the fake signs
    # The key never reaches the flight log (the mission copy names the key file only).
    assert "key_file: ap.key" in f.log.mission_text
    for p in Path(r["log"]).iterdir():
        data = p.read_bytes()
        assert KEY not in data and KEY.hex().encode() not in data, p.name


def test_fake_with_another_key_never_connects_never_arms(tmp_path: Path) -> None:
    """Exit status: ``sim``/``fly`` exit 1 (success false); the app never arms, because no
    HEARTBEAT it could verify ever arrived (connect_timeout_s, here 3 s)."""
    path = _write(tmp_path, "connection:\n  connect_timeout_s: 3.0\n"
                  "  signing: {key_file: ap.key}\n", {"ap.key": KEY})
    f = _fly(path, tmp_path, fake_signing_key=OTHER_KEY)
    r = f.result
    assert not r["success"] and r["reason"] == "no HEARTBEAT within 3.0 s", r["reason"]
    assert r["codec"]["rx_messages"] == 0 and r["codec"]["rx_rejected_signature"] > 10
    assert r["truth"]["armed"] is False and f.server.fake is not None
    assert not f.server.fake.armed and f.server.fake.counters["setpoint_accepted"] == 0
    assert f.log.events_of("command") == []  # nothing was ever commanded
    fc = f.server.codec.counters  # and the fake refused all the app sent
    assert fc.rx_messages == 0 and fc.rx_rejected_signature > 0


OBSTACLE_LINK = """obstacles:
  mavlink:
    sources: [[1, 196]]
    connection:
      address: udpin:0.0.0.0:14541
      signing: {key_file: obs.key}
  simulated:
    - {id: 9, kind: constant_velocity, radius_m: 0.3, start_m: [1.5, 2.0, 1.5],
       velocity_mps: [0.0, 0.0, 0.0]}
"""


def test_obstacles_on_their_own_signed_link(tmp_path: Path) -> None:
    """The simulated obstacle comes from the fake's obstacle publisher (its own socket, ids
    (1, 196), signed with the obstacle key); an allowed source's STT_OBSTACLE on the autopilot
    link right on the path is ignored (counted); unsigned ones on the obstacle link are
    rejected (counted)."""
    path = _write(tmp_path, OBSTACLE_LINK, {"obs.key": OBSTACLE_KEY})

    def inject(server: FakePx4Server, box: dict[str, Any]) -> None:
        spoof = MavlinkCodec(1, 196)  # an allowed source, but on the wrong link
        mav = spoof.mav
        for i in range(N_SPOOFED):  # NED (0, 1.5, −1.5): on the leg's straight line
            server._send(spoof.encode(mav.stt_obstacle_encode(
                0, 0.0, 1.5, -1.5, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 50 + i, 1, 0)))
        pub = server.obstacle_publisher
        assert pub is not None and pub._transport is not None
        for i in range(N_SPOOFED):  # unsigned on the signed obstacle link
            pub._transport.send(spoof.encode(mav.stt_obstacle_encode(
                0, 0.0, 1.5, -1.5, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 60 + i, 1, 0)))
        box["injected"] = True

    f = _fly(path, tmp_path, inject)
    r = f.result
    assert f.box.get("injected")
    assert r["success"] and r["reached"], r["reason"]
    ol = r["obstacle_link"]
    assert ol["ignored_on_autopilot_link"] == N_SPOOFED
    assert ol["codec"]["rx_rejected_unsigned"] == N_SPOOFED
    assert ol["codec"]["rx_messages"] > 50 and ol["codec"]["rx_rejected_signature"] == 0
    assert f.server.obstacle_publisher is not None and f.server.obstacle_publisher.sent > 50
    assert f.log.summary is not None  # the counts are in the flight log's summary
    logged = f.log.summary["obstacle_link"]
    assert logged["ignored_on_autopilot_link"] == N_SPOOFED
    assert logged["codec"]["rx_rejected_unsigned"] == N_SPOOFED
    # Only the simulated obstacle (2 m north of the path) was ever in the tube's view.
    leg = f.log.ticks["leg"] >= 0
    n_obs = f.log.ticks["obstacles"][leg]
    clearance = f.log.ticks["clearance_m"][leg]
    assert np.nanmax(n_obs) == 1 and np.all(n_obs[np.isfinite(n_obs)] <= 1)
    assert np.all(np.isfinite(clearance))
    assert 1.0 < float(np.min(clearance)) < 2.0
    assert abs(float(np.min(clearance)) - r["min_clearance_m"]) < 1e-3
    (ev,) = f.log.events_of("obstacle_link")
    assert ev["signed"] is True
