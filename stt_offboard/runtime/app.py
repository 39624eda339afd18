"""The companion app's asyncio shell: the only asyncio code that flies a mission.

One coroutine, :func:`fly_mission`, owns every task in one ``asyncio.TaskGroup``:

* ``link-rx``: bytes → :class:`~stt_offboard.link.protocol.MavlinkSession` → events (telemetry
  state, obstacle table, command results, logged events);
* ``control``: the 50 Hz loop, deadline-scheduled on the loop's monotonic clock (tick k at
  t₀ + k·dt, no drift; a late tick is counted and the schedule skips ahead, never bursts). Per
  tick: read the state, ask the pure :class:`~stt_offboard.supervisor.Supervisor`, carry out
  its actions, and, while it streams, send exactly ONE acceleration setpoint computed by the
  :class:`~stt_offboard.runtime.controller.MissionController` in this same tick; log the row;
* ``housekeeping``: our HEARTBEAT, command retries and timeouts (``session.tick``), the
  NAMED_VALUE_FLOAT telemetry for the GCS and the status line.

Nothing is fire-and-forget. If any task fails, the group cancels the others, and the ``finally``
path commands the vehicle (hold or land per the supervisor's crash rule), waits a bounded time
for the HEARTBEAT to confirm, then closes the flight log with a summary. Setpoints only ever
leave from the control task, so a stalled or dead app lets PX4's offboard-loss failsafe
(COM_OF_LOSS_T → COM_OBL_RC_ACT) take over: nothing resends our last setpoint.

The clock is the event loop's (``loop.time()``): real monotonic time, or the virtual clock of
:mod:`stt_offboard.runtime.clock` (``--speed fast``), so the same code runs in CI at many times
real time against the fake PX4 over real UDP.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import gc
import json
import logging
import math
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stt_offboard.core.types import ObstacleSet
from stt_offboard.flightlog.writer import FlightLogWriter
from stt_offboard.link import px4_modes
from stt_offboard.link.codec import warm_up_batch_kernel
from stt_offboard.link.events import (
    CommandAckEvent,
    CommandResult,
    Heartbeat,
    LinkLost,
    LinkRegained,
    ObstacleReport,
    ParamResult,
    StatusText,
    VehicleDiscovered,
)
from stt_offboard.link.obstacles import ObstacleConfig
from stt_offboard.link.protocol import MavlinkSession, SessionConfig
from stt_offboard.link.setpoints import accel_setpoint
from stt_offboard.link.signing import SigningConfig
from stt_offboard.link.state import ObstacleTable, TelemetryState
from stt_offboard.link.transport import open_transport
from stt_offboard.mission.loader import LoadedMission
from stt_offboard.runtime.controller import ControlTick, MissionController, StreamKind, _norm
from stt_offboard.runtime.stats import LoopStats
from stt_offboard.supervisor import (
    Command,
    Finish,
    Notify,
    Observation,
    Outcome,
    StartLeg,
    State,
    Stream,
    Supervisor,
    TickHealth,
)

log = logging.getLogger("stt_offboard.app")

MSG_LOCAL_POSITION_NED = 32
POSE_RATE_HZ = 50.0
HOUSEKEEPING_HZ = 10.0
NAMED_VALUE_HZ = 5.0
CONFIRM_ON_EXIT_S = 5.0

TICK_COLUMNS: tuple[str, ...] = (
    "t_s", "mission_t_s", "state", "leg", "stream", "pos_n_m", "pos_e_m", "pos_d_m",
    "vel_n_mps", "vel_e_mps", "vel_d_mps", "centre_n_m", "centre_e_m", "centre_d_m",
    "radius_m", "clearance_m", "certificate_ok", "tube_exit_m", "e1", "e2_max",
    "accel_n_mps2", "accel_e_mps2", "accel_d_mps2", "guard_active", "obstacles",
    "period_ms", "pose_age_ms", "link_age_ms", "tick_us", "pose_boot_ms", "yaw_rad",
    "estimator_flags",
    "obs0_n_m", "obs0_e_m", "obs0_d_m", "obs0_r_m", "obs1_n_m", "obs1_e_m", "obs1_d_m",
    "obs1_r_m", "obs2_n_m", "obs2_e_m", "obs2_d_m", "obs2_r_m",
)
STATE_CODES = {s: i for i, s in enumerate(State)}
STREAM_CODES: dict[StreamKind, int] = {"none": 0, "hold_here": 1, "transit": 2, "leg": 3}
# _log_row writes TICK_COLUMNS positionally: the tube/funnel/setpoint cells (centre_n_m …
# obstacles) and the nearest-obstacle cells (obs0_n_m …) are empty on ticks that fly nothing.
_NO_TICK_COLS = (math.nan,) * (TICK_COLUMNS.index("period_ms") - TICK_COLUMNS.index("centre_n_m"))
_NO_NEAREST_COLS = (math.nan,) * (len(TICK_COLUMNS) - TICK_COLUMNS.index("obs0_n_m"))


# Datagrams per session call in the receive task (well under 1 ms of decoding on the batch
# path, docs/link.md), the most a burst can delay a control tick by.
RX_BATCH = 256
# UDP links are read at most this often by the receive task (UdpTransport.read_interval_s),
# and once more by every control tick just before it reads the state: at 15,000 datagrams/s a
# read per wake-up was a few datagrams each, and the Python per wake-up and per small batch was
# most of the app's CPU (docs/benchmark.md). Events, commands' results and obstacle reports
# wait at most this long; the pose a tick uses never waits (the tick reads it).
UDP_READ_INTERVAL_S = 0.004


@dataclass(frozen=True, slots=True)
class AppOptions:
    connect: str | None = None  # None: the mission's connection.address
    log_root: Path | None = None  # None: the mission's log.dir
    status_line: bool | None = None  # None: when stderr is a TTY
    install_signal_handlers: bool = True
    quiet: bool = False  # no progress lines on stderr (``--json`` runs keep them: stderr)
    obstacle_connect: str | None = None  # None: obstacles.mavlink.connection.address
    # UTC wall time for the MAVLink signing clock; None: time.time() once at start (the only
    # wall-clock read; everything else runs on the monotonic loop clock)
    signing_unix_time_s: float | None = None


@dataclass(slots=True)
class _Run:
    """Mutable state shared by the tasks of one run (owned by fly_mission)."""

    mission: LoadedMission
    session: MavlinkSession
    controller: MissionController
    supervisor: Supervisor
    logw: FlightLogWriter
    table: ObstacleTable
    stats: LoopStats = field(default_factory=LoopStats)
    stream: StreamKind = "none"
    leg_index: int = 0
    ops: dict[int, str] = field(default_factory=dict)
    params: dict[str, float] = field(default_factory=dict)
    params_pending: set[str] = field(default_factory=set)
    params_ok: bool | None = None
    param_problems: tuple[str, ...] = ()
    signal_name: str | None = None
    crashed: str | None = None
    finished: Outcome | None = None
    last_tick: ControlTick | None = None
    min_clearance_m: float = math.inf
    collisions: int = 0
    in_collision: bool = False
    tube_exits: int = 0
    in_tube_exit: bool = False
    certificate_violations: int = 0
    leg_results: list[dict[str, Any]] = field(default_factory=list)
    last_mode: str = ""
    send: Callable[[bytes], None] = lambda b: None
    link: Any = None  # the autopilot link's transport (its drop counters go to the summary)
    obs_link: Any = None  # the separate obstacle link's transport, if any
    transit_done: bool = False
    kernels_warm: bool = False
    status_text: str = ""
    # the separate obstacle link (obstacles.mavlink.connection), if the mission has one
    obs_session: MavlinkSession | None = None
    obs_send: Callable[[bytes], None] = lambda b: None
    obstacles_ignored_autopilot_link: int = 0  # balls/removals reported on the autopilot link
    signing_clock: tuple[float, float] | None = None  # (UTC s, loop s) at start, if signing


def _session_config(m: LoadedMission, signing: SigningConfig | None = None,
                    obstacle_link: bool = False) -> SessionConfig:
    """The autopilot link's session, or (``obstacle_link``) the separate obstacle link's: same
    identity and source filter; nothing but its obstacle reports is used."""
    c = m.mission.connection
    sources = None
    if m.mission.obstacles.mavlink.sources is not None:
        sources = frozenset((int(s), int(k)) for s, k in m.mission.obstacles.mavlink.sources)
    return SessionConfig(src_system=c.sysid, src_component=c.compid,
                         target_system=c.autopilot_sysid, target_component=c.autopilot_compid,
                         obstacles=ObstacleConfig(), obstacle_sources=sources, signing=signing,
                         answer_timesync=not obstacle_link)


def _signing_at(cfg: SigningConfig | None, unix_time_s: float) -> SigningConfig | None:
    return None if cfg is None else dataclasses.replace(cfg, initial_unix_time_s=unix_time_s)


def _vec(t: tuple[float, float, float] | None) -> np.ndarray:
    return np.full(3, np.nan) if t is None else np.asarray(t, dtype=np.float64)


class App:
    """One mission run. Construct, then ``await app.run()``; see the module docstring."""

    def __init__(self, mission: LoadedMission, options: AppOptions | None = None) -> None:
        self.mission = mission
        self.options = options or AppOptions()
        self.run_state: _Run | None = None
        self.result: dict[str, Any] | None = None
        self.log_dir: Path | None = None

    # ================================================================ entry
    async def run(self) -> dict[str, Any]:
        m = self.mission
        loop = asyncio.get_running_loop()
        address = self.options.connect or m.mission.connection.address
        log_root = self.options.log_root or Path(m.mission.log.dir)
        wall_s = self.options.signing_unix_time_s
        if wall_s is None and (m.autopilot_signing or m.obstacle_signing) is not None:
            wall_s = time.time()  # once: the signing clock's start (docs/security.md)
        session = MavlinkSession(_session_config(m, _signing_at(m.autopilot_signing,
                                                                wall_s or 0.0)))
        controller = MissionController(m)
        supervisor = Supervisor(m.mission)
        text = _mission_text(m.source)
        logw = FlightLogWriter.create(log_root, m.mission.name, TICK_COLUMNS, text)
        self.log_dir = logw.path
        run = _Run(mission=m, session=session, controller=controller, supervisor=supervisor,
                   logw=logw, table=ObstacleTable(dim=3))
        self.run_state = run
        if wall_s is not None:
            run.signing_clock = (wall_s, loop.time())
        logw.event(loop.time(), "start", mission=m.mission.name, connect=address,
                   speed=getattr(loop, "speed_name", "realtime"))
        self._warm_up(run)
        link = await open_transport(address, udp_read_interval_s=UDP_READ_INTERVAL_S)
        run.send = link.send
        run.link = link
        obs_link: Any = None
        obs_conn = m.mission.obstacles.mavlink.connection
        if obs_conn is not None:
            try:
                obs_link = await open_transport(self.options.obstacle_connect
                                                or obs_conn.address,
                                                udp_read_interval_s=UDP_READ_INTERVAL_S)
            except BaseException:
                link.close()
                raise
            run.obs_session = MavlinkSession(_session_config(
                m, _signing_at(m.obstacle_signing, wall_s or 0.0), obstacle_link=True))
            run.obs_send = obs_link.send
            run.obs_link = obs_link
            logw.event(loop.time(), "obstacle_link", connect=self.options.obstacle_connect
                       or obs_conn.address, signed=m.obstacle_signing is not None)
        self._install_signals(run)
        try:
            try:
                async with asyncio.TaskGroup() as tg:
                    tg.create_task(self._rx_task(run, link), name="link-rx")
                    if obs_link is not None and run.obs_session is not None:
                        tg.create_task(self._rx_task(run, obs_link, run.obs_session),
                                       name="obstacle-rx")
                    tg.create_task(self._control_task(run), name="control")
                    tg.create_task(self._housekeeping_task(run), name="housekeeping")
            except* _Finished:
                pass
            except* Exception as eg:  # a task crashed: command the vehicle, then report
                exc = eg.exceptions[0]
                run.crashed = f"{type(exc).__name__}: {exc}"
                log.error("task failed: %s", run.crashed, exc_info=exc)
                logw.event(loop.time(), "crash", error=run.crashed)
                await self._command_on_crash(run, link)
        finally:
            self._remove_signals()
            self.result = self._summary(run)
            logw.summary(self.result)
            logw.close()
            link.close()
            if obs_link is not None:
                obs_link.close()
        return self.result

    def _warm_up(self, run: _Run) -> None:
        """Compile or load every kernel before the link opens (blocking, on purpose: nothing
        flies yet); the supervisor's arm gate reads ``kernels_warm``."""
        from stt_offboard.core.flight_stack import warm_up

        quiet = self.options.quiet
        if not quiet:
            print("stt-offboard: preparing flight kernels (compiled on the first run, then "
                  "loaded from numba's cache)...", file=sys.stderr, flush=True)
        report = warm_up(run.mission.profile, clock=time.perf_counter)
        t_link = time.perf_counter()
        warm_up_batch_kernel()  # the receive path's batch classifier (link/codec.py)
        link_s = time.perf_counter() - t_link
        run.kernels_warm = True
        # Everything allocated so far (modules, kernels, the mission) lives for the whole run:
        # move it out of the collector's generations so a full collection in flight does not
        # walk it (a tick-time tail otherwise).
        gc.collect()
        gc.freeze()
        seconds = None if report.seconds is None else report.seconds + link_s
        run.logw.event(asyncio.get_running_loop().time(), "kernels", compiled=report.compiled,
                       loaded=report.loaded, seconds=seconds)
        if not quiet:
            how = (f"compiled {report.compiled}" if report.compiled else
                   f"loaded {report.loaded} from the cache")
            print(f"stt-offboard: kernels ready ({how}, {seconds or 0.0:.1f} s)",
                  file=sys.stderr, flush=True)

    # ================================================================ tasks
    async def _rx_task(self, run: _Run, link: Any, session: MavlinkSession | None = None
                       ) -> None:
        """Feed the link's input to its session. Datagrams: everything queued per wake-up,
        in batches of ``RX_BATCH`` (one session call each, stamped by the transport with the
        batch's receive time), yielding to the loop between batches so a 1,000-datagram
        obstacle burst cannot hold a control tick back by more than one batch
        (docs/benchmark.md, "Companion app runtime"). ``session``: the obstacle link's (only
        its obstacle reports are used); default the autopilot's."""
        loop = asyncio.get_running_loop()
        take = getattr(link, "take_datagrams", None) if getattr(link, "datagram", False) \
            else None
        if take is None:  # a byte stream (TCP, serial)
            own = session or run.session
            while True:
                chunk = await link.recv()
                now = loop.time()
                own.receive_data(chunk, now, datagram=getattr(link, "datagram", False))
                self._dispatch_rx(run, link, own, session is not None, now)
        while True:
            await link.wait_data()
            more = self._take_rx(run, link, session)
            while more:
                await asyncio.sleep(0)  # more queued: yield (a due tick runs first)
                more = self._take_rx(run, link, session)

    def _take_rx(self, run: _Run, link: Any, session: MavlinkSession | None) -> bool:
        """One batch of queued datagrams through the session and its events; True when more
        are queued. ``session``: as ``_rx_task``."""
        got = link.take_datagrams(RX_BATCH)
        if got is None:
            return False
        t_s, batch = got
        own = session or run.session
        own.receive_datagrams(batch, t_s)
        self._dispatch_rx(run, link, own, session is not None, t_s)
        return link.oldest_t_s() is not None

    def _drain_rx(self, run: _Run) -> None:
        """Before a tick reads the state: read every datagram link now and take everything
        it holds (so the pose and obstacles the tick uses are the newest received)."""
        for link, session in ((run.link, None), (run.obs_link, run.obs_session)):
            read_now = getattr(link, "read_now", None)
            if read_now is None:
                continue
            read_now()
            while self._take_rx(run, link, session):
                pass

    def _dispatch_rx(self, run: _Run, link: Any, session: MavlinkSession, obstacle_link: bool,
                     now: float) -> None:
        out = session.data_to_send()
        if out:
            link.send(out)
        for ev in session.events():
            if obstacle_link:
                if isinstance(ev, ObstacleReport):
                    self._on_obstacles(run, ev)
            else:
                self._on_event(run, ev, now)

    def _on_event(self, run: _Run, ev: Any, now: float) -> None:
        logw = run.logw
        if isinstance(ev, ObstacleReport):
            if run.obs_session is not None:  # obstacles have their own link: not from here
                run.obstacles_ignored_autopilot_link += len(ev.balls) + len(ev.removed_ids)
            else:
                self._on_obstacles(run, ev)
            return
        if isinstance(ev, Heartbeat):
            mode = str(ev.mode) if ev.custom_mode_enabled else "?"
            if mode != run.last_mode:
                logw.event(now, "mode", mode=mode, armed=ev.armed)
                run.last_mode = mode
            return
        if isinstance(ev, CommandResult):
            name = run.ops.pop(ev.op_id, None)
            logw.event(now, "command_result", name=name, command=ev.command,
                       outcome=ev.outcome.value, result=None if ev.result is None
                       else int(ev.result), attempts=ev.attempts, detail=ev.detail)
            if name is not None and name != "setup":
                self._supervise(run, now, lambda: run.supervisor.on_command_result(
                    name, ev.ok, ev.detail or ev.outcome.value, now))
            return
        if isinstance(ev, ParamResult):
            run.ops.pop(ev.op_id, None)
            self._on_param(run, ev, now)
            return
        if isinstance(ev, CommandAckEvent):
            logw.event(now, "ack", command=ev.command, result=int(ev.result),
                       progress=ev.progress)
        elif isinstance(ev, StatusText):
            logw.event(now, "statustext", severity=ev.severity, text=ev.text)
        elif isinstance(ev, LinkLost | LinkRegained | VehicleDiscovered):
            logw.event(now, type(ev).__name__)

    def _on_obstacles(self, run: _Run, ev: ObstacleReport) -> None:
        kinds = run.mission.mission.obstacles.mavlink
        if kinds.enabled and ev.source in kinds.kinds:
            run.table.apply(ev)

    def _on_param(self, run: _Run, ev: ParamResult, now: float) -> None:
        expected = run.mission.mission.expected_params
        if ev.name not in run.params_pending:
            return
        run.params_pending.discard(ev.name)
        run.logw.event(now, "param", name=ev.name, value=ev.value, outcome=ev.outcome.value)
        problems = list(run.param_problems)
        if ev.name in expected.values:
            want = expected.values[ev.name]
            if not ev.ok or ev.value is None:
                problems.append(f"{ev.name}: could not be read ({ev.outcome.value})")
            elif not math.isclose(ev.value, want, rel_tol=1e-6, abs_tol=1e-6):
                problems.append(f"{ev.name} = {ev.value:g}, the mission expects {want:g}")
        elif not ev.ok:  # MIS_TAKEOFF_ALT write
            problems.append(f"{ev.name}: write failed ({ev.outcome.value})")
        run.param_problems = tuple(problems)
        if not run.params_pending:
            refuse = expected.on_mismatch == "refuse"
            run.params_ok = not (problems and refuse)
            for p in problems:
                log.warning("parameter check: %s", p)

    def _start_params(self, run: _Run, now: float) -> None:
        """Read the parameters the mission expects and set the takeoff height (PREFLIGHT)."""
        s = run.session
        for name in run.mission.mission.expected_params.values:
            run.params_pending.add(name)
            run.ops[s.param_read(name, now)] = "param"
        run.params_pending.add("MIS_TAKEOFF_ALT")
        run.ops[s.param_set("MIS_TAKEOFF_ALT", run.mission.mission.takeoff.altitude_m,
                            now)] = "param"
        run.ops[s.set_message_interval(MSG_LOCAL_POSITION_NED, POSE_RATE_HZ, now)] = "setup"
        run.send(s.data_to_send())

    async def _control_task(self, run: _Run) -> None:
        loop = asyncio.get_running_loop()
        dt = 1.0 / run.mission.mission.control_rate_hz
        t0 = loop.time()
        k = 0
        params_started = False
        while True:
            target = t0 + k * dt
            delay = target - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
            now = loop.time()
            late = now - target
            if late > dt:  # a stall: skip the missed slots, one overrun for each
                missed = int(late // dt)  # (a 500 ms stall is 25 ticks nothing was sent)
                k += missed
                run.stats.overrun(missed)
            k += 1
            self._drain_rx(run)
            if not params_started and run.session.vehicle_known:
                self._start_params(run, now)
                params_started = True
            self._tick(run, now)
            if run.finished is not None:
                raise _Finished

    def _tick(self, run: _Run, now: float) -> None:
        """One control tick: state → supervisor → actions → at most one setpoint → log.

        ``tick_us`` spans from before the telemetry state is read to after the setpoint's
        ``sendto`` returned (flight stack, supervisor, encoding; not the log row after it):
        the state-read-to-setpoint-sent latency tools/bench_fly.py reports."""
        c0 = time.perf_counter()
        s = run.session.state
        table_age = self._obstacle_age(run, now)
        mav_obs = run.table.snapshot(now, run.mission.mission.obstacles.report_max_age_s)
        pos = _vec(s.pos_ned_m)
        vel = _vec(s.vel_ned_mps)
        pose_age = math.inf if s.position_t_s is None else now - s.position_t_s
        ctick: ControlTick | None = None
        sent = False
        if run.stream != "none" and s.pos_ned_m is not None and np.isfinite(pos).all():
            ctick = run.controller.step(now, pos, vel, mav_obs, measure=False)
        obs = self._observation(run, now, s, ctick, pose_age, table_age)
        self._supervise(run, now, lambda: run.supervisor.step(obs))
        # Exactly one setpoint per tick, from this loop, while the supervisor streams.
        if run.stream != "none" and ctick is not None and run.controller.kind == run.stream:
            accel = ctick.accel_ned_mps2
            if np.isfinite(accel).all():
                run.send(run.session.encode_setpoint(accel_setpoint(now, tuple(accel))))
                sent = True
        tick_us = (time.perf_counter() - c0) * 1e6
        if ctick is not None:  # after the setpoint left: the clearance is for log and summary
            ctick = run.last_tick = run.controller.measure(ctick, pos)
        run.stats.tick(now, tick_us, pose_age, sent)
        self._account(run, ctick)
        self._log_row(run, now, s, pos, vel, ctick, pose_age, tick_us)

    def _obstacle_age(self, run: _Run, now: float) -> float | None:
        return run.table.oldest_age_s(now)

    def _observation(self, run: _Run, now: float, s: TelemetryState, ctick: ControlTick | None,
                     pose_age: float, obstacle_age: float | None) -> Observation:
        sup = run.supervisor
        leg = sup.leg_index
        pos = s.pos_ned_m
        inside_start = pos is not None and run.controller.inside_ball(pos, "start", leg)
        inside_target = pos is not None and run.controller.inside_ball(pos, "target", leg)
        if run.stream == "transit" and inside_start:
            run.transit_done = True
        health = None
        if ctick is not None:
            health = TickHealth(certificate_ok=bool(ctick.stack.sample.certificate.ok),
                                tube_exit_m=ctick.tube_exit_m,
                                outside_geofence_m=ctick.outside_geofence_m,
                                pose_age_s=pose_age)
        return Observation(now_s=now, telemetry=s, kernels_warm=run.kernels_warm,
                           mission_valid=True, params_ok=run.params_ok,
                           param_problems=run.param_problems, inside_start=inside_start,
                           inside_target=inside_target, transit_done=run.transit_done,
                           tick=health, obstacle_age_s=obstacle_age,
                           loop_overruns_in_row=run.stats.overruns_in_row,
                           signal=run.signal_name, crashed=run.crashed)

    def _supervise(self, run: _Run, now: float, call: Callable[[], list[Any]]) -> None:
        """Ask the supervisor (``call``), log its state change / failsafe, do its actions."""
        sup = run.supervisor
        before, failsafe_before = sup.state, sup.failsafe
        actions = call()
        if sup.state is not before:
            run.logw.event(now, "state", state=sup.state.name, previous=before.name)
        if sup.failsafe is not None and failsafe_before is None:
            run.logw.event(now, "failsafe", trigger=sup.failsafe, state=before.name)
        self._apply(run, actions, now)

    def _apply(self, run: _Run, actions: list[Any], now: float) -> None:
        for a in actions:
            if isinstance(a, Stream):
                self._set_stream(run, a.kind, now)
            elif isinstance(a, Command):
                self._command(run, a.name, now)
            elif isinstance(a, StartLeg):
                run.leg_index = a.index
                run.transit_done = False
                pos = run.session.state.pos_ned_m
                run.controller.begin("leg", now, _vec(pos), leg_index=a.index, leg_t0_s=a.t0_s)
                run.stream = "leg"
                run.logw.event(now, "leg_start", index=a.index, t0_s=a.t0_s)
            elif isinstance(a, Notify):
                self._notify(run, a.severity, a.text, now)
            elif isinstance(a, Finish):
                run.finished = a.outcome
                run.logw.event(now, "finish", **_outcome_dict(a.outcome))

    def _set_stream(self, run: _Run, kind: StreamKind, now: float) -> None:
        if kind == run.stream:
            return
        run.logw.event(now, "stream", stream=kind)
        run.stream = kind
        if kind == "none":
            run.controller.begin("none", now, np.zeros(3))
            return
        pos = run.session.state.pos_ned_m
        if pos is None:
            run.stream = "none"
            return
        leg = run.supervisor.leg_index
        if kind == "leg":
            run.controller.begin("leg", now, _vec(pos), leg_index=leg,
                                 leg_t0_s=run.supervisor.leg_t0_s)
        else:
            run.controller.begin(kind, now, _vec(pos), leg_index=leg)

    def _command(self, run: _Run, name: str, now: float) -> None:
        s = run.session
        if not s.vehicle_known:
            self._supervise(run, now, lambda: run.supervisor.on_command_result(
                name, False, "no vehicle", now))
            return
        if name == "arm":
            op = s.arm(now)
        elif name == "disarm":
            op = s.disarm(now)
        elif name == "takeoff":
            op = s.takeoff(now)
        elif name == "offboard":
            op = s.set_mode(px4_modes.OFFBOARD, now)
        elif name == "hold":
            op = s.set_mode(px4_modes.AUTO_LOITER, now)
        elif name == "land":
            op = s.land(now)
        elif name == "rtl":
            op = s.set_mode(px4_modes.AUTO_RTL, now)
        else:
            raise ValueError(f"supervisor asked for an unknown command {name!r}")
        run.ops[op] = name
        run.logw.event(now, "command", name=name)
        run.send(s.data_to_send())

    def _notify(self, run: _Run, severity: int, text: str, now: float) -> None:
        run.logw.event(now, "notify", severity=severity, text=text)
        run.status_text = text
        if not self._status_line_on():
            print(f"stt-offboard: {text}", file=sys.stderr, flush=True)
        if run.session.vehicle_known:
            run.send(run.session.statustext(severity, f"STT: {text}"))

    async def _housekeeping_task(self, run: _Run) -> None:
        loop = asyncio.get_running_loop()
        period = 1.0 / HOUSEKEEPING_HZ
        k = 0
        while True:
            now = loop.time()
            if run.signing_clock is not None:  # keep signing timestamps near UTC (monotonic)
                utc_s = run.signing_clock[0] + (now - run.signing_clock[1])
                run.session.codec.advance_signing_clock(utc_s)
                if run.obs_session is not None:
                    run.obs_session.codec.advance_signing_clock(utc_s)
            run.send(run.session.tick(now))
            if run.obs_session is not None:  # our HEARTBEAT there too (a udpin peer learns us)
                run.obs_send(run.obs_session.tick(now))
            if k % round(HOUSEKEEPING_HZ / NAMED_VALUE_HZ) == 0 and run.session.vehicle_known:
                self._named_values(run, now)
            if k % 5 == 0 and self._status_line_on():
                print("\r" + self._status(run, now).ljust(100), end="", file=sys.stderr,
                      flush=True)
            k += 1
            await asyncio.sleep(period)

    def _named_values(self, run: _Run, now: float) -> None:
        ct = run.last_tick
        if ct is None or run.stream == "none":
            return
        s = run.session
        data = (s.named_value_float("stt_rho", ct.stack.sample.radius_m, now)
                + s.named_value_float("stt_clear", min(ct.clearance_m, 1e6), now)
                + s.named_value_float("stt_t", ct.mission_t_s, now))
        run.send(data)

    def _status(self, run: _Run, now: float) -> str:
        sup = run.supervisor
        ct = run.last_tick
        t = f"{ct.mission_t_s:5.1f}" if ct is not None else "  -  "
        tc = ""
        if run.stream == "leg":
            tc = f"/{run.mission.legs_ned[sup.leg_index].task.t_c_s:.0f}"
        rho = f"{ct.stack.sample.radius_m:.2f}" if ct is not None else "-"
        clear = f"{ct.clearance_m:.2f}" if ct is not None and math.isfinite(ct.clearance_m) \
            else "-"
        hb = run.session.state.heartbeat_t_s
        link_age = f"{now - hb:.1f}s" if hb is not None else "-"
        return (f"[{sup.state.name:<14}] t {t}{tc} s  ρ {rho} m  clear {clear} m  "
                f"{run.stats.rate_hz():5.1f} Hz  link {link_age}")

    def _status_line_on(self) -> bool:
        if self.options.status_line is not None:
            return self.options.status_line
        return sys.stderr.isatty()

    # ================================================================ accounting and log
    def _account(self, run: _Run, ct: ControlTick | None) -> None:
        if ct is None or ct.kind != "leg":
            return
        self._account_leg(run, ct)
        c = ct.clearance_m
        run.min_clearance_m = min(run.min_clearance_m, c)
        hit = c <= 0.0
        if hit and not run.in_collision:
            run.collisions += 1
        run.in_collision = hit
        out = ct.tube_exit_m > 0.0
        if out and not run.in_tube_exit:
            run.tube_exits += 1
        run.in_tube_exit = out
        if not ct.stack.sample.certificate.ok:
            run.certificate_violations += 1

    def _account_leg(self, run: _Run, ct: ControlTick) -> None:
        """Per-leg outcome: inside T at t_c (Definition 2.1), first time inside T."""
        i = ct.leg_index
        leg = run.mission.legs_ned[i]
        if not run.leg_results or run.leg_results[-1]["index"] != i:
            run.leg_results.append({"index": i, "name": leg.name, "t_c_s": leg.task.t_c_s,
                                    "reached": False, "t_reach_s": None,
                                    "distance_at_t_c_m": None})
        r = run.leg_results[-1]
        pos = run.session.state.pos_ned_m
        if pos is None:
            return
        d = _norm(np.asarray(pos[: run.mission.dim]) - np.asarray(leg.task.target_m))
        inside = d <= leg.task.target_radius_m
        if inside and r["t_reach_s"] is None:
            r["t_reach_s"] = round(ct.mission_t_s, 3)
        if r["distance_at_t_c_m"] is None and ct.mission_t_s >= leg.task.t_c_s:
            r["distance_at_t_c_m"] = round(d, 3)
            r["reached"] = inside

    def _log_row(self, run: _Run, now: float, s: TelemetryState, pos: np.ndarray,
                 vel: np.ndarray, ct: ControlTick | None, pose_age: float,
                 tick_us: float) -> None:
        """The tick's row, built straight in ``TICK_COLUMNS`` order (no per-tick dict)."""
        nan = math.nan
        link_age = nan if s.heartbeat_t_s is None else (now - s.heartbeat_t_s) * 1e3
        # PX4's own stamp of the pose used (time_boot_ms), beside our receive clock: the
        # autopilot's clock rate against ours (SITL behind real time, sitl/README.md)
        boot_ms = float(s.position_time_boot_ms) if s.pos_ned_m is not None else nan
        yaw = nan if s.yaw_rad is None else s.yaw_rad
        loop = (run.stats.last_period_ms, pose_age * 1e3, link_age, tick_us, boot_ms, yaw,
                float(int(s.estimator_flags)))
        state = STATE_CODES[run.supervisor.state]
        stream = STREAM_CODES[run.stream]
        if ct is None:
            run.logw.tick_values((now, nan, state, -1, stream, *pos, *vel, *_NO_TICK_COLS,
                                  *loop, *_NO_NEAREST_COLS))
            return
        st = ct.stack
        sample = st.sample
        c = sample.centre_m
        centre = (c[0], c[1], c[2] if c.shape[0] > 2 else nan)
        a = ct.accel_ned_mps2
        clearance = ct.clearance_m if math.isfinite(ct.clearance_m) else nan
        run.logw.tick_values((
            now, ct.mission_t_s, state, ct.leg_index if ct.kind == "leg" else -1, stream,
            *pos, *vel, *centre, sample.radius_m, clearance, float(sample.certificate.ok),
            ct.tube_exit_m, st.funnel.e1, st.funnel.e2_max, a[0], a[1], a[2],
            float(st.guard_active), float(ct.obstacles.count), *loop, *ct.nearest.flat))

    def _summary(self, run: _Run) -> dict[str, Any]:
        out = run.finished
        s = run.session.state
        st = run.stats
        result: dict[str, Any] = {
            "success": bool(out is not None and out.success and run.collisions == 0
                            and run.crashed is None),
            "mission": run.mission.mission.name,
            "reached": bool(run.leg_results) and len(run.leg_results) == len(
                run.mission.legs_ned) and all(r["reached"] for r in run.leg_results),
            "t_reach_s": run.leg_results[-1]["t_reach_s"] if run.leg_results else None,
            "legs": run.leg_results,
            "min_clearance_m": None if not math.isfinite(run.min_clearance_m)
            else round(run.min_clearance_m, 4),
            "collisions": run.collisions,
            "tube_exits": run.tube_exits,
            "certificate_violations": run.certificate_violations,
            "failsafe": None if out is None else out.failsafe,
            "reason": "crash: " + run.crashed if run.crashed else (
                "not finished" if out is None else out.reason),
            "final_mode": str(s.mode) if s.mode is not None else None,
            "armed": s.armed,
            "landed": bool(not s.armed or int(s.landed_state) == 1),
            "loop_hz": round(st.rate_hz(), 3),
            "jitter_p99_ms": round(st.jitter_p99_ms(), 3),
            "overruns": st.overruns,
            "tick_us_mean": round(st.tick_us_mean(), 1),
            "tick_us_p99": round(st.tick_us_p99(), 1),
            "pose_age_p99_ms": round(st.pose_age_p99_ms(), 2),
            "setpoints_sent": st.setpoints,
            "codec": dataclasses.asdict(run.session.codec.counters)
            if dataclasses.is_dataclass(run.session.codec.counters) else None,
            "rx_ignored": run.session.stats.rx_ignored,
            "obstacles_rejected": run.session.stats.obstacles_rejected,
            "drops": _drops(run.session, run.link),
            "rx_reads": _rx_reads(run.link),
            "log": str(run.logw.path),
        }
        o = run.obs_session
        if o is not None:  # keys only with a separate obstacle link (results stay comparable)
            result["obstacle_link"] = {
                "codec": dataclasses.asdict(o.codec.counters),
                "rx_ignored": o.stats.rx_ignored,
                "obstacles_rejected": o.stats.obstacles_rejected,
                "ignored_on_autopilot_link": run.obstacles_ignored_autopilot_link,
            }
        return result

    # ================================================================ exits
    def _install_signals(self, run: _Run) -> None:
        if not self.options.install_signal_handlers:
            return
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.add_signal_handler(sig, self._on_signal, run, sig.name)

    def _remove_signals(self) -> None:
        if not self.options.install_signal_handlers:
            return
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.remove_signal_handler(sig)

    def _on_signal(self, run: _Run, name: str) -> None:
        if run.signal_name is None:
            run.signal_name = name
            run.logw.event(asyncio.get_running_loop().time(), "signal", name=name)

    def request_stop(self, name: str = "SIGINT") -> None:
        """Same as a signal (for tests and embedding)."""
        if self.run_state is not None:
            self._on_signal(self.run_state, name)

    async def _command_on_crash(self, run: _Run, link: Any) -> None:
        """A task died: stop streaming (nothing sends setpoints any more), command the
        supervisor's crash action if the vehicle is airborne, and wait (bounded) for it."""
        loop = asyncio.get_running_loop()
        s = run.session
        run.stream = "none"
        if not (s.vehicle_known and s.state.armed):
            return
        action = run.supervisor.config.crash_action
        self._command(run, action, loop.time())
        want = px4_modes.AUTO_LAND if action == "land" else (
            px4_modes.AUTO_RTL if action == "rtl" else px4_modes.AUTO_LOITER)
        deadline = loop.time() + CONFIRM_ON_EXIT_S
        rx_task = loop.create_task(self._drain(run, link))
        try:
            while loop.time() < deadline:
                run.send(s.tick(loop.time()))
                if s.state.mode == want or not s.state.armed:
                    break
                await asyncio.sleep(0.05)
        finally:
            rx_task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await rx_task
        run.logw.event(loop.time(), "crash_action", action=action,
                       confirmed=s.state.mode == want or not s.state.armed)

    async def _drain(self, run: _Run, link: Any) -> None:
        loop = asyncio.get_running_loop()
        datagram = getattr(link, "datagram", False)
        while True:
            chunk = await link.recv()
            run.session.receive_data(chunk, loop.time(), datagram=datagram)
            for ev in run.session.events():
                if isinstance(ev, Heartbeat | CommandResult):
                    run.logw.event(loop.time(), type(ev).__name__)


def _rx_reads(link: Any) -> dict[str, int] | None:
    """The autopilot link's socket reads: datagrams / wake-ups is how much each event-loop
    wake-up had to work with (the receive path's per-wake-up cost is paid that often)."""
    stats = getattr(link, "stats", None)
    if stats is None or not hasattr(stats, "rx_wakeups"):
        return None
    return {"wakeups": int(stats.rx_wakeups), "chunks": int(stats.rx_chunks)}


def _drops(session: MavlinkSession, link: Any) -> dict[str, int | None]:
    """Every counter that drops received input, in one place of the summary: the transport's
    (queue overflow, kernel), the codec's (bad bytes, pre-filtered ids), the session's (not
    from the target, echoes, no handler, obstacles) and the tracker's (implausible or
    out-of-order poses). ``total`` sums them all but the kernel's and the two signing
    rejects, which are a part of ``codec_bad`` (docs/faults.md, Hostile input)."""
    c, st, tr = session.codec.counters, session.stats, session.tracker
    stats = getattr(link, "stats", None)
    kernel = getattr(link, "kernel_drops", None)
    out: dict[str, int | None] = {
        "transport_queue": getattr(stats, "rx_dropped", 0),
        "transport_truncated": getattr(stats, "rx_truncated", 0),
        "codec_bad": c.rx_bad, "codec_filtered": c.rx_filtered,
        "rejected_signature": c.rx_rejected_signature,
        "rejected_unsigned": c.rx_rejected_unsigned,
        "not_from_target": st.rx_ignored, "echo": st.rx_echo, "unhandled": st.rx_unhandled,
        "obstacles_rejected": st.obstacles_rejected, "pose_rejected": tr.rejected,
        "pose_out_of_order": tr.out_of_order,
    }
    out["total"] = sum(v or 0 for k, v in out.items()
                       if k not in ("rejected_signature", "rejected_unsigned"))
    out["kernel"] = kernel() if callable(kernel) else None
    return out


def _mission_text(source: str) -> str:
    """The mission file as flown (copied into the flight log)."""
    src = Path(source)
    return src.read_text(encoding="utf-8") if src.is_file() else f"# {source}\n"


class _Finished(Exception):
    """Raised by the control task to end the TaskGroup once the supervisor says Finish."""


def _outcome_dict(o: Outcome) -> dict[str, Any]:
    return {"success": o.success, "reason": o.reason, "failsafe": o.failsafe}


def result_line(result: dict[str, Any]) -> str:
    """The one JSON line ``--json`` prints last (NaN/inf → null)."""
    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v
    return json.dumps(clean(result), sort_keys=False)


async def fly_mission(mission: LoadedMission, options: AppOptions | None = None,
                      on_app: Callable[[App], None] | None = None) -> dict[str, Any]:
    app = App(mission, options)
    if on_app is not None:
        on_app(app)
    return await app.run()


__all__ = ["TICK_COLUMNS", "App", "AppOptions", "ObstacleSet", "fly_mission", "result_line"]
