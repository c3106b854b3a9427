"""`tether plot DIR`: the paper's figures of a finished run, from the world's data.

initial.png and final.png (configuration with graph and obstacles), error.png (not for a
free task: it has no goal),
fiedler.png, distances.png, trajectories.png (heading arrows at start and end).
Everything plotted comes from trajectory.npz and metrics.npz (the Fiedler value
and minimum distances as the world measured them); per-edge and per-robot
curves are the same formulas as the world's metrics, on the stored poses.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tether_core.geometry import norms, wrap_angles
from tether_core.sensing import close_pairs
from tether_recorder.scene import (
    BOUNDARY,
    FORMATION,
    GOAL,
    INFORMED,
    LINK,
    OBSTACLE,
    Scene,
)
from tether_world.runread import read_run

FIGURES = ("initial", "final", "error", "fiedler", "distances", "trajectories")
# All pairs are plotted up to this many agents; above, the watched edges only.
ALL_PAIRS_MAX = 12


def rgb(color: tuple[int, ...]) -> tuple[float, ...]:
    return tuple(c / 255 for c in color)


@dataclass
class Run:
    """A run directory's data."""

    path: Path
    scene: Scene
    t: np.ndarray
    pose: np.ndarray  # (T, N, 3)
    series: dict[str, np.ndarray]  # metrics.npz without t

    @classmethod
    def load(cls, path: Path) -> Run:
        """RunDirectoryError (exit 2) if ``path`` is not a finished run directory."""
        run = read_run(path)
        return cls(path, Scene.from_scenario(run.scenario), run.t, run.pose, run.series)


def plot_run(run_dir: Path, out: Path | None = None, dpi: int = 150) -> list[Path]:
    """Write every figure of ``run_dir`` into ``out`` (default DIR/figures); their paths."""
    run = Run.load(run_dir)
    out = out or run_dir / "figures"
    out.mkdir(parents=True, exist_ok=True)
    limits = _limits(run)
    written = []
    for name in FIGURES:
        if name == "error" and run.scene.kind == "free":
            continue  # a free task has no goal to be away from
        fig = _figure(square=name in ("initial", "final", "trajectories"))
        if name == "error":
            error(fig, run)
        else:
            ax = fig.add_subplot(1, 1, 1)
            if name in ("initial", "final"):
                k = 0 if name == "initial" else len(run.t) - 1
                configuration(ax, run, k, limits, f"{name} configuration")
            elif name == "fiedler":
                fiedler(ax, run)
            elif name == "distances":
                distances(ax, run)
            else:
                trajectories(ax, run, limits)
        path = out / f"{name}.png"
        fig.savefig(path, dpi=dpi, bbox_inches="tight")
        written.append(path)
    return written


def _figure(square: bool) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(6.0, 6.0) if square else (7.0, 4.0), layout="constrained")


def _limits(run: Run) -> tuple[float, float, float, float]:
    """A square around everything that moves or matters, within the workspace."""
    scene = run.scene
    points = [run.pose[:, :, :2].reshape(-1, 2), scene.obstacles]
    if scene.goal is not None:
        points.append(scene.goal[None])
    xy = np.concatenate([p for p in points if len(p)])
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    centre = (lo + hi) / 2
    half = min(max(float((hi - lo).max()) / 2 + scene.sensing_radius / 2, 1.0),
               scene.workspace_radius * 1.05)
    return centre[0] - half, centre[0] + half, centre[1] - half, centre[1] + half


