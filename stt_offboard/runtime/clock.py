"""The injectable clock of the asyncio app: real time, or virtual time that skips idle waits.

``--speed realtime`` is the ordinary selector event loop. ``--speed fast`` runs the same app,
the same fake PX4 and the same real UDP sockets on 127.0.0.1 on :class:`VirtualTimeEventLoop`,
whose ``time()`` is a virtual clock: whenever nothing is ready (no callback, no readable
socket) the loop jumps the clock to the next timer instead of sleeping, so a whole mission
flies in seconds and the same seed gives the same run, timestamp for timestamp.

Why this is sound: on Linux loopback, ``sendto`` puts the datagram into the peer socket's
receive buffer before it returns (tests/runtime/test_clock.py checks it), so a zero-timeout
poll right after a send sees everything in flight; "nothing readable now" really means idle.
Work in other threads (``run_in_executor``, e.g. ``loop.getaddrinfo`` for ``udpout``) is not
visible to a poll, so while any executor job is pending the clock stands still and the loop
waits for it in wall time (the job takes zero virtual time). Anything outside the process (a
real PX4 SITL, MAVSDK's server) does not run on the virtual clock: fast mode is for in-process
peers only.
"""

from __future__ import annotations

import asyncio
import selectors
import time
from collections.abc import Callable, Coroutine, Mapping
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any, Literal, TypeVar, TypeVarTuple

__all__ = [
    "ClockStats",
    "RealtimeEventLoop",
    "Speed",
    "VirtualTimeEventLoop",
    "clock_stats",
    "new_event_loop",
    "run",
]

Speed = Literal["realtime", "fast"]
SPEEDS: tuple[Speed, ...] = ("realtime", "fast")
T = TypeVar("T")
Ts = TypeVarTuple("Ts")

# Virtual time starts here, not at 0: real monotonic time is never near 0, and code that
# treats 0.0 as "never" must not behave differently in fast mode.
VIRTUAL_START_S = 1000.0
# With nothing scheduled and nothing ready, wait this long (wall) for outside events
# (signals, threads) before polling again; the virtual clock does not move meanwhile.
IDLE_WAIT_WALL_S = 0.05


@dataclass(frozen=True, slots=True)
class ClockStats:
    """How far each clock moved since the loop was created (for the run's log line)."""

    speed: Speed
    wall_s: float
    loop_s: float  # virtual seconds on the fast loop, wall seconds on the realtime loop

    @property
    def ratio(self) -> float:
        """Loop seconds per wall second (1 on the realtime loop; ≫ 1 when fast mode skips)."""
        return self.loop_s / self.wall_s if self.wall_s > 0.0 else float("nan")

    def __str__(self) -> str:
        return (f"clock {self.speed}: {self.loop_s:.3f} s loop time in {self.wall_s:.3f} s wall "
                f"({self.ratio:.1f}x)")


class _VirtualSelector(selectors.BaseSelector):
    """The real selector, except that a wait with nothing ready advances the virtual clock."""

    def __init__(self, loop: VirtualTimeEventLoop) -> None:
        self._real = selectors.DefaultSelector()
        self._loop = loop

    def register(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._real.register(fileobj, events, data)

    def unregister(self, fileobj: Any) -> selectors.SelectorKey:
        return self._real.unregister(fileobj)

    def modify(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._real.modify(fileobj, events, data)

    def get_key(self, fileobj: Any) -> selectors.SelectorKey:
        return self._real.get_key(fileobj)

    def get_map(self) -> Mapping[Any, selectors.SelectorKey]:
        return self._real.get_map()

    def close(self) -> None:
        self._real.close()

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        ready = self._real.select(0)
        if ready or timeout == 0:
            return ready
        loop = self._loop
        if loop._executor_jobs > 0 or timeout is None:
            # A thread will finish (its result arrives on the self-pipe), or nothing is
            # scheduled at all (only a signal or a thread can wake us): wait in wall time,
            # capped so a deadlock still polls, and leave the virtual clock where it is.
            cap = IDLE_WAIT_WALL_S if timeout is None else min(timeout, IDLE_WAIT_WALL_S)
            return self._real.select(cap)
        loop._advance(timeout)
        return []


class VirtualTimeEventLoop(asyncio.SelectorEventLoop):
    """A selector event loop on a virtual clock that jumps to the next timer when idle."""

    speed_name: Speed = "fast"

    def __init__(self, start_s: float = VIRTUAL_START_S) -> None:
        self._virtual_now_s = float(start_s)
        self._executor_jobs = 0
        super().__init__(selector=_VirtualSelector(self))
        self.virtual_start_s = self._virtual_now_s
        self.wall_start_s = time.monotonic()

    def time(self) -> float:
        return self._virtual_now_s

    def _advance(self, dt_s: float) -> None:
        self._virtual_now_s += dt_s

    def run_in_executor(
        self, executor: Executor | None, func: Callable[[*Ts], T], *args: *Ts
    ) -> asyncio.Future[T]:
        fut = super().run_in_executor(executor, func, *args)
        self._executor_jobs += 1
        fut.add_done_callback(self._executor_job_done)
        return fut

    def _executor_job_done(self, _fut: asyncio.Future[Any]) -> None:
        self._executor_jobs -= 1

    def stats(self) -> ClockStats:
        return ClockStats("fast", time.monotonic() - self.wall_start_s,
                          self._virtual_now_s - self.virtual_start_s)


class RealtimeEventLoop(asyncio.SelectorEventLoop):
    """The ordinary selector event loop; it only remembers when it started (for stats)."""

    speed_name: Speed = "realtime"

    def __init__(self) -> None:
        super().__init__()
        self.wall_start_s = time.monotonic()
        self.loop_start_s = self.time()

    def stats(self) -> ClockStats:
        return ClockStats("realtime", time.monotonic() - self.wall_start_s,
                          self.time() - self.loop_start_s)


def new_event_loop(speed: Speed) -> asyncio.AbstractEventLoop:
    """A fresh loop for ``--speed realtime`` (wall clock) or ``--speed fast`` (virtual clock)."""
    if speed == "realtime":
        return RealtimeEventLoop()
    if speed == "fast":
        return VirtualTimeEventLoop()
    raise ValueError(f"speed must be one of {', '.join(SPEEDS)}, got {speed!r}")


def clock_stats(loop: asyncio.AbstractEventLoop) -> ClockStats | None:
    """The loop's :class:`ClockStats`, or None for a loop not made by :func:`new_event_loop`."""
    if isinstance(loop, VirtualTimeEventLoop | RealtimeEventLoop):
        return loop.stats()
    return None


def run(main_coro: Coroutine[Any, Any, T], speed: Speed) -> T:
    """Like :func:`asyncio.run` on :func:`new_event_loop` (``asyncio.Runner``: cancel leftover
    tasks, shut down async generators and the default executor, close the loop)."""
    if speed not in SPEEDS:
        main_coro.close()
        raise ValueError(f"speed must be one of {', '.join(SPEEDS)}, got {speed!r}")
    with asyncio.Runner(loop_factory=lambda: new_event_loop(speed)) as runner:
        return runner.run(main_coro)
