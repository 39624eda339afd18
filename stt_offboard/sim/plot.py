"""PNG plots of a simulated mission (matplotlib, Agg canvas, imported lazily).

2D: the trajectory, the obstacles' paths, the tube Γ(t) and the obstacles as circles at a few
times, plus e₁(t) and ρ(t). 3D: trajectory and tube-centre path in 3D, x/y/z against time with
the tube's bounds σ_i ± ρ, plus e₁(t) and ρ(t). No pyplot: a private Figure + Agg canvas, so it
is safe in threads and never touches a GUI backend.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from stt_offboard.sim.types import SimResult

if TYPE_CHECKING:
    from stt_offboard.sim.scenarios import Scenario


def _snapshot_indices(n: int, t_s: np.ndarray, t_c_s: float, count: int = 6) -> list[int]:
    times = np.linspace(0.0, min(t_c_s, float(t_s[-1])), count)
    return sorted({int(np.argmin(np.abs(t_s - t))) for t in times if n})


def _obstacle_paths(scenario: Scenario, t_s: np.ndarray) -> np.ndarray:
    """(k, m, n) obstacle centres at the recorded times."""
    return np.stack([scenario.obstacles.at(float(t)).centres_m for t in t_s])


def plot_result(scenario: Scenario, result: SimResult, path: str | Path,
                title: str | None = None) -> Path:
    """Save the mission plot to ``path`` (PNG) and return the path."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    dim = scenario.task.dim
    tr = result.traces
    t = result.t_s
    fig = Figure(figsize=(14, 8), dpi=100)
    FigureCanvasAgg(fig)
    head = title or f"{scenario.name}: {result.method}"
    status = "OK" if result.failure == "" else result.failure.upper()
    fig.suptitle(f"{head}  [{status}; min clearance {result.min_clearance_m:.2f} m]")
    grid = fig.add_gridspec(3, 3)
    if dim == 2:
        ax = fig.add_subplot(grid[:, :2])
        _plot_2d(ax, scenario, result)
    else:
        ax3 = fig.add_subplot(grid[:2, :2], projection="3d")
        _plot_3d(ax3, scenario, result)
        axz = fig.add_subplot(grid[2, :2])
        _plot_axes_vs_time(axz, scenario, result)
    ax_e = fig.add_subplot(grid[0, 2])
    ax_r = fig.add_subplot(grid[1, 2])
    ax_c = fig.add_subplot(grid[2, 2])
    if "e1" in tr and tr["e1"].size:
        k = tr["e1"].shape[0]
        # e₁ relative to the ball the funnel tracked: Γ, or near t_c Γ' ⊆ Γ (C8)
        ax_e.plot(tr["t_s"][:k], np.minimum(tr["e1"], 2.0), lw=1.0,
                  label="e₁ = ‖x − σ'‖/ρ' (tracked ball)")
        if "e2_max" in tr and np.any(tr["e2_max"] > 0):
            ax_e.plot(tr["t_s"][:k], np.minimum(tr["e2_max"], 2.0), lw=0.8, alpha=0.7,
                      label="max |e₂|")
        ax_e.axhline(1.0, color="r", ls="--", lw=0.8)
        ax_e.legend(loc="upper right", fontsize=8)
        ax_r.plot(tr["t_s"][:k], tr["radius_m"], lw=1.0, label="ρ(t)")
        ax_r.plot(tr["t_s"][:k], np.linalg.norm(tr["centre_velocity_mps"], axis=1), lw=0.8,
                  alpha=0.7, label="‖σ̇‖ [m/s]")
        ax_r.legend(loc="upper right", fontsize=8)
    ax_e.set_ylabel("funnel error")
    ax_r.set_ylabel("tube")
    ax_c.plot(t, np.linalg.norm(result.command, axis=1), lw=0.8)
    ax_c.set_ylabel("‖command‖")
    ax_c.set_xlabel("t [s]")
    for a in (ax_e, ax_r, ax_c):
        a.axvline(scenario.task.t_c_s, color="k", ls=":", lw=0.8)
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, format="png")
    return out