def _scene(ax: Any, scene: Scene, limits: tuple[float, float, float, float]) -> None:
    """Workspace boundary, obstacles (dots) and goal, on equal axes."""
    from matplotlib.patches import Circle

    ax.add_patch(Circle((0, 0), scene.workspace_radius, fill=False, color=rgb(BOUNDARY), lw=1.2))
    if len(scene.obstacles):
        ax.plot(scene.obstacles[:, 0], scene.obstacles[:, 1], "o", color=rgb(OBSTACLE),
                ms=6, label="obstacles", zorder=4)
    if scene.goal is not None:
        ax.plot(*scene.goal, "*", color=rgb(GOAL), ms=12, label="goal p*", zorder=5)
        ax.annotate("", xytext=tuple(scene.goal),
                    xy=tuple(scene.goal + 0.5 * np.array([np.cos(scene.goal_heading),
                                                          np.sin(scene.goal_heading)])),
                    arrowprops={"arrowstyle": "->", "color": rgb(GOAL), "lw": 1.5})
    ax.set_xlim(limits[0], limits[1])
    ax.set_ylim(limits[2], limits[3])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def configuration(ax: Any, run: Run, k: int, limits: tuple[float, float, float, float],
                  title: str) -> None:
    """Agents (squares), communication links (d <= R), desired edges highlighted."""
    from matplotlib.collections import LineCollection

    scene = run.scene
    pos = run.pose[k, :, :2]
    _scene(ax, scene, limits)
    i, j = close_pairs(pos, scene.sensing_radius)
    ax.add_collection(LineCollection(list(np.stack([pos[i], pos[j]], axis=1)), colors=[rgb(LINK)],
                                     linewidths=0.8, label="communication link", zorder=2))
    if len(scene.edges):
        a, b = scene.edges[:, 0], scene.edges[:, 1]
        ax.add_collection(LineCollection(list(np.stack([pos[a], pos[b]], axis=1)),
                                         colors=[rgb(FORMATION)], linewidths=2.0,
                                         label="desired edge", zorder=3))
    _agents(ax, scene, pos, run.pose[k, :, 2])
    ax.set_title(f"{scene.name}: {title} (t = {run.t[k]:.1f} s)")
    ax.legend(loc="upper right", fontsize=7)


def _agents(ax: Any, scene: Scene, pos: np.ndarray, heading: np.ndarray) -> None:
    followers = ~scene.informed
    ax.plot(pos[followers, 0], pos[followers, 1], "s", color="tab:blue", ms=6,
            label="agents" if not scene.informed.any() else "followers", zorder=6)
    if scene.informed.any():
        ax.plot(pos[scene.informed, 0], pos[scene.informed, 1], "s", color=rgb(INFORMED),
                ms=7, label="informed", zorder=6)
    if scene.unicycle.any():
        u = scene.unicycle
        ax.quiver(pos[u, 0], pos[u, 1], np.cos(heading[u]), np.sin(heading[u]), angles="xy",
                  scale_units="xy", scale=1 / (0.3 * scene.sensing_radius), width=0.004,
                  color="k", zorder=7)


def error(fig: Any, run: Run) -> None:
    """Formation: |q_i - q_j - c_ij| per desired edge and their sum of squares; rendezvous:
    distance to p* and heading error theta_i - theta* per robot (the paper's two panels)."""
    scene, t, pose = run.scene, run.t, run.pose
    if scene.kind == "formation" and scene.shape is not None and len(scene.edges):
        ax = fig.add_subplot(1, 1, 1)
        a, b = scene.edges[:, 0], scene.edges[:, 1]
        c = scene.shape[a] - scene.shape[b]
        e = norms((pose[:, a, :2] - pose[:, b, :2] - c[None]).reshape(-1, 2)).reshape(len(t), -1)
        ax.semilogy(t, np.maximum(e, 1e-12), lw=0.8, alpha=0.7)
        ax.semilogy(t, np.maximum(run.series["error"], 1e-12), "k", lw=2.0,
                    label="error Σ|q_i - q_j - c_ij|²")
        ax.set_ylabel("|q_i - q_j - c_ij| per desired edge (m)")
        ax.set_title(f"{scene.name}: formation error")
        ax.legend(fontsize=8)
    else:
        ax, ax2 = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)
        goal = scene.goal if scene.goal is not None else np.zeros(2)
        distance = norms((pose[:, :, :2] - goal).reshape(-1, 2)).reshape(len(t), -1)
        heading = wrap_angles(pose[:, :, 2] - scene.goal_heading)
        for k, name in enumerate(scene.agent_ids):
            style = "-" if scene.informed[k] else "-."
            ax.plot(t, distance[:, k], style, lw=1.2, label=name)
            ax2.plot(t, heading[:, k], style, lw=1.2)
        ax.set_ylabel("|p_i - p*| (m)")
        ax.set_title(f"{scene.name}: distance to the destination and heading error")
        ax2.set_ylabel("θ_i - θ* (rad)")
        ax2.set_xlabel("t (s)")
        if scene.n <= 12:
            ax.legend(fontsize=7, ncol=2)
        return
    ax.set_xlabel("t (s)")


