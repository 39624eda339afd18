#!/usr/bin/env python3
"""CPU cost of the app's control tick and of one received datagram, in one process, no sockets.

    python3 tools/bench_app_tick.py [--counts 0 100 1000] [--ticks 1350] [--profile N]
                                    [--json]

Why: on the shared benchmark machine wall-clock figures (tools/bench_fly.py) are noisy; the
CPU a tick or a datagram costs is what decides the loop's tail and the app's CPU share. This
drives the real objects of one ``stt-offboard fly`` run (``App``, its ``_Run``: session,
supervisor, ``MissionController``, obstacle table, flight-log writer) with no event loop and
no transport, on a virtual 50 Hz clock:

* per tick (untimed): one LOCAL_POSITION_NED datagram with the state of an ideal double
  integrator flown by the last setpoint; every 5th tick (10 Hz, as the fake) N STT_OBSTACLE
  datagrams of the bench mission's first N obstacles (tools/bench_missions/bench_1000.yaml: 40
  bouncing 1.3-3 m from the legs, the rest static ≥ 6 m away) and 100 filler
  NAMED_VALUE_FLOAT (5,000 msg/s), through ``session.receive_datagrams`` in batches of the
  app's ``RX_BATCH`` and the app's event dispatch;
* timed with ``time.thread_time_ns``: ``App._tick`` (state read → supervisor → controller →
  setpoint encoded; the log row included) and ``MissionController.step`` inside it, and the
  receive path per datagram (obstacle datagrams and filler separately).

The leg is the mission's first (27 s); ``--ticks`` 1350 flies all of it. ``--profile N``:
cProfile of the ticks at N obstacles instead (top 25 by cumulative time).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from stt_offboard.flightlog.writer import FlightLogWriter  # noqa: E402
from stt_offboard.link.codec import MavlinkCodec  # noqa: E402
from stt_offboard.link.protocol import MavlinkSession  # noqa: E402
from stt_offboard.link.px4_modes import POSCTL  # noqa: E402
from stt_offboard.link.state import ObstacleTable  # noqa: E402
from stt_offboard.mission.loader import load_mission  # noqa: E402
from stt_offboard.runtime import app as app_mod  # noqa: E402
from stt_offboard.runtime.controller import MissionController  # noqa: E402
from stt_offboard.supervisor import Supervisor  # noqa: E402

MISSION = ROOT / "tools" / "bench_missions" / "bench_1000.yaml"
DT_S = 0.02
FILLER_PER_TICK = 100  # 5,000 msg/s at 50 Hz
MAV_FRAME_LOCAL_NED = 1


def _stats_us(ns: list[int]) -> dict[str, float]:
    a = np.asarray(ns, dtype=np.float64) / 1e3
    return {"mean": round(float(a.mean()), 1), "p50": round(float(np.percentile(a, 50)), 1),
            "p99": round(float(np.percentile(a, 99)), 1), "max": round(float(a.max()), 1)}


def run(n_obstacles: int, ticks: int, log_root: Path,
        profiler: cProfile.Profile | None = None) -> dict[str, Any]:
    mission = load_mission(str(MISSION))
    fleet = mission.simulated_obstacles
    app = app_mod.App(mission, app_mod.AppOptions(quiet=True, status_line=False,
                                                  install_signal_handlers=False))
    session = MavlinkSession(app_mod._session_config(mission))
    logw = FlightLogWriter.create(log_root, mission.mission.name, app_mod.TICK_COLUMNS, "")
    r = app_mod._Run(mission=mission, session=session, controller=MissionController(mission),
                     supervisor=Supervisor(mission.mission), logw=logw,
                     table=ObstacleTable(dim=3))
    r.kernels_warm = True
    sent: list[bytes] = []
    r.send = sent.append
    px4 = MavlinkCodec(1, 1)  # what the autopilot (and its obstacle publisher) encodes with
    mav = px4.mav

    def feed(frames: list[bytes], now: float) -> None:
        for i in range(0, len(frames), app_mod.RX_BATCH):
            session.receive_datagrams(frames[i:i + app_mod.RX_BATCH], now)
            session.data_to_send()
            for ev in session.events():
                app._on_event(r, ev, now)

    # a disarmed quad in POSCTL: the supervisor stays in PREFLIGHT (no estimator report), its
    # checks run every tick, and nothing it does stops the stream this tool sets up
    heartbeat = px4.encode(mav.heartbeat_encode(2, 12, 1, POSCTL.custom_mode, 3))
    feed([heartbeat], 0.0)
    leg = mission.legs_ned[0].task
    pos = np.array(leg.start_m, dtype=np.float64)
    vel = np.zeros(3)
    t0 = 1.0
    r.controller.begin("leg", t0, pos, leg_index=0, leg_t0_s=t0)
    r.stream = "leg"
    tick_ns: list[int] = []
    step_ns: list[int] = []
    obs_ns: list[int] = []
    fill_ns: list[int] = []
    step = r.controller.step

    def timed_step(*a: Any) -> Any:
        c = time.thread_time_ns()
        out = step(*a)
        step_ns.append(time.thread_time_ns() - c)
        return out

    r.controller.step = timed_step  # type: ignore[method-assign]
    boot_ms = 0
    filler_i = 0
    for k in range(ticks):
        now = t0 + k * DT_S
        boot_ms = int(now * 1000)
        if k % 5 == 0 and n_obstacles:
            s = fleet.at(now)
            frames = []
            for j in range(min(n_obstacles, s.count)):
                p, v = s.centres_m[j], s.velocities_mps[j]
                frames.append(px4.encode(mav.stt_obstacle_encode(
                    int(now * 1e6), float(p[0]), float(p[1]), float(p[2]), float(v[0]),
                    float(v[1]), float(v[2]), float(s.radii_m[j]), float(s.radius_rates_mps[j]),
                    0.0, int(s.ids[j]), MAV_FRAME_LOCAL_NED, 1 if k else 0)))
            c = time.thread_time_ns()
            feed(frames, now)
            obs_ns.append((time.thread_time_ns() - c) // max(1, len(frames)))
        filler = [heartbeat] if k % 50 == 0 else []
        for _ in range(FILLER_PER_TICK):
            filler_i += 1
            filler.append(px4.encode(mav.named_value_float_encode(boot_ms, b"traffic",
                                                                  float(filler_i))))
        c = time.thread_time_ns()
        feed(filler, now)
        fill_ns.append((time.thread_time_ns() - c) // len(filler))
        feed([px4.encode(mav.local_position_ned_encode(boot_ms, *pos, *vel))], now)
        if profiler is not None:
            profiler.enable()
        c = time.thread_time_ns()
        app._tick(r, now)
        tick_ns.append(time.thread_time_ns() - c)
        if profiler is not None:
            profiler.disable()
        ct = r.last_tick
        acc = ct.accel_ned_mps2 if ct is not None else np.zeros(3)
        pos = pos + vel * DT_S + 0.5 * acc * DT_S**2
        vel = vel + acc * DT_S
    logw.close()
    ct = r.last_tick
    return {
        "n_obstacles": n_obstacles, "ticks": ticks, "stream_at_end": r.stream,
        "tube_saw": None if ct is None else ct.obstacles.count,
        "dist_to_target_m": round(float(np.linalg.norm(pos - np.asarray(leg.target_m))), 3),
        "setpoints": len(sent),
        "app_tick_cpu_us": _stats_us(tick_ns),
        "controller_step_cpu_us": _stats_us(step_ns) if step_ns else None,
        "rx_obstacle_datagram_cpu_us": _stats_us(obs_ns) if obs_ns else None,
        "rx_filler_datagram_cpu_us": _stats_us(fill_ns),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--counts", type=int, nargs="+", default=[0, 100, 1000])
    ap.add_argument("--ticks", type=int, default=1350)
    ap.add_argument("--profile", type=int, default=None, metavar="N")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--sort", default="cumulative", help="cProfile sort key (--profile)")
    a = ap.parse_args(argv)
    from stt_offboard.core.flight_stack import warm_up

    warm_up()
    with tempfile.TemporaryDirectory(prefix="bench_app_tick_") as tmp:
        if a.profile is not None:
            prof = cProfile.Profile()
            run(a.profile, a.ticks, Path(tmp), prof)
            pstats.Stats(prof).sort_stats(a.sort).print_stats(30)
            return 0
        out = []
        for n in a.counts:
            res = run(n, a.ticks, Path(tmp))
            out.append(res)
            print(f"N={n:5d}: app tick CPU us {res['app_tick_cpu_us']}; controller.step "
                  f"{res['controller_step_cpu_us']}; rx per datagram: obstacle "
                  f"{res['rx_obstacle_datagram_cpu_us']} filler "
                  f"{res['rx_filler_datagram_cpu_us']} (tube saw {res['tube_saw']}, "
                  f"{res['setpoints']} setpoints, end {res['dist_to_target_m']} m from T)",
                  flush=True)
        if a.json:
            print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