def _plot_2d(ax: Any, scenario: Scenario, result: SimResult) -> None:
    from matplotlib.patches import Circle

    task = scenario.task
    t = result.t_s
    paths = _obstacle_paths(scenario, t)
    for j in range(paths.shape[1]):
        ax.plot(paths[:, j, 0], paths[:, j, 1], color="0.6", lw=0.6, ls="--")
    s_xy = (task.start_m[0], task.start_m[1])
    t_xy = (task.target_m[0], task.target_m[1])
    ax.add_patch(Circle(s_xy, task.start_radius_m, fc="g", alpha=0.15, label="S"))
    ax.add_patch(Circle(t_xy, task.target_radius_m, fc="b", alpha=0.15, label="T"))
    tr = result.traces
    snaps = _snapshot_indices(len(t), t, task.t_c_s)
    cmap = _cmap(len(snaps))
    for i, k in enumerate(snaps):
        col = cmap[i]
        obs = scenario.obstacles.at(float(t[k]))
        for c, r in zip(obs.centres_m, obs.radii_m, strict=True):
            ax.add_patch(Circle(c, r, fc=col, ec=col, alpha=0.25))
        if "centre_m" in tr and k < tr["centre_m"].shape[0]:
            ax.add_patch(Circle(tr["centre_m"][k], tr["radius_m"][k], fill=False, ec=col,
                                lw=1.5))
            ax.plot(*result.position_m[k], "o", color=col, ms=4, label=f"t = {t[k]:.1f} s")
    if "centre_m" in tr:
        ax.plot(tr["centre_m"][:, 0], tr["centre_m"][:, 1], "k:", lw=0.8, label="tube centre")
    ax.plot(result.position_m[:, 0], result.position_m[:, 1], "k-", lw=1.2, label="vehicle")
    ax.set_aspect("equal")
    ax.set_xlim(scenario.arena_lo_m, scenario.arena_hi_m)
    ax.set_ylim(scenario.arena_lo_m, scenario.arena_hi_m)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper left", fontsize=7)


def _plot_3d(ax: Any, scenario: Scenario, result: SimResult) -> None:
    t = result.t_s
    paths = _obstacle_paths(scenario, t)
    for j in range(paths.shape[1]):
        ax.plot(paths[:, j, 0], paths[:, j, 1], paths[:, j, 2], color="0.6", lw=0.6, ls="--")
    tr = result.traces
    snaps = _snapshot_indices(len(t), t, scenario.task.t_c_s)
    cmap = _cmap(len(snaps))
    u, v = np.mgrid[0 : 2 * np.pi : 16j, 0 : np.pi : 8j]
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)])
    for i, k in enumerate(snaps):
        obs = scenario.obstacles.at(float(t[k]))
        for c, r in zip(obs.centres_m, obs.radii_m, strict=True):
            ax.plot_wireframe(*(c[:, None, None] + r * sphere), color=cmap[i], lw=0.3, alpha=0.4)
        ax.scatter(*result.position_m[k], color=cmap[i], s=12)
    if "centre_m" in tr:
        c = tr["centre_m"]
        ax.plot(c[:, 0], c[:, 1], c[:, 2], "k:", lw=0.8, label="tube centre")
    p = result.position_m
    ax.plot(p[:, 0], p[:, 1], p[:, 2], "k-", lw=1.2, label="vehicle")
    ax.scatter(*scenario.task.start_m, color="g", s=40, label="s")
    ax.scatter(*scenario.task.target_m, color="b", s=40, label="η")
    lo, hi = scenario.arena_lo_m, scenario.arena_hi_m
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_zlim(lo, hi)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="upper left", fontsize=7)


def _plot_axes_vs_time(ax: Any, scenario: Scenario, result: SimResult) -> None:
    tr = result.traces
    t = result.t_s
    for i, name in enumerate("xyz"):
        col = f"C{i}"
        ax.plot(t, result.position_m[:, i], color=col, lw=1.0, label=name)
        if "centre_m" in tr:
            k = tr["centre_m"].shape[0]
            c, r = tr["centre_m"][:, i], tr["radius_m"]
            ax.fill_between(tr["t_s"][:k], c - r, c + r, color=col, alpha=0.15)
    ax.axvline(scenario.task.t_c_s, color="k", ls=":", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("position [m] (band: σ_i ± ρ)")
    ax.legend(loc="upper left", fontsize=7, ncol=3)
    ax.grid(alpha=0.3)


def _cmap(n: int) -> list[Any]:
    from matplotlib import colormaps

    cm = colormaps["viridis"]
    return [cm(x) for x in np.linspace(0.0, 0.9, max(n, 1))]
