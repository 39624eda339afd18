#!/usr/bin/env python3
"""Fidelity probe: one scripted companion session against any autopilot, as a JSON report.

    python3 tools/fidelity.py --connect udpin:0.0.0.0:14540 -o sitl.json    # PX4 SITL
    python3 tools/fidelity.py --fake -o fake.json                           # the fake, in-process
    python3 tools/fidelity.py --compare tools/fidelity_golden_fake.json sitl.json

What it records is what a companion sees (issue 19): boot-to-armable time and LOCAL_POSITION_NED
before the estimator converged; message rates on the onboard link by message id; PARAM_VALUE
encoding (bytewise INT32) and a PARAM_SET echo; every COMMAND_ACK (result, progress, ms after
the command) for SET_MESSAGE_INTERVAL, REQUEST_MESSAGE, arm, takeoff, DO_SET_MODE OFFBOARD
with and without a setpoint stream, hold, disarm in the air, land, disarm; the HEARTBEAT
mode/armed sequence; the takeoff (time to 95 %, to AUTO.LOITER); the response to acceleration
setpoints (zero-acceleration hover Δz over 3 s, +1 m/s² north for 1 s → v_x, +1/−1/0 for
1/1/0.5 s → Δx, the same in z); offboard-loss reaction time and mode for COM_OBL_RC_ACT 5
(Hold) and 4 (Land), set at runtime by PARAM_SET, and re-entry to OFFBOARD when setpoints
resume; land detection (NAV_LAND → landed → disarmed).

It uses the project's sans-IO link (MavlinkSession) on asyncio, but sends its commands as raw
COMMAND_LONGs (no retries, no queueing) so each ACK's timing is the autopilot's. Positions are
PX4 local NED. ``--compare`` prints both reports side by side and flags every difference beyond
the tolerance of its field (TOLERANCES; exact for modes, results and types).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import fnmatch
import json
import math
import struct
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from stt_offboard.link import commands as cmd
from stt_offboard.link.events import (
    CommandAckEvent,
    EstimatorFlags,
    EstimatorStatus,
    ExtendedSysState,
    Heartbeat,
    LocalPosition,
    StatusText,
    SysStatus,
)
from stt_offboard.link.protocol import MavlinkSession, SessionConfig
from stt_offboard.link.px4_modes import AUTO_LOITER, OFFBOARD
from stt_offboard.link.setpoints import accel_setpoint

PROBE_VERSION = 1
ROOT = Path(__file__).resolve().parents[1]
GOLDEN_FAKE = ROOT / "tools" / "fidelity_golden_fake.json"
PREARM_BIT = 0x10000000
MSG_HEARTBEAT, MSG_LOCAL_POSITION_NED = 0, 32
TAKEOFF_ALT_M = 5.0
STREAM_HZ = 50.0
ESTIMATOR_OK = (EstimatorFlags.ATTITUDE | EstimatorFlags.VELOCITY_HORIZ
                | EstimatorFlags.POS_HORIZ_REL)
# The parameters the probe needs (the app's, sitl/stt.params); the fake gets them at boot.
PROBE_PARAMS = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 5, "COM_RC_IN_MODE": 4,
                "COM_RCL_EXCEPT": 4, "NAV_DLL_ACT": 0}


class ProbeError(RuntimeError):
    """The autopilot did not get to where the next step needs it (report says how far)."""


def _result_name(r: Any) -> str:
    return r.name if hasattr(r, "name") else str(r)


def _r(x: float | None, nd: int = 3) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), nd)


class Probe:
    """The scripted session. ``await run()`` returns the report (a JSON-able dict)."""

    def __init__(self, link: Any, label: str = "", boot_timeout_s: float = 120.0) -> None:
        self.link = link
        self.loop = asyncio.get_running_loop()
        self.session = MavlinkSession(SessionConfig())
        from stt_offboard.link.codec import MavlinkCodec

        self._counter = MavlinkCodec(255, 0)  # a second parser: raw messages by id
        self.boot_timeout_s = boot_timeout_s
        self.t0 = self.loop.time()
        self.accel: tuple[float, float, float] | None = None  # streamed at 50 Hz when set
        self.last_setpoint_t: float | None = None
        self.hb: Heartbeat | None = None
        self.hb_count = 0
        self.pos: LocalPosition | None = None
        self.landed: int | None = None
        self.acks: list[CommandAckEvent] = []
        self.counts: dict[str, int] = {}
        self.counting = False
        self.raw_params: dict[str, Any] = {}
        self.prearm_ok = False
        self.estimator_ok_t: float | None = None
        self.lpn_first_t: float | None = None
        self.lpn_before_estimator_ok = 0
        self.statustexts: list[str] = []
        self.modes: list[list[Any]] = []  # [t, mode, armed] on change
        self.landed_seq: list[list[Any]] = []
        self.report: dict[str, Any] = {"probe_version": PROBE_VERSION, "label": label,
                                       "commands": {}}

    # ------------------------------------------------------------------ plumbing
    def t(self) -> float:
        return self.loop.time() - self.t0

    async def _rx(self) -> None:
        while True:
            chunk = await self.link.recv()
            now = self.loop.time()
            self.session.receive_data(chunk, now, datagram=getattr(self.link, "datagram", True))
            out = self.session.data_to_send()
            if out:
                self.link.send(out)
            self._count(chunk)
            for ev in self.session.events():
                self._on(ev, now)

    def _count(self, chunk: bytes) -> None:
        tgt = (self.session.target_system, self.session.target_component)
        for m in self._counter.receive_datagram(chunk):
            if not hasattr(m, "get_srcSystem") or (m.get_srcSystem(), m.get_srcComponent()) != tgt:
                continue
            name = m.get_type()
            if self.counting:
                self.counts[name] = self.counts.get(name, 0) + 1
            if name == "PARAM_VALUE":
                pid = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
                self.raw_params[pid.rstrip("\0")] = m

    def _on(self, ev: Any, now: float) -> None:
        t = now - self.t0
        if isinstance(ev, Heartbeat):
            self.hb = ev
            self.hb_count += 1
            mode = str(ev.mode)
            if not self.modes or self.modes[-1][1:] != [mode, ev.armed]:
                self.modes.append([round(t, 3), mode, ev.armed])
        elif isinstance(ev, LocalPosition):
            if self.lpn_first_t is None:
                self.lpn_first_t = t
            if self.estimator_ok_t is None:
                self.lpn_before_estimator_ok += 1
            self.pos = ev
        elif isinstance(ev, EstimatorStatus):
            if self.estimator_ok_t is None and (ev.flags & ESTIMATOR_OK) == ESTIMATOR_OK:
                self.estimator_ok_t = t
        elif isinstance(ev, SysStatus):
            self.prearm_ok = bool(ev.sensors_health & PREARM_BIT)
        elif isinstance(ev, ExtendedSysState):
            ls = int(ev.landed_state)
            if ls != self.landed:
                self.landed = ls
                self.landed_seq.append([round(t, 3), ls])
        elif isinstance(ev, CommandAckEvent):
            self.acks.append(ev)
        elif isinstance(ev, StatusText) and len(self.statustexts) < 40:
            self.statustexts.append(ev.text)

    async def _ticker(self) -> None:
        period = 1.0 / STREAM_HZ
        nxt = self.loop.time()
        while True:
            now = self.loop.time()
            self.link.send(self.session.tick(now))
            if self.accel is not None and self.session.vehicle_known:
                self.link.send(self.session.encode_setpoint(accel_setpoint(now, self.accel)))
                self.last_setpoint_t = now
            nxt += period
            await asyncio.sleep(max(0.0, nxt - self.loop.time()))

    async def sleep(self, s: float) -> None:
        await asyncio.sleep(s)

    async def wait_for(self, pred: Callable[[], bool], timeout_s: float,
                       poll_s: float = 0.01) -> float | None:
        """Seconds until ``pred()`` held (None on timeout)."""
        start = self.loop.time()
        while not pred():
            if self.loop.time() - start > timeout_s:
                return None
            await asyncio.sleep(poll_s)
        return self.loop.time() - start

    def _send(self, req: cmd.CommandRequest) -> float:
        s = self.session
        p = req.params
        msg = s.mav.command_long_encode(s.target_system, s.target_component, req.command, 0,
                                        *p)
        self.link.send(s.codec.encode(msg))
        return self.loop.time()

    async def command(self, name: str, req: cmd.CommandRequest, window_s: float = 1.0,
                      record: bool = True) -> list[dict[str, Any]]:
        """Send one COMMAND_LONG; every ACK of that command id within ``window_s``."""
        n0 = len(self.acks)
        t_sent = self._send(req)
        await asyncio.sleep(window_s)
        acks = [{"result": _result_name(a.result), "progress": a.progress,
                 "dt_ms": round((a.t_s - t_sent) * 1000.0, 1)}
                for a in self.acks[n0:] if a.command == req.command]
        if record:
            self.report["commands"][name] = {"acks": acks, **self._vehicle()}
        return acks

    def _vehicle(self) -> dict[str, Any]:
        return {"mode_after": str(self.hb.mode) if self.hb else None,
                "armed_after": self.hb.armed if self.hb else None}

    async def refresh_heartbeat(self, timeout_s: float = 0.3) -> None:
        """REQUEST_MESSAGE(HEARTBEAT): PX4 answers at once, so a mode change shows < 1 s."""
        n = self.hb_count
        self._send(cmd.request_message_request(MSG_HEARTBEAT))
        await self.wait_for(lambda: self.hb_count > n, timeout_s)

    async def wait_mode(self, pred: Callable[[str], bool], timeout_s: float,
                        poll_s: float = 0.05) -> float | None:
        start = self.loop.time()
        while True:
            if self.hb is not None and pred(str(self.hb.mode)):
                return self.loop.time() - start
            if self.loop.time() - start > timeout_s:
                return None
            await self.refresh_heartbeat(poll_s)
            await asyncio.sleep(poll_s)

    async def param_read(self, name: str, timeout_s: float = 2.0) -> dict[str, Any] | None:
        s = self.session
        self.raw_params.pop(name, None)
        msg = s.mav.param_request_read_encode(s.target_system, s.target_component,
                                              name.encode(), -1)
        self.link.send(s.codec.encode(msg))
        if await self.wait_for(lambda: name in self.raw_params, timeout_s) is None:
            return None
        return _param_dict(self.raw_params[name])

    async def param_set(self, name: str, value: float, ptype: int,
                        timeout_s: float = 2.0) -> dict[str, Any] | None:
        s = self.session
        self.raw_params.pop(name, None)
        wire = cmd.encode_param_value(value, ptype)
        msg = s.mav.param_set_encode(s.target_system, s.target_component, name.encode(), wire,
                                     ptype)
        self.link.send(s.codec.encode(msg))
        if await self.wait_for(lambda: name in self.raw_params, timeout_s) is None:
            return None
        return _param_dict(self.raw_params[name])

    def _z(self) -> float | None:
        return None if self.pos is None else self.pos.pos_ned_m[2]

    # ------------------------------------------------------------------ the script
    async def run(self) -> dict[str, Any]:
        tasks = [asyncio.create_task(self._rx()), asyncio.create_task(self._ticker())]
        try:
            with contextlib.suppress(ProbeError):
                await self._script()
        finally:
            self.accel = None
            for tk in tasks:
                tk.cancel()
            for tk in tasks:
                with contextlib.suppress(asyncio.CancelledError):
                    await tk
        rep = self.report
        rep["heartbeat_sequence"] = [m[1:] for m in _dedupe(self.modes)]
        rep["heartbeat_timeline"] = self.modes
        rep["landed_state_sequence"] = [x[1] for x in self.landed_seq]
        rep["statustext"] = self.statustexts
        return rep

    async def _script(self) -> None:
        rep = self.report
        boot: dict[str, Any] = {}
        rep["boot"] = boot
        rep["reached"] = "start"
        if await self.wait_for(lambda: self.hb is not None, 60.0) is None:
            raise ProbeError("no HEARTBEAT")
        t_hb = self.t()
        boot["boot_mode"] = str(self.hb.mode) if self.hb else None
        ok = await self.wait_for(lambda: self.prearm_ok and self.estimator_ok_t is not None,
                                 self.boot_timeout_s)
        boot["armable_after_heartbeat_s"] = _r(None if ok is None else self.t() - t_hb, 2)
        boot["estimator_ok_after_heartbeat_s"] = _r(
            None if self.estimator_ok_t is None else self.estimator_ok_t - t_hb, 2)
        boot["lpn_before_estimator_ok"] = self.lpn_before_estimator_ok > 0
        boot["lpn_first_after_heartbeat_s"] = _r(
            None if self.lpn_first_t is None else max(0.0, self.lpn_first_t - t_hb), 2)
        if ok is None:
            raise ProbeError("not armable")
        rep["reached"] = "armable"

        # Rates on the onboard link, idle on the ground (5 s window).
        self.counts.clear()
        self.counting = True
        t_start = self.t()
        await self.sleep(5.0)
        self.counting = False
        dt = self.t() - t_start
        rep["rates_hz"] = {k: round(v / dt, 1) for k, v in sorted(self.counts.items())}

        # Parameters: encoding of an INT32 and a REAL32, a PARAM_SET echo.
        params: dict[str, Any] = {}
        rep["params"] = params
        for name in ("COM_OBL_RC_ACT", "COM_OF_LOSS_T", "MIS_TAKEOFF_ALT"):
            params[name] = await self.param_read(name)
        params["set_MIS_TAKEOFF_ALT"] = await self.param_set("MIS_TAKEOFF_ALT", TAKEOFF_ALT_M,
                                                             cmd.MAV_PARAM_TYPE_REAL32)
        params["set_COM_OBL_RC_ACT_5"] = await self.param_set("COM_OBL_RC_ACT", 5,
                                                              cmd.MAV_PARAM_TYPE_INT32)

        # Message intervals and REQUEST_MESSAGE.
        await self.command("set_message_interval_heartbeat",
                           cmd.set_message_interval_request(MSG_HEARTBEAT, 2.0))
        await self.command("set_message_interval_local_position",
                           cmd.set_message_interval_request(MSG_LOCAL_POSITION_NED, 50.0))
        n = self.hb_count
        await self.command("request_message_heartbeat",
                           cmd.request_message_request(MSG_HEARTBEAT), 0.3)
        rep["commands"]["request_message_heartbeat"]["heartbeat_arrived"] = self.hb_count > n

        # Offboard and arming without a setpoint stream, disarmed.
        await self.command("offboard_disarmed_no_stream", cmd.set_mode_request(OFFBOARD))
        await self.refresh_heartbeat()
        rep["commands"]["offboard_disarmed_no_stream"].update(self._vehicle())
        await self.command("arm_offboard_no_stream", cmd.arm_request())
        await self.refresh_heartbeat()
        rep["commands"]["arm_offboard_no_stream"].update(self._vehicle())
        await self.command("hold_disarmed", cmd.set_mode_request(AUTO_LOITER))
        await self.refresh_heartbeat()
        rep["commands"]["hold_disarmed"].update(self._vehicle())

        # Arm and take off to MIS_TAKEOFF_ALT.
        await self.command("arm", cmd.arm_request(), 0.3)
        if await self.wait_for(lambda: bool(self.hb and self.hb.armed), 2.0) is None:
            raise ProbeError("arming failed")
        rep["commands"]["arm"].update(self._vehicle())
        rep["reached"] = "armed"
        z0 = self._z() or 0.0
        t_to = self.loop.time()
        await self.command("takeoff", cmd.takeoff_request(None), 0.5)
        takeoff: dict[str, Any] = {}
        rep["takeoff"] = takeoff
        reach = await self.wait_for(
            lambda: (self._z() is not None and z0 - (self._z() or 0.0) >= 0.95 * TAKEOFF_ALT_M),
            40.0)
        takeoff["reach_95pct_s"] = _r(None if reach is None else self.loop.time() - t_to, 2)
        if reach is None:
            raise ProbeError("takeoff did not reach 95 %")
        loiter = await self.wait_mode(lambda m: m == "AUTO.LOITER", 15.0)
        takeoff["auto_loiter_s"] = _r(None if loiter is None else self.loop.time() - t_to, 2)
        takeoff["mode_3s_after_95pct"] = str(self.hb.mode) if self.hb else None
        await self.sleep(max(0.0, 3.0 - (loiter or 0.0)))
        takeoff["height_m"] = _r(z0 - (self._z() or 0.0), 2)
        rep["reached"] = "airborne"

        await self.command("disarm_in_air", cmd.disarm_request())
        await self.command("offboard_armed_no_stream", cmd.set_mode_request(OFFBOARD))
        await self.refresh_heartbeat()
        rep["commands"]["offboard_armed_no_stream"].update(self._vehicle())

        # Acceleration setpoints, each from a settled Hold.
        accel: dict[str, Any] = {}
        rep["accel_response"] = accel
        first = True
        for name, profile in (
            ("hover_zero_3s", [(3.0, (0.0, 0.0, 0.0))]),
            ("step_x", [(1.0, (1.0, 0.0, 0.0)), (1.0, (-1.0, 0.0, 0.0)), (0.5, (0.0, 0.0, 0.0))]),
            ("step_z_up", [(1.0, (0.0, 0.0, -1.0)), (1.0, (0.0, 0.0, 1.0)),
                           (0.5, (0.0, 0.0, 0.0))]),
        ):
            await self._enter_offboard("offboard_with_stream" if first else None)
            marks = await self._fly_profile(profile)
            await self.command("hold" if first else "", cmd.set_mode_request(AUTO_LOITER),
                               0.5, record=first)
            self.accel = None
            if first:
                await self.refresh_heartbeat()
                rep["commands"]["hold"].update(self._vehicle())
            first = False
            p0, p1, pend = marks[0], marks[1], marks[-1]
            if name == "hover_zero_3s":
                accel["hover_dz_ned_m"] = _r(pend[0][2] - p0[0][2], 2)
                accel["hover_dxy_m"] = _r(math.dist(pend[0][:2], p0[0][:2]), 2)
            elif name == "step_x":
                accel["step_x_vx_after_1s_mps"] = _r(p1[1][0] - p0[1][0], 2)
                accel["step_x_pm_dx_m"] = _r(pend[0][0] - p0[0][0], 2)
            else:
                accel["step_z_up_vz_ned_after_1s_mps"] = _r(p1[1][2] - p0[1][2], 2)
                accel["step_z_up_pm_dz_ned_m"] = _r(pend[0][2] - p0[0][2], 2)
        rep["reached"] = "accel"

        # Offboard loss with COM_OBL_RC_ACT = 5 (Hold), re-entry, then 4 (Land).
        loss: dict[str, Any] = {}
        rep["offboard_loss"] = loss
        for act, key in ((5, "hold"), (4, "land")):
            echo = await self.param_set("COM_OBL_RC_ACT", act, cmd.MAV_PARAM_TYPE_INT32)
            entry: dict[str, Any] = {"param_echo": None if echo is None else echo["value"]}
            loss[key] = entry
            await self._enter_offboard(None)
            await self.sleep(1.0)
            self.accel = None
            await asyncio.sleep(0)
            t_last = self.last_setpoint_t or self.loop.time()
            left = await self.wait_mode(lambda m: m != "OFFBOARD", 4.0, 0.02)
            entry["reaction_s"] = _r(None if left is None else
                                     self.loop.time() - t_last, 2)
            entry["mode"] = str(self.hb.mode) if self.hb else None
            # Setpoints resume: PX4 re-enters OFFBOARD by itself (intended mode unchanged).
            t_res = self.loop.time()
            self.accel = (0.0, 0.0, 0.0)
            back = await self.wait_mode(lambda m: m == "OFFBOARD", 3.0, 0.02)
            entry["reentry_s"] = _r(None if back is None else self.loop.time() - t_res, 2)
            if key == "hold":
                await self.command("", cmd.set_mode_request(AUTO_LOITER), 0.5, record=False)
                self.accel = None
                await self.sleep(2.0)
        rep["reached"] = "offboard_loss"

        # NAV_LAND from OFFBOARD (stream on), then land detection.
        land: dict[str, Any] = {}
        rep["land"] = land
        land["height_m"] = _r(-(self._z() or 0.0) + z0, 2)
        t_land = self.loop.time()
        await self.command("land", cmd.land_request(), 0.5)
        self.accel = None
        await self.refresh_heartbeat()
        rep["commands"]["land"].update(self._vehicle())
        ls = await self.wait_for(lambda: self.landed == 1, 60.0)
        land["to_on_ground_s"] = _r(None if ls is None else self.loop.time() - t_land, 1)
        dis = await self.wait_for(lambda: bool(self.hb and not self.hb.armed), 30.0)
        land["to_disarmed_s"] = _r(None if dis is None else self.loop.time() - t_land, 1)
        if ls is not None and land["height_m"]:
            land["mean_descent_mps"] = _r(land["height_m"] / land["to_on_ground_s"], 2)
        await self.refresh_heartbeat()
        land["mode_after_disarm"] = str(self.hb.mode) if self.hb else None
        rep["reached"] = "landed"

        # Arm and disarm on the ground.
        await self.command("hold_on_ground", cmd.set_mode_request(AUTO_LOITER))
        await self.command("arm_on_ground", cmd.arm_request(), 0.5)
        await self.refresh_heartbeat()
        rep["commands"]["arm_on_ground"].update(self._vehicle())
        await self.command("disarm_on_ground", cmd.disarm_request(), 0.5)
        await self.refresh_heartbeat()
        rep["commands"]["disarm_on_ground"].update(self._vehicle())
        orig = (rep["params"].get("COM_OBL_RC_ACT") or {}).get("value", 5)
        await self.param_set("COM_OBL_RC_ACT", orig, cmd.MAV_PARAM_TYPE_INT32)
        rep["reached"] = "done"

    async def _enter_offboard(self, record_as: str | None) -> None:
        """From Hold: settle, stream a = 0 for 1 s, DO_SET_MODE OFFBOARD, wait for it."""
        await self.sleep(3.0)
        self.accel = (0.0, 0.0, 0.0)
        await self.sleep(1.0)
        await self.command(record_as or "", cmd.set_mode_request(OFFBOARD), 0.2,
                           record=record_as is not None)
        if await self.wait_mode(lambda m: m == "OFFBOARD", 2.0) is None:
            raise ProbeError("OFFBOARD not entered with a setpoint stream")
        if record_as:
            self.report["commands"][record_as].update(self._vehicle())

    async def _fly_profile(
        self, profile: Sequence[tuple[float, tuple[float, float, float]]]
    ) -> list[tuple[tuple[float, ...], tuple[float, ...]]]:
        """Stream each (duration, accel) in turn; (pos, vel) at the start and each segment end."""
        def snap() -> tuple[tuple[float, ...], tuple[float, ...]]:
            assert self.pos is not None
            return self.pos.pos_ned_m, self.pos.vel_ned_mps

        if self.pos is None:
            raise ProbeError("no LOCAL_POSITION_NED")
        marks = [snap()]
        for dur, a in profile:
            self.accel = a
            await self.sleep(dur)
            marks.append(snap())
        self.accel = (0.0, 0.0, 0.0)
        return marks


def _dedupe(modes: list[list[Any]]) -> list[list[Any]]:
    out: list[list[Any]] = []
    for m in modes:
        if not out or out[-1][1:] != m[1:]:
            out.append(m)
    return out


def _param_dict(m: Any) -> dict[str, Any]:
    raw = float(m.param_value)
    ptype = int(m.param_type)
    return {"type": ptype, "raw_hex": struct.pack("<f", raw).hex(),
            "value": _r(cmd.decode_param_value(raw, ptype), 4),
            "index": int(m.param_index), "count": int(m.param_count)}


async def probe(connect: str, label: str = "", boot_timeout_s: float = 120.0) -> dict[str, Any]:
    """Open ``connect`` (e.g. udpin:0.0.0.0:14540) and run the probe."""
    from stt_offboard.link.transport import open_transport

    link = await open_transport(connect)
    try:
        return await Probe(link, label, boot_timeout_s).run()
    finally:
        link.close()


async def probe_fake(label: str = "fake PX4 (stt_offboard.fake_px4, defaults + stt.params)",
                     **config: Any) -> dict[str, Any]:
    """Start the fake PX4 in this loop (127.0.0.1, OS port) and probe it."""
    from stt_offboard.fake_px4.autopilot import FakePx4Config
    from stt_offboard.fake_px4.server import running_fake_px4

    cfg = FakePx4Config(params=dict(PROBE_PARAMS), **config)
    async with running_fake_px4(cfg) as server:
        host, port = server.local_address
        rep = await probe(f"udpout:{host}:{port}", label)
    rep["fake_config"] = {k: v for k, v in config.items()}
    return rep


# ====================================================================== comparison

@dataclass(frozen=True, slots=True)
class Tol:
    """``|a − b| ≤ abs + rel·max(|a|, |b|)``; ``exact`` for anything that is not a float;
    ``ignore`` for fields that say nothing about fidelity (labels, free text)."""

    abs: float = 0.0
    rel: float = 0.0
    ignore: bool = False


# First match wins (fnmatch on the dotted path; list items are [i]).
TOLERANCES: tuple[tuple[str, Tol], ...] = (
    ("label", Tol(ignore=True)),
    ("note", Tol(ignore=True)),
    ("fake_config*", Tol(ignore=True)),
    ("statustext*", Tol(ignore=True)),
    ("heartbeat_timeline*", Tol(ignore=True)),
    ("reached", Tol()),
    ("boot.armable_after_heartbeat_s", Tol(abs=3.0, rel=0.2)),
    ("boot.estimator_ok_after_heartbeat_s", Tol(abs=3.0, rel=0.2)),
    ("boot.lpn_first_after_heartbeat_s", Tol(abs=3.0, rel=0.2)),
    ("rates_hz.*", Tol(abs=1.0, rel=0.15)),
    ("params.*.raw_hex", Tol()),
    ("params.*.index", Tol(ignore=True)),  # PX4 indexes ~1000 params, the fake ~33
    ("params.*.count", Tol(ignore=True)),
    ("commands.*.dt_ms", Tol(abs=30.0)),
    ("commands.*", Tol()),
    ("takeoff.*_s", Tol(abs=1.0, rel=0.2)),
    ("takeoff.height_m", Tol(abs=0.3)),
    ("accel_response.*_mps", Tol(abs=0.1)),
    ("accel_response.*_m", Tol(abs=0.15)),
    ("offboard_loss.*.reaction_s", Tol(abs=0.15)),
    ("offboard_loss.*.reentry_s", Tol(abs=0.1)),
    ("land.height_m", Tol(abs=0.5)),
    ("land.*_s", Tol(abs=1.5, rel=0.2)),
    ("land.mean_descent_mps", Tol(abs=0.1, rel=0.15)),
    ("*", Tol()),
)


def flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """Dotted paths → leaves; list items as ``path[i]``."""
    out: dict[str, Any] = {}
    if isinstance(obj, Mapping):
        for k, v in obj.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(obj, list):
        if not obj:
            out[prefix] = []
        for i, v in enumerate(obj):
            out.update(flatten(v, f"{prefix}[{i}]"))
    else:
        out[prefix] = obj
    return out


def tolerance_for(path: str) -> Tol:
    bare = path.replace("[", ".[")
    for pat, tol in TOLERANCES:
        if fnmatch.fnmatchcase(path, pat) or fnmatch.fnmatchcase(bare, pat):
            return tol
    return Tol()


def _differs(a: Any, b: Any, tol: Tol) -> bool:
    if tol.ignore:
        return False
    num = (int, float)
    if (isinstance(a, num) and isinstance(b, num) and not isinstance(a, bool)
            and not isinstance(b, bool)):
        if tol.abs == 0.0 and tol.rel == 0.0:
            return a != b
        return abs(a - b) > tol.abs + tol.rel * max(abs(a), abs(b)) + 1e-9
    return a != b


def compare(a: Mapping[str, Any], b: Mapping[str, Any]) -> list[tuple[str, Any, Any, bool, Tol]]:
    """Every field of either report: (path, a, b, differs beyond tolerance, tolerance)."""
    fa, fb = flatten(a), flatten(b)
    rows = []
    for path in sorted(set(fa) | set(fb), key=_path_key):
        tol = tolerance_for(path)
        va, vb = fa.get(path, "—"), fb.get(path, "—")
        rows.append((path, va, vb, _differs(va, vb, tol), tol))
    return rows


def _path_key(p: str) -> tuple[Any, ...]:
    order = ["probe_version", "label", "reached", "boot", "rates_hz", "params", "commands",
             "takeoff", "accel_response", "offboard_loss", "land", "heartbeat_sequence",
             "landed_state_sequence"]
    head = p.split(".")[0].split("[")[0]
    return (order.index(head) if head in order else len(order), p)


def _fmt(v: Any) -> str:
    return json.dumps(v) if not isinstance(v, str) else v


def _tol_text(t: Tol) -> str:
    if t.ignore:
        return "ignored"
    if t.abs == 0 and t.rel == 0:
        return "exact"
    parts = ([f"±{t.abs:g}"] if t.abs else []) + ([f"±{t.rel:.0%}"] if t.rel else [])
    return " ".join(parts)


def format_comparison(a: Mapping[str, Any], b: Mapping[str, Any], name_a: str = "A",
                      name_b: str = "B", only_diff: bool = False) -> tuple[str, int]:
    rows = compare(a, b)
    w = max([len(r[0]) for r in rows] + [10])
    lines = [f"{'field':<{w}}  {name_a[:28]:<28}  {name_b[:28]:<28}  tolerance"]
    n = 0
    for path, va, vb, bad, tol in rows:
        n += bad
        if only_diff and not bad:
            continue
        flag = "  <-- DIFFERS" if bad else ""
        lines.append(f"{path:<{w}}  {_fmt(va)[:28]:<28}  {_fmt(vb)[:28]:<28}  "
                     f"{_tol_text(tol)}{flag}")
    lines.append(f"{n} difference(s) beyond tolerance")
    return "\n".join(lines), n


# ====================================================================== command line

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fidelity.py", description=__doc__.split("\n\n")[0])
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--connect", metavar="ADDR", help="probe this autopilot, e.g. "
                   "udpin:0.0.0.0:14540 (PX4 SITL's onboard link)")
    g.add_argument("--fake", action="store_true", help="probe the fake PX4, in this process")
    g.add_argument("--compare", nargs=2, metavar=("A.json", "B.json"),
                   help="print two reports side by side, flag differences beyond tolerance")
    p.add_argument("-o", "--output", help="write the report here (default: stdout)")
    p.add_argument("--label", default=None, help="name of the autopilot in the report")
    p.add_argument("--speed", choices=("fast", "realtime"), default="fast",
                   help="--fake: virtual clock (default) or real time")
    p.add_argument("--boot-timeout-s", type=float, default=120.0)
    p.add_argument("--only-diff", action="store_true", help="--compare: differing rows only")
    return p


def _read_report(path: str) -> dict[str, Any]:
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise SystemExit(f"fidelity.py: {path}: cannot read: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise SystemExit(f"fidelity.py: {path}:{exc.lineno}: not JSON: {exc.msg}") from None
    if not isinstance(data, dict) or "probe_version" not in data:
        raise SystemExit(f"fidelity.py: {path}: not a fidelity report (no probe_version)")
    return data


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.compare:
        a, b = (_read_report(x) for x in args.compare)
        text, n = format_comparison(a, b, a.get("label") or args.compare[0],
                                    b.get("label") or args.compare[1], args.only_diff)
        print(text)
        return 1 if n else 0
    from stt_offboard.runtime.clock import run

    if args.fake:
        kw = {} if args.label is None else {"label": args.label}
        rep = run(probe_fake(**kw), args.speed)
    else:
        from stt_offboard.link.transport import AddressError, parse_address

        try:
            parse_address(args.connect)
        except AddressError as exc:
            print(f"fidelity.py: --connect: {exc}", file=sys.stderr)
            return 2
        rep = run(probe(args.connect, args.label or args.connect, args.boot_timeout_s),
                  "realtime")
    text = json.dumps(rep, indent=1, sort_keys=False) + "\n"
    if args.output:
        Path(args.output).write_text(text, encoding="utf-8")
        print(f"fidelity.py: report in {args.output} (reached {rep.get('reached')})",
              file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0 if rep.get("reached") == "done" else 1


if __name__ == "__main__":
    if __package__ in (None, ""):
        sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
