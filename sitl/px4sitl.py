"""Shared pieces of the SITL kit: parameter files, the PX4 process, readiness, the obstacle mux.

Stdlib plus the project only. Nothing here is PX4 source: it drives an existing PX4 build
(``build/px4_sitl_*`` of a PX4-Autopilot checkout) the way ``make px4_sitl sihsim_quadx`` does.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import subprocess
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

KIT_DIR = Path(__file__).resolve().parent
DEFAULT_PARAMS = KIT_DIR / "stt.params"
ONBOARD_LISTEN = "udpin:0.0.0.0:14540"  # PX4 SITL onboard link: PX4 14580 -> 14540
ONBOARD_CONNECT = "udpin:0.0.0.0:14540"  # what `stt-offboard fly --connect` takes
OBSTACLE_PORT = 14541  # fly_sitl.py's obstacle link (the mux below)
MUX_APP_PORT = 14542  # fly_sitl.py: the app's side of the mux
PREARM_BIT = 0x10000000  # MAV_SYS_STATUS_PREARM_CHECK in SYS_STATUS health
MODELS = ("sihsim_quadx", "sihsim_hex", "gz_x500")


class KitError(ValueError):
    """Bad input to a kit script; the message names the file, line, option and value."""


# --------------------------------------------------------------------------- parameters

def _number(text: str) -> float | int:
    try:
        return int(text)
    except ValueError:
        return float(text)


def parse_param_text(text: str, source: str = "<params>") -> dict[str, float | int]:
    """QGroundControl's parameter file (``sysid compid NAME VALUE TYPE``) or ``NAME VALUE``.

    ``#`` starts a comment. Type 6 (INT32) values must be integers. Returns NAME -> value.
    """
    out: dict[str, float | int] = {}
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        cols = line.split()
        where = f"{source}:{lineno}"
        if len(cols) == 5:
            name, value_s, type_s = cols[2], cols[3], cols[4]
        elif len(cols) == 2:
            name, value_s, type_s = cols[0], cols[1], ""
        else:
            raise KitError(f"{where}: expected 'NAME VALUE' or QGC 'SYSID COMPID NAME VALUE "
                           f"TYPE', got {raw.strip()!r}")
        _check_name(name, where)
        try:
            value = _number(value_s)
        except ValueError:
            raise KitError(f"{where}: {name}: value is not a number, got {value_s!r}") from None
        if type_s:
            if type_s not in ("6", "9"):
                raise KitError(f"{where}: {name}: type must be 6 (INT32) or 9 (REAL32), "
                               f"got {type_s!r}")
            if type_s == "6":
                if float(value) != int(float(value)):
                    raise KitError(f"{where}: {name}: INT32 value must be an integer, "
                                   f"got {value_s!r}")
                value = int(float(value))
            else:
                value = float(value)
        if name in out:
            raise KitError(f"{where}: {name}: set twice")
        out[name] = value
    return out


def load_param_file(path: str | Path) -> dict[str, float | int]:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise KitError(f"{p}: cannot read parameter file: {exc.strerror or exc}") from None
    return parse_param_text(text, str(p))


def _check_name(name: str, where: str) -> None:
    if not name or len(name) > 16 or not all(c.isupper() or c.isdigit() or c == "_"
                                             for c in name):
        raise KitError(f"{where}: parameter name must be 1-16 of A-Z 0-9 _, got {name!r}")


def parse_param_override(spec: str) -> tuple[str, float | int]:
    """``--param NAME=VALUE``."""
    name, eq, value_s = spec.partition("=")
    if not eq:
        raise KitError(f"--param {spec!r}: expected NAME=VALUE")
    _check_name(name.strip(), f"--param {spec!r}")
    try:
        return name.strip(), _number(value_s.strip())
    except ValueError:
        raise KitError(f"--param {spec!r}: value is not a number, got {value_s!r}") from None


def collect_params(param_file: str | None, overrides: Sequence[str]) -> dict[str, float | int]:
    """The parameter file (default ``sitl/stt.params``; ``""`` for none) then ``--param``s."""
    params: dict[str, float | int] = {}
    if param_file is None:
        param_file = str(DEFAULT_PARAMS)
    if param_file:
        params.update(load_param_file(param_file))
    for spec in overrides:
        k, v = parse_param_override(spec)
        params[k] = v
    return params


# --------------------------------------------------------------------------- the build

def resolve_build_dir(arg: str | None, env: Mapping[str, str] | None = None) -> Path:
    """``--build-dir`` or ``$PX4_BUILD_DIR``: a PX4 SITL build dir holding bin/px4 and etc/.

    A PX4-Autopilot checkout is accepted too (its build/px4_sitl_default is used).
    """
    env = os.environ if env is None else env
    raw = arg or env.get("PX4_BUILD_DIR", "")
    if not raw:
        raise KitError("no PX4 SITL build: pass --build-dir DIR or set PX4_BUILD_DIR "
                       "(e.g. PX4-Autopilot/build/px4_sitl_default)")
    where = "--build-dir" if arg else "PX4_BUILD_DIR"
    p = Path(raw).expanduser()
    if (p / "build" / "px4_sitl_default" / "bin" / "px4").is_file():
        p = p / "build" / "px4_sitl_default"
    if not (p / "bin" / "px4").is_file():
        raise KitError(f"{where}: no bin/px4 in {str(p)!r} (build it: make px4_sitl "
                       "sihsim_quadx in a PX4-Autopilot checkout)")
    if not (p / "etc").is_dir():
        raise KitError(f"{where}: no etc/ in {str(p)!r}")
    return p


def px4_env(params: Mapping[str, float | int], model: str = "sihsim_quadx",
            base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment for a headless PX4 SITL boot: model, simulator, PX4_PARAM_<NAME>=value."""
    if model not in MODELS:
        raise KitError(f"--model: must be one of {', '.join(MODELS)}, got {model!r}")
    env = dict(os.environ if base is None else base)
    env["PX4_SIM_MODEL"] = model
    env["PX4_SIMULATOR"] = "gz" if model.startswith("gz_") else "sihsim"
    if model.startswith("gz_"):
        env.setdefault("HEADLESS", "1")
    for k, v in params.items():
        env[f"PX4_PARAM_{k}"] = repr(float(v)) if isinstance(v, float) else str(v)
    return env


