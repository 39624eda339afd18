"""``stt-offboard plot LOG [-o PNG]``: one PNG of a flight log (matplotlib Agg, imported lazily).

Left: the top view (east right, north up) with the vehicle's path, the tube's centre path and
its radius circles about every second, and the nearest obstacles (``obs{k}_*`` columns) at the
same instants; below it a 3D view (up = −d) when the altitude varies. Right, against time since
the first tick: radius, clearance, the funnel errors, the acceleration command per NED axis and
the loop period. Supervisor/mode/failsafe events are vertical lines on every time panel. A panel
whose columns are missing or all NaN says "no data". Like ``sim/plot.py``: a private Figure and
Agg canvas, no pyplot, no GUI backend.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from stt_offboard.flightlog.reader import FlightLog, read_flight_log
from stt_offboard.flightlog.writer import FlightLogError

__all__ = ["MARK_EVENT_PREFIXES", "plot_flight_log", "register"]

# Events drawn as vertical lines: kinds starting with one of these.
MARK_EVENT_PREFIXES: tuple[str, ...] = ("state", "supervisor", "mode", "failsafe", "fault",
                                        "transition", "leg", "finish", "crash")
N_OBSTACLES = 3
CIRCLE_EVERY_S = 1.0


def _col(log: FlightLog, name: str) -> np.ndarray | None:
    """The column if it exists and has a finite value, else None."""
    return log.ticks[name] if log.has(name) else None


def _no_data(ax: Any, what: str) -> None:
    ax.text(0.5, 0.5, f"{what}: no data", ha="center", va="center", transform=ax.transAxes,
            color="0.4")


def _snapshots(t: np.ndarray, every_s: float = CIRCLE_EVERY_S) -> np.ndarray:
    if t.size == 0:
        return np.zeros(0, dtype=int)
    marks = np.arange(t[0], t[-1] + 1e-9, every_s)
    return np.unique(np.clip(np.searchsorted(t, marks), 0, t.size - 1))


def _marked_events(log: FlightLog, t0: float,
                   prefixes: Sequence[str]) -> list[tuple[float, str]]:
    out = []
    for e in log.events:
        kind = str(e.get("kind", ""))
        t = e.get("t_s")
        if not kind.startswith(tuple(prefixes)) or not isinstance(t, int | float):
            continue
        if not math.isfinite(t):
            continue
        detail = next((str(e[k]) for k in ("to", "state", "mode", "reason") if k in e), "")
        out.append((float(t) - t0, f"{kind} {detail}".strip()))
    return out


def plot_flight_log(log: FlightLog, out_png: str | Path, *,
                    mark_event_prefixes: Sequence[str] = MARK_EVENT_PREFIXES) -> Path:
    """Save the flight log's plot to ``out_png`` and return its path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    t_abs = log.ticks.get("t_s", np.zeros(0))
    t0 = float(t_abs[0]) if t_abs.size else 0.0
    t = t_abs - t0
    fig = Figure(figsize=(16, 11), dpi=100)
    FigureCanvasAgg(fig)
    fig.suptitle(_title(log))
    d = _col(log, "pos_d_m")
    has_3d = d is not None and float(np.nanmax(d) - np.nanmin(d)) > 0.05
    grid = fig.add_gridspec(5, 3)
    ax_top = fig.add_subplot(grid[:3, :2] if has_3d else grid[:, :2])
    _plot_top(ax_top, log, t)
    if has_3d:
        _plot_3d(fig.add_subplot(grid[3:, :2], projection="3d"), log, t)
    panels = [fig.add_subplot(grid[i, 2]) for i in range(5)]
    for ax in panels[1:]:
        ax.sharex(panels[0])
    _series(panels[0], log, t, [("radius_m", "ρ radius")], "radius [m]")
    _series(panels[1], log, t, [("clearance_m", "clearance")], "clearance [m]", zero_line=True)
    _series(panels[2], log, t, [("e1", "e₁"), ("e2_max", "max |e₂|")], "funnel error",
            clip=2.0, one_line=True)
    _series(panels[3], log, t, [("accel_n_mps2", "a_n"), ("accel_e_mps2", "a_e"),
                                ("accel_d_mps2", "a_d")], "command [m/s²]")
    _series(panels[4], log, t, [("period_ms", "period"), ("pose_age_ms", "pose age")],
            "loop [ms]")
    panels[4].set_xlabel("t since first tick [s]")
    marks = _marked_events(log, t0, mark_event_prefixes)
    for i, ax in enumerate(panels):
        for tm, label in marks:
            ax.axvline(tm, color="k", ls=":", lw=0.7, alpha=0.7)
            if i == 0:
                ax.text(tm, 1.0, label, transform=ax.get_xaxis_transform(), rotation=90,
                        va="top", ha="right", fontsize=6, color="0.3")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, format="png")
    return out


def _title(log: FlightLog) -> str:
    head = f"{log.path.name}: {len(log)} ticks"
    if log.summary is None:
        return head + "  [no summary: run killed or still running]"
    items = [f"{k} = {v:.3g}" if isinstance(v, float) else f"{k} = {v}"
             for k, v in log.summary.items() if isinstance(v, bool | int | float | str)]
    return head + "  [" + "; ".join(items[:6]) + "]"


