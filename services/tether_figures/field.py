"""`tether field`: an agent's potential field phi_i over the workspace.

For each point p of a grid over the workspace disk, agent i is put at p with
everyone else where they are (the scenario's start, or a run's tick), its
sensor reading at p is built exactly as the world builds one (neighbours and
obstacles within the sensing radius, the nearest boundary point, its heading,
its position if informed), and the agent's own law evaluates phi_i and its
gradient there: formation_phi for formation agents, dipolar_phi for the
informed robot, consensus_phi for followers (tether_core). The picture is
the paper's example field: the minimum at the agent's goal, phi = 1 on the
constraints (a formation neighbour out of range, an obstacle, the boundary).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tether_agent.laws import formation_params, rendezvous_params
from tether_agent.team import agent_info
from tether_core.formation import formation_phi
from tether_core.reading import SensorReading
from tether_core.rendezvous import consensus_phi, dipolar_phi
from tether_recorder.scene import MAP, Scene

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario


@dataclass
class Field:
    """phi_i and -grad phi_i on a grid; NaN outside the workspace."""

    scene: Scene
    agent: int
    tick: int
    pose: np.ndarray  # (N, 3): everyone's pose; agent's own row is where it really is
    x: np.ndarray  # (W,)
    y: np.ndarray  # (H,)
    phi: np.ndarray  # (H, W)
    flow: np.ndarray  # (H, W, 2): -grad phi
    law: str

    @property
    def agent_id(self) -> str:
        return self.scene.agent_ids[self.agent]


def window(scene: Scene, agent: int, pose: np.ndarray, full: bool) -> tuple[float, ...]:
    """(xmin, xmax, ymin, ymax): the workspace, or for a formation agent (unless ``full``)
    the square where phi_i < 1 can be: within R of each formation neighbour."""
    r = scene.workspace_radius
    mates = np.unique(scene.edges[(scene.edges == agent).any(axis=1)])
    mates = mates[mates != agent]
    if full or scene.kind != "formation" or not len(mates):
        return -r, r, -r, r
    centre = pose[mates, :2].mean(axis=0)
    half = 1.25 * scene.sensing_radius + float(np.ptp(pose[mates, :2], axis=0).max()) / 2
    half = min(half, r)
    cx = float(np.clip(centre[0], -r + half, r - half))
    cy = float(np.clip(centre[1], -r + half, r - half))
    return cx - half, cx + half, cy - half, cy + half


def compute_field(scenario: Scenario, agent_id: str, pose: np.ndarray, tick: int = 0,
                  resolution: int = 200, full: bool = False) -> Field:
    """phi_i of ``agent_id`` with the others at ``pose`` (N, 3), on a grid over
    :func:`window`."""
    from scipy.spatial import cKDTree

    scene = Scene.from_scenario(scenario)
    i = scene.agent_ids.index(agent_id)
    r = scene.workspace_radius
    x0, x1, y0, y1 = window(scene, i, pose, full)
    x = np.linspace(x0, x1, resolution)
    y = np.linspace(y0, y1, resolution)
    gx, gy = np.meshgrid(x, y)
    points = np.stack([gx.ravel(), gy.ravel()], axis=1)
    inside = np.hypot(points[:, 0], points[:, 1]) < r
    others = np.delete(np.arange(scene.n), i)
    tree = cKDTree(pose[others, :2]) if len(others) else None
    obstacles = cKDTree(scene.obstacles) if len(scene.obstacles) else None
    law, evaluate = _law(scenario, scene, agent_id, i)
    phi = np.full(len(points), np.nan)
    flow = np.full((len(points), 2), np.nan)
    heading = float(pose[i, 2])
    for k in np.flatnonzero(inside):
        p = points[k]
        near = sorted(tree.query_ball_point(p, scene.sensing_radius)) if tree else []
        near = [j for j in near
                if np.hypot(*(pose[others[j], :2] - p)) <= scene.sensing_radius]
        seen = [int(others[j]) for j in near]  # agent order, as the sensor lists them
        obst = sorted(obstacles.query_ball_point(p, scene.sensing_radius)) if obstacles else []
        d = float(np.hypot(*p))
        boundary = (p * (r / d - 1.0)).tolist() if d > 0 else [r, 0.0]
        reading = SensorReading(
            tick=tick, t=tick * scene.dt,
            neighbor_ids=tuple(scene.agent_ids[j] for j in seen),
            neighbor_rel=(pose[seen, :2] - p).tolist(),
            neighbor_heading=[0.0] * len(seen),
            obstacle_rel=(scene.obstacles[obst] - p).tolist(),
            boundary=boundary, heading=heading,
            position=p.tolist() if scene.informed[i] else None)
        value, dx, dy = evaluate(reading)
        phi[k] = value
        flow[k] = (-dx, -dy)
    shape = (len(y), len(x))
    return Field(scene, i, tick, pose, x, y, phi.reshape(shape), flow.reshape(*shape, 2), law)


def _law(scenario: Scenario, scene: Scene, agent_id: str, i: int) -> tuple[str, Any]:
    info = agent_info(scenario, i)
    if scene.kind == "formation":
        fp = formation_params(info)
        return "formation", lambda reading: formation_phi(reading, fp)
    rp = rendezvous_params(info)
    if scene.informed[i]:
        return "dipolar", lambda reading: dipolar_phi(reading, rp)
    return "consensus", lambda reading: consensus_phi(reading, rp)


def render_png(field: Field, out: Path, dpi: int = 150, flow: bool = True) -> Path:
    """Filled contours of phi_i, flow lines of -grad phi_i, the scene and the agents."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    scene, pose = field.scene, field.pose
    fig = Figure(figsize=(6.8, 6.0), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    # Far from its goal phi_i is close to 1 everywhere: spread the colours over what is there.
    low = float(np.nanmin(field.phi)) if np.isfinite(field.phi).any() else 0.0
    low = min(low, 0.99)
    levels = np.linspace(low, 1.0, 21)
    filled = ax.contourf(field.x, field.y, field.phi, levels=levels, cmap="viridis")
    ax.contour(field.x, field.y, field.phi, levels=levels[1:-1:2], colors="k",
               linewidths=0.3, alpha=0.5)
    fig.colorbar(filled, ax=ax, label=f"φ_{field.agent_id}", shrink=0.85)
    if flow:
        u, v = np.nan_to_num(field.flow[..., 0]), np.nan_to_num(field.flow[..., 1])
        ax.streamplot(field.x, field.y, u, v, color="w", linewidth=0.5, density=1.2,
                      arrowsize=0.6)
    ax.add_patch(Circle((0, 0), scene.workspace_radius, fill=False, color="k", lw=1.2))
    if len(scene.obstacles):
        ax.plot(scene.obstacles[:, 0], scene.obstacles[:, 1], "o", color="tab:red", ms=5,
                label="obstacles")
    others = np.delete(np.arange(scene.n), field.agent)
    mates = np.unique(scene.edges[(scene.edges == field.agent).any(axis=1)])
    mates = mates[mates != field.agent]
    ax.plot(pose[others, 0], pose[others, 1], "s", color="w", mec="k", ms=5, label="others")
    if len(mates):
        ax.plot(pose[mates, 0], pose[mates, 1], "s", color="tab:green", mec="k", ms=6,
                label="formation neighbours")
    ax.plot(*pose[field.agent, :2], "*", color="tab:orange", mec="k", ms=13,
            label=f"{field.agent_id} (now)")
    if scene.goal is not None and scene.informed[field.agent]:
        ax.plot(*scene.goal, "P", color="tab:pink", mec="k", ms=9, label="goal p*")
    ax.set_xlim(field.x[0], field.x[-1])
    ax.set_ylim(field.y[0], field.y[-1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{scene.name}: {field.law} field φ_{field.agent_id} at tick {field.tick}")
    ax.legend(loc="lower right", fontsize=7)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi, bbox_inches="tight")
    return out


def log_rerun(field: Field, rec: Any) -> None:
    """The field as a colour image under the map (world coordinates), with the scene."""
    import matplotlib as mpl
    import rerun as rr

    from tether_recorder.scene import log_scene

    scene = field.scene
    log_scene(rec, scene)
    rgba = mpl.colormaps["viridis"](np.nan_to_num(field.phi, nan=0.0))
    rgba[..., 3] = np.where(np.isnan(field.phi), 0.0, 1.0)
    image = (rgba * 255).astype(np.uint8)
    dx = float(field.x[1] - field.x[0])
    dy = float(field.y[1] - field.y[0])
    # Pixel (u, v) covers x[u] +- dx/2, y[v] +- dy/2: row 0 is the lowest y.
    rec.log(f"{MAP}/field", rr.Transform3D(
        translation=[float(field.x[0]) - dx / 2, float(field.y[0]) - dy / 2, 0.0],
        scale=[dx, dy, 1.0]), static=True)
    rec.log(f"{MAP}/field", rr.Image(image, draw_order=-10.0), static=True)
    rec.log("field/phi", rr.Tensor(field.phi, dim_names=["y", "x"]), static=True)
    pose = field.pose
    rec.log(f"{MAP}/agents", rr.Points2D(pose[:, :2], radii=0.5 * scene.collision_buffer,
                                        colors=scene.agent_colors(),
                                        labels=list(scene.agent_ids)), static=True)