def px4_command(build_dir: Path, rootfs: Path) -> list[str]:
    """``px4 -d -w ROOTFS BUILD/etc`` (-d: no interactive shell; -w: working dir)."""
    return [str(build_dir / "bin" / "px4"), "-d", "-w", str(rootfs), str(build_dir / "etc")]


@dataclass
class Px4Process:
    """One PX4 SITL process we started (its own process group, so Ctrl-C reaches only it)."""

    build_dir: Path
    params: Mapping[str, float | int]
    model: str = "sihsim_quadx"
    rootfs: Path | None = None
    log_path: Path | None = None
    proc: subprocess.Popen[bytes] | None = None
    _own_rootfs: bool = False
    _log: IO[bytes] | None = field(default=None, repr=False)

    def start(self) -> None:
        if self.rootfs is None:
            self.rootfs = Path(tempfile.mkdtemp(prefix="px4_rootfs_"))
            self._own_rootfs = True
        self.rootfs.mkdir(parents=True, exist_ok=True)
        if self.log_path is None:
            self.log_path = self.rootfs / "px4.log"
        self._log = open(self.log_path, "wb")  # noqa: SIM115 (closed in stop)
        self.proc = subprocess.Popen(
            px4_command(self.build_dir, self.rootfs), cwd=self.rootfs,
            env=px4_env(self.params, self.model), stdin=subprocess.DEVNULL,
            stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True)

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def log_tail(self, lines: int = 15) -> str:
        if self.log_path is None or not self.log_path.exists():
            return ""
        return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])

    def stop(self, timeout_s: float = 8.0) -> int | None:
        """SIGINT (PX4 shuts down cleanly), then SIGTERM, then SIGKILL, to our group only."""
        p = self.proc
        if p is not None and p.poll() is None:
            for sig, wait_s in ((signal.SIGINT, timeout_s), (signal.SIGTERM, 3.0),
                                (signal.SIGKILL, 3.0)):
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, sig)
                try:
                    p.wait(wait_s)
                    break
                except subprocess.TimeoutExpired:
                    continue
        if self._log is not None:
            self._log.close()
            self._log = None
        return None if p is None else p.returncode


# --------------------------------------------------------------------------- readiness

@dataclass
class Readiness:
    ready: bool
    wait_s: float
    heartbeat_s: float | None = None  # first HEARTBEAT after the wait started
    prearm_s: float | None = None  # first SYS_STATUS with the prearm-check bit healthy
    estimator_s: float | None = None  # first ESTIMATOR_STATUS with attitude+vel+pos flags
    mode: str = ""
    why: str = ""