def _series(ax: Any, log: FlightLog, t: np.ndarray, cols: list[tuple[str, str]], ylabel: str,
            *, clip: float | None = None, zero_line: bool = False,
            one_line: bool = False) -> None:
    drawn = False
    for name, label in cols:
        y = _col(log, name)
        if y is None:
            continue
        ax.plot(t, np.minimum(y, clip) if clip is not None else y, lw=0.9, label=label)
        drawn = True
    ax.set_ylabel(ylabel)
    if not drawn:
        _no_data(ax, ", ".join(n for n, _ in cols))
        return
    if zero_line:
        ax.axhline(0.0, color="r", ls="--", lw=0.8)
    if one_line:
        ax.axhline(1.0, color="r", ls="--", lw=0.8)
    ax.legend(loc="upper right", fontsize=7)


def _obstacles(log: FlightLog) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    out = []
    for k in range(N_OBSTACLES):
        cols = [_col(log, f"obs{k}_{a}") for a in ("n_m", "e_m", "d_m", "r_m")]
        n, e, d, r = cols
        if n is None or e is None or r is None:
            continue
        out.append((n, e, d if d is not None else np.full_like(n, np.nan), r))
    return out


def _plot_top(ax: Any, log: FlightLog, t: np.ndarray) -> None:
    from matplotlib.patches import Circle

    n, e = _col(log, "pos_n_m"), _col(log, "pos_e_m")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    if n is None or e is None:
        _no_data(ax, "pos_n_m, pos_e_m")
        return
    snaps = _snapshots(t)
    cmap = _cmap(len(snaps))
    cn, ce, cr = _col(log, "centre_n_m"), _col(log, "centre_e_m"), _col(log, "radius_m")
    tube = None if cn is None or ce is None or cr is None else (cn, ce, cr)
    obstacles = _obstacles(log)
    for on, oe, _od, _or in obstacles:
        ax.plot(oe, on, color="0.6", lw=0.6, ls="--")
    for i, k in enumerate(snaps):
        col = cmap[i]
        if tube is not None and np.all(np.isfinite([a[k] for a in tube])):
            ax.add_patch(Circle((tube[1][k], tube[0][k]), tube[2][k], fill=False, ec=col,
                                lw=1.2))
        for on, oe, _od, orad in obstacles:
            if np.isfinite(on[k]) and np.isfinite(oe[k]) and np.isfinite(orad[k]):
                ax.add_patch(Circle((oe[k], on[k]), orad[k], fc=col, ec=col, alpha=0.25))
        ax.plot(e[k], n[k], "o", color=col, ms=3)
    if tube is not None:
        ax.plot(tube[1], tube[0], "k:", lw=0.9, label="tube centre (circles: radius, ~1 s apart)")
    else:
        _no_data(ax, "tube (centre_*, radius_m)")
    ax.plot(e, n, "k-", lw=1.3, label="vehicle")
    ok = np.isfinite(e) & np.isfinite(n)
    if np.any(ok):
        ax.plot(e[ok][0], n[ok][0], "g^", ms=8, label="first tick")
        ax.plot(e[ok][-1], n[ok][-1], "bs", ms=7, label="last tick")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="upper left", fontsize=7)
    ax.grid(alpha=0.3)


def _plot_3d(ax: Any, log: FlightLog, t: np.ndarray) -> None:
    n, e, d = _col(log, "pos_n_m"), _col(log, "pos_e_m"), _col(log, "pos_d_m")
    if n is None or e is None or d is None:
        return
    ax.plot(e, n, -d, "k-", lw=1.2, label="vehicle")
    cn, ce, cd = _col(log, "centre_n_m"), _col(log, "centre_e_m"), _col(log, "centre_d_m")
    if cn is not None and ce is not None and cd is not None:
        ax.plot(ce, cn, -cd, "k:", lw=0.8, label="tube centre")
    snaps = _snapshots(t)
    cmap = _cmap(len(snaps))
    for on, oe, od, orad in _obstacles(log):
        for i, k in enumerate(snaps):
            if np.isfinite(on[k]) and np.isfinite(oe[k]) and np.isfinite(od[k]):
                ax.scatter(oe[k], on[k], -od[k], color=cmap[i], s=max(4.0, 60.0 * orad[k] ** 2),
                           alpha=0.4)
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_zlabel("up [m]")
    ax.legend(loc="upper left", fontsize=7)


def _cmap(n: int) -> list[Any]:
    from matplotlib import colormaps

    cm = colormaps["viridis"]
    return [cm(x) for x in np.linspace(0.0, 0.9, max(n, 1))]


# ---------------------------------------------------------------------------- command line
def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "plot", help="plot a flight log directory to a PNG (docs/flight_log.md)")
    p.add_argument("log", help="flight log directory (<log.dir>/<UTC stamp>_<mission>)")
    p.add_argument("-o", "--out", help="PNG to write (default: LOG/plot.png)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        log = read_flight_log(args.log)
    except FlightLogError as exc:
        print(f"stt-offboard plot: {exc}")
        return 2
    out = plot_flight_log(log, args.out or Path(args.log) / "plot.png")
    print(f"wrote {out}")
    return 0
