#!/usr/bin/env python3
"""Runtime benchmark of the companion app: ``stt-offboard fly`` in its own process against the
fake PX4 (in a third process) over UDP loopback, in real time, under load.

    python3 tools/bench_fly.py [--mission tools/bench_missions/bench_1000.yaml]
                               [--traffic 5000] [--ekf-converge-s 0.5] [--json]
                               [--trace OUT.json] [--rt-priority N]

A benchmark, not a test: it prints each figure with its target and PASS/FAIL. The load: the
mission's 1,000 simulated obstacles, published by the fake as STT_OBSTACLE at the mission's
10 Hz (10,000 msg/s), plus ``--traffic`` msg/s of filler NAMED_VALUE_FLOAT
(``FakePx4Config.traffic_msgs_per_s``), on top of the usual telemetry streams.

Figures (loop figures over the ticks that streamed a leg's setpoints, from the app's flight
log; the app's own whole-run summary is printed next to them):

* loop rate (target 50 Hz ± 0.5 %), period jitter p99 |period − 20 ms| (≤ 2 ms);
* state read → setpoint sendto, p99 and max (≤ 1 ms, ≤ 10 ms): the app's ``tick_us``, timed
  in ``App._tick`` from before the telemetry state is read to after the setpoint's
  ``sendto`` returned (the supervisor, the flight stack and the encoding included; the log
  row after it not);
* pose age at use p99 (≤ 25 ms): now − the LOCAL_POSITION_NED's arrival, per setpoint;
* CPU of the app process over the legs (≤ 15 % of one core): utime + stime of the app's
  process alone from /proc/<pid>/stat, sampled every 0.25 s (the fake PX4 runs in a process of
  its own, ``multiprocessing`` spawn, and reports its own ``time.process_time``, so neither's
  CPU is the other's); RSS peak (VmHWM, ≤ 200 MB);
* start-up (≤ 3 s): process start → the supervisor's PREFLIGHT → ARMING ("ready to arm",
  events.jsonl; the child's event clock is CLOCK_MONOTONIC like ours). PREFLIGHT also waits
  for the fake's EKF: ``--ekf-converge-s`` (default 0.5 s, not SITL's 10-15 s) since the
  fake booted, which is just before the process is started.

Context printed with them: the machine's steal time over the legs (/proc/stat: the hypervisor
running something else on our vCPUs) and the run-queue delay of the app's loop thread
(/proc/<pid>/schedstat). ``--trace``: the tail's diagnosis (see ``_traced_child``).
``--rt-priority N``: the app under SCHED_FIFO (``chrt --fifo N``), as a companion computer
runs it (docs/companion.md): other tasks of the machine no longer preempt the loop; the
hypervisor's steal still can. The fake PX4 then runs at FIFO N − 1: it stands in for the
flight controller, whose CPU the companion's other work does not share.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import multiprocessing as mp
import os
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from stt_offboard.fake_px4.server import FakePx4Server  # noqa: E402
from stt_offboard.flightlog.reader import read_flight_log  # noqa: E402
from stt_offboard.mission.loader import load_mission  # noqa: E402
from stt_offboard.runtime.sim import SimOptions, fake_config  # noqa: E402

DEFAULT_MISSION = ROOT / "tools" / "bench_missions" / "bench_1000.yaml"
CLK_TCK = os.sysconf("SC_CLK_TCK")
STREAM_LEG = 3  # app.STREAM_CODES["leg"]


def _proc_cpu_s(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime, stime (fields 14, 15)


def _proc_kb(pid: int, key: str) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _steal_s() -> float:
    """The machine's steal time so far (all CPUs, /proc/stat): time the hypervisor ran
    something else while a vCPU of this VM had work; the guest cannot see it as preemption."""
    fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
    return int(fields[8]) / CLK_TCK if len(fields) > 8 else math.nan


def _run_delay_s(pid: int) -> float:
    """Time the app's main thread (the event loop) spent runnable but waiting for a CPU
    (/proc/<pid>/schedstat, field 2): preemption by other tasks of this VM."""
    try:
        return int(Path(f"/proc/{pid}/schedstat").read_text().split()[1]) / 1e9
    except (OSError, IndexError, ValueError):
        return math.nan


Sample = tuple[float, float, int, float, float]  # monotonic s, CPU s, VmHWM kB, steal s, delay s


async def _sample(pid: int, out: list[Sample], stop: asyncio.Event) -> None:
    """(monotonic s, CPU s, VmHWM kB, machine steal s, run-queue delay s) of the child every
    0.25 s until it exits."""
    while not stop.is_set():
        cpu = _proc_cpu_s(pid)
        hwm = _proc_kb(pid, "VmHWM")
        if cpu is not None and hwm is not None:
            out.append((time.monotonic(), cpu, hwm, _steal_s(), _run_delay_s(pid)))
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(stop.wait(), 0.25)


def _child_env() -> dict[str, str]:
    """The app's environment: ours, minus PYTHONDONTWRITEBYTECODE. "Warm cache" start-up means
    compiled bytecode too; with the variable set (as in some CI shells) every start recompiles
    ~50 modules, the 17k-line generated MAVLink dialect among them (~0.8 s)."""
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


async def _fake_main(mission_path: str, traffic: float, ekf_s: float, conn: Any) -> None:
    """The fake PX4 of the benchmark, in its own process: sends (host, port) once listening,
    runs until the parent sends anything, then sends its counters and its own CPU."""
    mission = load_mission(mission_path)
    cfg, scenario = fake_config(mission, SimOptions(ekf_converge_s=ekf_s,
                                                    traffic_msgs_per_s=traffic))
    server = FakePx4Server(listen="udpin:127.0.0.1:0", peer=None, config=cfg, scenario=scenario)
    await server.start()
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    loop.add_reader(conn.fileno(), stop.set)
    cpu0, t0 = time.process_time(), time.monotonic()
    conn.send(server.local_address)
    try:
        await stop.wait()
        conn.recv()
    finally:
        loop.remove_reader(conn.fileno())
        fake = server.fake
        counters = dict(fake.counters) if fake is not None else {}
        counters["fake_cpu_pct"] = 100.0 * (time.process_time() - cpu0) / (time.monotonic() - t0)
        counters["fake_late_steps"] = server.stats.late_steps
        await server.close()
        conn.send(counters)


def _fake_process(mission_path: str, traffic: float, ekf_s: float, conn: Any,
                  rt_priority: int | None = None) -> None:
    if rt_priority is not None:  # the fake stands in for the flight controller's own CPU
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
    asyncio.run(_fake_main(mission_path, traffic, ekf_s, conn))


async def run_once(mission_path: Path, traffic: float, ekf_s: float, log_root: Path,
                   timeout_s: float, trace: str | None = None,
                   rt_priority: int | None = None) -> dict[str, Any]:
    loop = asyncio.get_running_loop()
    ctx = mp.get_context("spawn")
    conn, child_conn = ctx.Pipe()
    fake_proc = ctx.Process(target=_fake_process, name="bench-fake-px4", daemon=True,
                            args=(str(mission_path), traffic, ekf_s, child_conn,
                                  None if rt_priority is None else max(1, rt_priority - 1)))
    fake_proc.start()

    def recv(wait_s: float) -> Any:
        if not conn.poll(wait_s):
            raise SystemExit(f"bench_fly: the fake PX4 process did not answer in {wait_s:g} s")
        return conn.recv()

    samples: list[Sample] = []
    counters: dict[str, Any] = {}
    try:
        host, port = await loop.run_in_executor(None, recv, 120.0)
        app_cmd = ["-m", "stt_offboard"] if trace is None else [
            str(ROOT / "tools" / "bench_fly.py"), "--child-trace", trace]
        t_spawn = time.monotonic()
        rt = [] if rt_priority is None else ["chrt", "--fifo", str(rt_priority)]
        proc = await asyncio.create_subprocess_exec(
            *rt, sys.executable, *app_cmd, "fly", str(mission_path), "--connect",
            f"udpout:{host}:{port}", "--json", "--log-dir", str(log_root),
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE, env=_child_env())
        stop = asyncio.Event()
        sampler = asyncio.create_task(_sample(proc.pid, samples, stop))
        try:
            out, err = await asyncio.wait_for(proc.communicate(), timeout_s)
        except TimeoutError:
            proc.terminate()
            out, err = await proc.communicate()
        t_exit = time.monotonic()
        stop.set()
        await sampler
        fake_s = t_exit - t_spawn
        conn.send("stop")
        counters = await loop.run_in_executor(None, recv, 30.0)
    finally:
        fake_proc.join(10.0)
        if fake_proc.is_alive():
            fake_proc.terminate()
            fake_proc.join(5.0)
    lines = out.decode(errors="replace").strip().splitlines()
    try:
        result = json.loads(lines[-1])
    except (IndexError, json.JSONDecodeError):
        raise SystemExit(f"bench_fly: the app printed no result (exit {proc.returncode}); "
                         f"stderr:\n{err.decode(errors='replace')[-3000:]}") from None
    return _figures(result, samples, t_spawn, fake_s, counters, proc.returncode or 0)


def _figures(result: dict[str, Any], samples: list[Sample], t_spawn: float,
             fake_s: float, counters: dict[str, Any], code: int) -> dict[str, Any]:
    log = read_flight_log(result["log"])
    tk = log.ticks
    leg = (tk["stream"] == STREAM_LEG) & np.isfinite(tk["accel_n_mps2"])
    t = tk["t_s"][leg]
    periods = tk["period_ms"][leg][1:]
    periods = periods[np.isfinite(periods)]
    tick_us = tk["tick_us"][leg]
    pose_age = tk["pose_age_ms"][leg]
    window = (float(t[0]), float(t[-1])) if t.size else (np.nan, np.nan)
    arming = [e["t_s"] for e in log.events_of("state")
              if e.get("state") == "ARMING" and e.get("previous") == "PREFLIGHT"]
    kernels = log.events_of("kernels")
    # CPU over the leg window: the samples nearest inside it
    cpu_pct = steal_pct = delay_pct = np.nan
    inside = [s for s in samples if window[0] <= s[0] <= window[1]]
    if len(inside) >= 2:
        span = inside[-1][0] - inside[0][0]
        cpu_pct = 100.0 * (inside[-1][1] - inside[0][1]) / span
        steal_pct = 100.0 * (inside[-1][3] - inside[0][3]) / span / (os.cpu_count() or 1)
        delay_pct = 100.0 * (inside[-1][4] - inside[0][4]) / span
    whole_cpu = samples[-1][1] if samples else np.nan
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    n = t.size
    return {
        "success": bool(result.get("success")), "exit_code": code,
        "reason": result.get("reason"), "collisions": result.get("collisions"),
        "min_clearance_m": result.get("min_clearance_m"),
        "leg_ticks": int(n), "leg_window_s": round(window[1] - window[0], 2),
        "loop_hz": (n - 1) / (window[1] - window[0]) if n > 1 else np.nan,
        "jitter_p99_ms": float(np.percentile(np.abs(periods - 20.0), 99)) if periods.size
        else np.nan,
        "overruns": result.get("overruns"),
        "tick_us_p99": float(np.percentile(tick_us, 99)) if n else np.nan,
        "tick_us_max": float(tick_us.max()) if n else np.nan,
        "tick_us_mean": float(tick_us.mean()) if n else np.nan,
        "pose_age_p99_ms": float(np.nanpercentile(pose_age, 99)) if n else np.nan,
        "cpu_pct_legs": cpu_pct,
        "cpu_s_whole_run": whole_cpu,
        "steal_pct_legs": steal_pct, "run_delay_pct_legs": delay_pct,
        "rss_peak_mb": (samples[-1][2] / 1024.0) if samples else np.nan,
        # VmHWM when ready to arm (imports, mission, kernels): what the flight itself adds is
        # the difference to the peak
        "rss_ready_mb": next((s[2] / 1024.0 for s in samples if arming and s[0] >= arming[0]),
                             np.nan),
        "ru_maxrss_mb": ru.ru_maxrss / 1024.0,
        "startup_s": (arming[0] - t_spawn) if arming else np.nan,
        "kernels": kernels[0] if kernels else None,
        "obstacles_seen_max": float(np.nanmax(tk["obstacles"][leg])) if n else np.nan,
        "fake_tx_traffic_per_s": counters.get("tx_traffic", 0) / fake_s,
        "fake_cpu_pct": counters.get("fake_cpu_pct", np.nan),
        "fake_late_steps": counters.get("fake_late_steps"),
        "link_lost_events": len(log.events_of("LinkLost")),
        "first_start_event_s": (log.events_of("start")[0]["t_s"] - t_spawn)
        if log.events_of("start") else np.nan,
        "app_summary": {k: result.get(k) for k in (
            "loop_hz", "jitter_p99_ms", "tick_us_mean", "tick_us_p99", "pose_age_p99_ms",
            "overruns", "setpoints_sent", "rx_ignored", "obstacles_rejected", "rx_reads")},
        "log": result["log"],
    }


TARGETS: tuple[tuple[str, str, str, Any], ...] = (
    # key, label, unit, check
    ("loop_hz", "loop rate", "Hz", lambda v: abs(v - 50.0) <= 0.25),
    ("jitter_p99_ms", "period jitter p99", "ms", lambda v: v <= 2.0),
    ("tick_us_p99", "state read -> setpoint sent p99", "us", lambda v: v <= 1000.0),
    ("tick_us_max", "state read -> setpoint sent max", "us", lambda v: v <= 10000.0),
    ("pose_age_p99_ms", "pose age at use p99", "ms", lambda v: v <= 25.0),
    ("cpu_pct_legs", "CPU of the app (legs)", "% of a core", lambda v: v <= 15.0),
    ("rss_peak_mb", "RSS peak of fly (VmHWM)", "MB", lambda v: v <= 200.0),
    ("startup_s", "start-up to ready-to-arm", "s", lambda v: v <= 3.0),
)
TARGET_TEXT = {"loop_hz": "50 ± 0.25", "jitter_p99_ms": "<= 2", "tick_us_p99": "<= 1000",
               "tick_us_max": "<= 10000", "pose_age_p99_ms": "<= 25", "cpu_pct_legs": "<= 15",
               "rss_peak_mb": "<= 200", "startup_s": "<= 3"}


def report(fig: dict[str, Any], ekf_s: float, traffic: float) -> bool:
    load = os.getloadavg()
    print(f"mission: success {fig['success']} ({fig['reason']}), collisions "
          f"{fig['collisions']}, min clearance {fig['min_clearance_m']} m; "
          f"{fig['leg_ticks']} leg ticks over {fig['leg_window_s']} s; tube saw up to "
          f"{fig['obstacles_seen_max']:.0f} obstacles")
    print(f"load: fake traffic {fig['fake_tx_traffic_per_s']:.0f} msg/s (asked {traffic:g}) + "
          f"STT_OBSTACLE; EKF converge {ekf_s:g} s; machine load average "
          f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores")
    print(f"app scheduler: {fig.get('scheduler')}")
    print(f"machine steal over the legs {fig['steal_pct_legs']:.1f} % of each CPU; the app's "
          f"loop thread runnable but not running {fig['run_delay_pct_legs']:.2f} % of the time")
    print(f"fake PX4 (own process): CPU {fig['fake_cpu_pct']:.0f} % of a core, late steps "
          f"{fig['fake_late_steps']}; app: LinkLost events {fig['link_lost_events']}, "
          f"process start -> app 'start' event (imports) {fig['first_start_event_s']:.2f} s")
    k = fig["kernels"] or {}
    print(f"kernels: compiled {k.get('compiled')}, loaded {k.get('loaded')} "
          f"({k.get('seconds')} s)")
    ok_all = True
    for key, label, unit, check in TARGETS:
        v = fig[key]
        ok = bool(np.isfinite(v)) and bool(check(v))
        ok_all &= ok
        print(f"  {label:<34} {v:>10.3f} {unit:<12} target {TARGET_TEXT[key]:<10} "
              f"{'PASS' if ok else 'FAIL'}")
    print(f"  (tick mean {fig['tick_us_mean']:.0f} us; overruns {fig['overruns']}; "
          f"ru_maxrss of the largest child {fig['ru_maxrss_mb']:.1f} MB, VmHWM at ready to arm "
          f"{fig['rss_ready_mb']:.1f} MB; "
          f"app summary {fig['app_summary']})")
    return ok_all


# ------------------------------------------------------------------ --trace (diagnosis only)
# The app's process run with timers wrapped round the parts of App._tick (and gc callbacks),
# to find which ticks are slow and why: wall vs thread CPU time per tick (preemption shows as
# wall >> CPU), involuntary context switches, collections inside the tick, whether the
# obstacle table changed since the last tick, and the time in each layer. It imports the app
# before the mission is loaded and adds ~10 us per tick, so a traced run's RSS, start-up and
# CPU figures are not the untraced ones: use it to explain the tail, not to quote figures.

TRACE_PARTS = (  # (module, attribute path, key): wrapped callables, time summed per tick
    ("stt_offboard.link.state", "ObstacleTable.snapshot", "snapshot"),
    ("stt_offboard.runtime.controller", "MissionController.step", "controller"),
    ("stt_offboard.core.flight_stack", "_nearest", "cap_nearest"),
    ("stt_offboard.core.flight_stack", "certify_all_obstacles", "certify_all"),
    ("stt_offboard.core.lookahead", "SideSelector.before_step", "lookahead"),
    ("stt_offboard.core.tube", "SpatiotemporalTube.step", "tube"),
    ("stt_offboard.core.funnel", "FunnelController.update", "funnel"),
    ("stt_offboard.core.guard", "CollisionGuard.filter", "guard"),
    ("stt_offboard.runtime.controller", "_nearest_to", "clearance"),
    ("stt_offboard.supervisor.supervisor", "Supervisor.step", "supervisor"),
    ("stt_offboard.link.protocol", "MavlinkSession.encode_setpoint", "encode"),
    ("stt_offboard.flightlog.writer", "FlightLogWriter.tick_values", "log_row"),
)


def _traced_child(out_path: str, cli_args: list[str]) -> int:
    """Run ``stt-offboard <cli_args>`` in this process with the trace hooks; write the trace
    (JSON: one dict per tick, one per collection, one per receive call) at exit."""
    import atexit
    import gc
    import importlib
    from time import perf_counter, thread_time

    acc: dict[str, float] = {}
    ticks: list[dict[str, Any]] = []
    gcs: list[tuple[float, int, float, bool]] = []
    rx: list[tuple[float, float, int]] = []
    in_tick = [False]
    gc_t0 = [0.0]

    def wrap(mod_name: str, path: str, key: str) -> None:
        owner: Any = importlib.import_module(mod_name)
        *parents, name = path.split(".")
        for p in parents:
            owner = getattr(owner, p)
        orig = getattr(owner, name)

        def timed(*a: Any, **k: Any) -> Any:
            c = perf_counter()
            try:
                return orig(*a, **k)
            finally:
                acc[key] = acc.get(key, 0.0) + perf_counter() - c
                acc[key + "_n"] = acc.get(key + "_n", 0.0) + 1.0
        setattr(owner, name, timed)

    for mod_name, path, key in TRACE_PARTS:
        wrap(mod_name, path, key)
    from stt_offboard.core import flight_stack
    from stt_offboard.link.protocol import MavlinkSession
    from stt_offboard.runtime import app as app_mod

    orig_nearest = flight_stack._nearest
    last_ids: list[bytes] = [b""]

    def nearest(*a: Any, **k: Any) -> Any:
        sub, dropped = orig_nearest(*a, **k)
        b = sub.ids.tobytes()
        if b != last_ids[0]:
            acc["subset_changed"] = 1.0
            last_ids[0] = b
        return sub, dropped
    flight_stack._nearest = nearest

    orig_rx = MavlinkSession.receive_datagrams

    def receive(self: Any, datagrams: Any, now_s: float) -> None:
        c = perf_counter()
        dg = list(datagrams)
        orig_rx(self, dg, now_s)
        rx.append((c, perf_counter() - c, len(dg)))
    MavlinkSession.receive_datagrams = receive  # type: ignore[method-assign]

    def on_gc(phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            gc_t0[0] = perf_counter()
            return
        d = perf_counter() - gc_t0[0]
        gcs.append((gc_t0[0], int(info["generation"]), d, in_tick[0]))
        if in_tick[0]:
            acc["gc"] = acc.get("gc", 0.0) + d
            acc["gc_gen"] = max(acc.get("gc_gen", -1.0), float(info["generation"]))
    gc.callbacks.append(on_gc)

    orig_tick = app_mod.App._tick

    sched = open("/proc/thread-self/schedstat", "rb", buffering=0)  # noqa: SIM115 - to exit

    def run_delay_ns() -> int:
        sched.seek(0)
        return int(sched.read().split()[1])

    def tick(self: Any, run: Any, now: float) -> None:
        acc.clear()
        changed = run.table._cols is None
        d0 = run_delay_ns()
        ru0 = resource.getrusage(resource.RUSAGE_THREAD)
        w0, c0 = perf_counter(), thread_time()
        in_tick[0] = True
        try:
            orig_tick(self, run, now)
        finally:
            in_tick[0] = False
            w1, c1 = perf_counter(), thread_time()
            ru1 = resource.getrusage(resource.RUSAGE_THREAD)
            acc["run_delay"] = (run_delay_ns() - d0) / 1e9
            row = {k: round(v * 1e6, 1) if not k.endswith("_n") and k not in (
                "gc_gen", "subset_changed") else v for k, v in acc.items()}
            row.update(now=now, wall0=w0, wall_us=round((w1 - w0) * 1e6, 1),
                       cpu_us=round((c1 - c0) * 1e6, 1), table_changed=changed,
                       table_n=len(run.table), stream=run.stream,
                       nivcsw=ru1.ru_nivcsw - ru0.ru_nivcsw, nvcsw=ru1.ru_nvcsw - ru0.ru_nvcsw)
            ticks.append(row)
    app_mod.App._tick = tick  # type: ignore[method-assign]

    def dump() -> None:
        Path(out_path).write_text(json.dumps({"ticks": ticks, "gc": gcs, "rx": rx}))
    atexit.register(dump)
    from stt_offboard.cli import main as cli_main

    return cli_main(cli_args)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child-trace"]:  # the app's process of a --trace run
        return _traced_child(argv[1], argv[2:])
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mission", default=str(DEFAULT_MISSION))
    ap.add_argument("--traffic", type=float, default=5000.0, help="filler msg/s from the fake")
    ap.add_argument("--ekf-converge-s", type=float, default=0.5)
    ap.add_argument("--timeout-s", type=float, default=300.0)
    ap.add_argument("--log-dir", default=None, help="flight-log root (default: a temp dir)")
    ap.add_argument("--json", action="store_true", help="last line: the figures as JSON")
    ap.add_argument("--trace", default=None, metavar="OUT.json",
                    help="diagnosis: time the parts of every tick in the app (see _traced_child)"
                         "; its figures are not the untraced ones")
    ap.add_argument("--rt-priority", type=int, default=None, metavar="N",
                    help="run the app under SCHED_FIFO priority N (chrt --fifo N), as the "
                         "systemd unit of docs/companion.md does; default: the normal scheduler")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench_fly_") as tmp:
        root = Path(args.log_dir) if args.log_dir else Path(tmp)
        fig = asyncio.run(run_once(Path(args.mission), args.traffic, args.ekf_converge_s,
                                   root, args.timeout_s,
                                   str(Path(args.trace).resolve()) if args.trace else None,
                                   args.rt_priority))
        fig["scheduler"] = ("normal (SCHED_OTHER)" if args.rt_priority is None
                            else f"SCHED_FIFO {args.rt_priority}")
        ok = report(fig, args.ekf_converge_s, args.traffic)
        fig["pass"] = ok
        fig["load_average"] = os.getloadavg()
        if args.json:
            print(json.dumps({k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                              for k, v in fig.items()}, default=str))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