async def wait_ready(listen: str = ONBOARD_LISTEN, timeout_s: float = 90.0,
                     alive: Any = None) -> Readiness:
    """Listen on the onboard link until PX4 would arm: HEARTBEAT, SYS_STATUS prearm bit and
    ESTIMATOR_STATUS attitude/velocity/position flags (bounded by ``timeout_s``).

    Listening on 14540 (not sending to 14580 from another port) keeps PX4's remote at 14540,
    where the app will listen next.
    """
    from stt_offboard.link.events import EstimatorFlags, EstimatorStatus, Heartbeat, SysStatus
    from stt_offboard.link.protocol import MavlinkSession
    from stt_offboard.link.transport import open_transport

    need = EstimatorFlags.ATTITUDE | EstimatorFlags.VELOCITY_HORIZ | EstimatorFlags.POS_HORIZ_REL
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    r = Readiness(False, 0.0)
    link = await open_transport(listen)
    session = MavlinkSession()
    try:
        while True:
            now = loop.time()
            r.wait_s = round(now - t0, 3)
            if r.heartbeat_s is not None and r.prearm_s is not None and r.estimator_s is not None:
                r.ready = True
                return r
            if now - t0 > timeout_s:
                r.why = (f"not ready after {timeout_s:g} s (heartbeat {r.heartbeat_s}, prearm "
                         f"{r.prearm_s}, estimator {r.estimator_s})")
                return r
            if alive is not None and not alive():
                r.why = "PX4 exited"
                return r
            try:
                chunk = await asyncio.wait_for(link.recv(), 0.5)
            except TimeoutError:
                continue
            now = loop.time()
            session.receive_data(chunk, now, datagram=True)
            link.send(session.tick(now))
            for ev in session.events():
                rel = round(ev.t_s - t0, 3)
                if isinstance(ev, Heartbeat):
                    r.heartbeat_s = r.heartbeat_s if r.heartbeat_s is not None else rel
                    r.mode = str(ev.mode)
                elif isinstance(ev, SysStatus) and ev.sensors_health & PREARM_BIT:
                    r.prearm_s = r.prearm_s if r.prearm_s is not None else rel
                elif isinstance(ev, EstimatorStatus) and (ev.flags & need) == need:
                    r.estimator_s = r.estimator_s if r.estimator_s is not None else rel
    finally:
        link.close()


# --------------------------------------------------------------------------- obstacle mux

class ObstacleMux:
    """Joins an obstacle link to the autopilot link for an app that reads obstacles from its
    one autopilot session (runtime/app.py today).

    Three UDP sockets: ``px4`` (bound where PX4 sends, 14540), ``app`` (the app connects
    ``udpout:127.0.0.1:<app port>``) and ``obstacles`` (publishers send here, 14541).
    PX4 → app, app → PX4, obstacles → app. A plain ``udpin`` app socket cannot take the
    publisher directly: it replies to the most recent sender, so setpoints would go to the
    publisher instead of PX4.
    """

    def __init__(self, px4_listen: tuple[str, int] = ("0.0.0.0", 14540),
                 app_listen: tuple[str, int] = ("127.0.0.1", MUX_APP_PORT),
                 obstacle_listen: tuple[str, int] = ("127.0.0.1", OBSTACLE_PORT)) -> None:
        self._binds = {"px4": px4_listen, "app": app_listen, "obstacles": obstacle_listen}
        self._t: dict[str, asyncio.DatagramTransport] = {}
        self.px4_peer: Any = None
        self.app_peer: Any = None
        self.counts = {"px4": 0, "app": 0, "obstacles": 0, "dropped": 0}

    def addresses(self) -> dict[str, tuple[str, int]]:
        return {k: t.get_extra_info("sockname")[:2] for k, t in self._t.items()}

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        mux = self

        class _P(asyncio.DatagramProtocol):
            def __init__(self, name: str) -> None:
                self.name = name

            def datagram_received(self, data: bytes, addr: Any) -> None:
                mux._on(self.name, data, addr)

        for name, addr in self._binds.items():
            t, _ = await loop.create_datagram_endpoint(lambda n=name: _P(n), local_addr=addr)
            self._t[name] = t

    def _on(self, name: str, data: bytes, addr: Any) -> None:
        self.counts[name] += 1
        if name == "px4":
            self.px4_peer = addr
            dest, via = self.app_peer, "app"
        elif name == "app":
            self.app_peer = addr
            dest, via = self.px4_peer, "px4"
        else:
            dest, via = self.app_peer, "app"
        if dest is None:
            self.counts["dropped"] += 1
            return
        self._t[via].sendto(data, dest)

    def close(self) -> None:
        for t in self._t.values():
            t.close()
        self._t.clear()