def fiedler(ax: Any, run: Run) -> None:
    """λ2 of the proximity graph at each instant (circles), as the world measured it."""
    lam = run.series["fiedler"]
    every = max(1, len(lam) // 100)
    ax.plot(run.t, lam, "-", color="tab:blue", lw=1.0)
    ax.plot(run.t[::every], lam[::every], "o", mfc="none", color="tab:blue", ms=4,
            label="λ2 (Fiedler value)")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("λ2")
    ax.set_title(f"{run.scene.name}: Fiedler value of the graph Laplacian "
                 f"(min {np.nanmin(lam):.3g})")
    ax.legend(fontsize=8)


def distances(ax: Any, run: Run) -> None:
    """Inter-agent distances over time: every pair for small groups, else the desired (or
    initial) edges; with R, R - δ2 and δ1, and the world's minimum pair distance."""
    scene, pose = run.scene, run.pose
    if scene.n <= ALL_PAIRS_MAX:
        a, b = np.triu_indices(scene.n, 1)
        what = "every pair"
    elif len(scene.edges):
        a, b = scene.edges[:, 0], scene.edges[:, 1]
        what = "desired edges"
    else:
        a, b = close_pairs(pose[0, :, :2], scene.sensing_radius)
        what = "initial edges"
    d = norms((pose[:, b, :2] - pose[:, a, :2]).reshape(-1, 2)).reshape(len(run.t), -1)
    ax.plot(run.t, d, lw=0.8, alpha=0.8)
    ax.plot(run.t, run.series["min_pair_distance"], "k--", lw=1.5, label="min pair distance")
    ax.axhline(scene.sensing_radius, color="r", lw=1.2, label=f"R = {scene.sensing_radius:g} m")
    ax.axhline(scene.sensing_radius - scene.connectivity_buffer, color="orange", lw=1.0,
               ls=":", label="R - δ2")
    ax.axhline(scene.collision_buffer, color="gray", lw=1.0, ls=":", label="δ1")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("distance (m)")
    ax.set_title(f"{scene.name}: inter-agent distances ({what})")
    ax.legend(fontsize=7, loc="upper right")


def trajectories(ax: Any, run: Run, limits: tuple[float, float, float, float]) -> None:
    """Paths (informed: solid, followers: dash-dot), headings at start and end."""
    scene, pose = run.scene, run.pose
    _scene(ax, scene, limits)
    for k in range(scene.n):
        style = "-" if scene.informed[k] or not scene.informed.any() else "-."
        ax.plot(pose[:, k, 0], pose[:, k, 1], style, lw=1.0, zorder=3)
    ax.plot(pose[0, :, 0], pose[0, :, 1], "s", mfc="none", color="k", ms=5, label="start",
            zorder=6)
    ax.plot(pose[-1, :, 0], pose[-1, :, 1], "s", color="k", ms=5, label="end", zorder=6)
    if scene.unicycle.any():
        u = scene.unicycle
        for k, color in ((0, "tab:green"), (-1, "tab:red")):
            ax.quiver(pose[k, u, 0], pose[k, u, 1], np.cos(pose[k, u, 2]), np.sin(pose[k, u, 2]),
                      angles="xy", scale_units="xy", scale=1 / (0.3 * scene.sensing_radius),
                      width=0.005, color=color, zorder=7)
    ax.set_title(f"{scene.name}: trajectories")
    ax.legend(loc="upper right", fontsize=7)
