"""Cross-field checks of a scenario that parsed: every problem, each with its field path.

`check_scenario` never stops at the first problem; it skips only the checks
whose inputs are already known to be broken (e.g. no connectivity check when
a start has the wrong length), so that one mistake is not reported five times.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Iterable, Sequence

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from tether_core.errors import Problem

from .faults import KillAgent, StallAgent
from .scenario import MAX_TICK_AGENTS, FormationTask, FreeTask, RendezvousTask, Scenario

Add = Callable[[Problem], None]

_PLAIN_KEY = re.compile(r"^[A-Za-z0-9_-]+$")
_TASK_DYNAMICS = {"formation": "single_integrator", "rendezvous": "unicycle"}
_START_LENGTH = {"single_integrator": (2, "[x, y]"), "unicycle": (3, "[x, y, theta]")}


def format_path(loc: Iterable[str | int]) -> str:
    """`('agents', 3, 'start')` -> `agents[3].start`; odd mapping keys are quoted."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif _PLAIN_KEY.match(part):
            out += f".{part}" if out else part
        else:
            out += f"[{json.dumps(part)}]"
    return out


def _pt(p: Sequence[float]) -> str:
    return "(" + ", ".join(f"{v:g}" for v in p) + ")"


def _names(ids: Sequence[str], limit: int = 5) -> str:
    shown = ", ".join(ids[:limit])
    return shown + (f" and {len(ids) - limit} more" if len(ids) > limit else "")


def check_scenario(s: Scenario) -> list[Problem]:
    """Every cross-field problem of `s`, section by section; [] when the scenario can run."""
    problems: list[Problem] = []
    add = problems.append
    index = _check_agents(s, add)
    _check_world(s, add)
    if isinstance(s.task, FormationTask):
        _check_formation(s, s.task, index, add)
    else:
        _check_rendezvous(s, s.task, index, add)
    _check_starts(s, index, add)
    _check_placement(s, add)
    _check_faults(s, index, add)
    if s.time.ticks * len(s.agents) > MAX_TICK_AGENTS:
        add(Problem(
            "time.duration",
            f"{s.time.ticks} ticks for {len(s.agents)} agents make "
            f"{s.time.ticks * len(s.agents)} poses, more than the {MAX_TICK_AGENTS} a trajectory "
            "may hold; shorten the duration, enlarge dt or use fewer agents",
        ))
    # Section by section (time, world, task, agents, placement), in the schema's order.
    order = {"time": 0, "world": 1, "task": 2, "agents": 3, "placement": 4}
    problems.sort(key=lambda p: order.get(re.split(r"[.\[]", p.path)[0], 5))
    return problems


def _check_faults(s: Scenario, index: dict[str, int], add: Add) -> None:
    """Faults name agents of the scenario and happen within the run."""
    duration = s.time.duration
    for k, fault in enumerate(s.faults):
        where = f"faults[{k}]"
        named = (fault.agents if fault.kind == "partition" else
                 [] if fault.agent is None else [fault.agent])
        field = "agents" if fault.kind == "partition" else "agent"
        for j, agent in enumerate(named):
            path = f"{where}.{field}" + (f"[{j}]" if fault.kind == "partition" else "")
            if agent not in index:
                add(Problem(path, f"{agent!r} is not an agent; agent ids are "
                                  f"{_names(list(index))}"))
        if fault.kind == "partition" and len(set(named)) != len(named):
            add(Problem(f"{where}.agents", "an agent is listed twice"))
        timed = isinstance(fault, KillAgent | StallAgent)
        begin = fault.at if isinstance(fault, KillAgent | StallAgent) else fault.start
        if begin >= duration:
            key = "at" if timed else "from"
            add(Problem(f"{where}.{key}", f"{begin:g} s is not before the end of the run "
                                          f"(time.duration {duration:g} s)"))


def _check_agents(s: Scenario, add: Add) -> dict[str, int]:
    """Ids, dynamics and start lengths; returns id -> index of its first use."""
    index: dict[str, int] = {}
    want = _TASK_DYNAMICS.get(s.task.kind)  # a free task takes either
    for i, a in enumerate(s.agents):
        if a.id in index:
            add(Problem(f"agents[{i}].id",
                        f"agent id {a.id!r} is already used by agents[{index[a.id]}]; "
                        "ids must be unique"))
        else:
            index[a.id] = i
        if want is not None and a.dynamics != want:
            add(Problem(f"agents[{i}].dynamics",
                        f"a {s.task.kind} task needs {want} agents, got {a.dynamics}"))
        n, form = _START_LENGTH[a.dynamics]
        if a.start is not None and len(a.start) != n:
            add(Problem(f"agents[{i}].start",
                        f"expected {n} numbers {form} for a {a.dynamics}, got {len(a.start)}"))
        if a.start is None and s.placement is None:
            add(Problem(f"agents[{i}].start",
                        f"agent {a.id!r} has no start and the scenario has no placement; give a "
                        "start or add e.g. placement: {kind: random, radius: 3.0}"))
    return index


def _check_world(s: Scenario, add: Add) -> None:
    w, t = s.world, s.task
    for k, p in enumerate(w.obstacles):
        if math.hypot(*p) >= w.workspace_radius:
            add(Problem(f"world.obstacles[{k}]",
                        f"obstacle {_pt(p)} is outside the workspace; expected less than "
                        f"workspace_radius {w.workspace_radius:g} m from the origin"))
    for name in ("collision_buffer", "connectivity_buffer"):
        value = getattr(t, name)
        if value >= w.sensing_radius:
            add(Problem(f"task.{name}",
                        f"{name} {value:g} m must be smaller than world.sensing_radius "
                        f"{w.sensing_radius:g} m"))
    if t.collision_buffer >= w.workspace_radius:
        add(Problem("task.collision_buffer",
                    f"collision_buffer {t.collision_buffer:g} m must be smaller than "
                    f"world.workspace_radius {w.workspace_radius:g} m"))


def _check_formation(s: Scenario, t: FormationTask, index: dict[str, int], add: Add) -> None:
    known = f"; agent ids are {_names(list(index))}"
    for aid in index:
        if aid not in t.shape:
            add(Problem(format_path(("task", "shape", aid)),
                        f"agent {aid!r} has no desired position in the shape; every agent "
                        "needs one"))
    for key in t.shape:
        if key not in index:
            add(Problem(format_path(("task", "shape", key)), f"{key!r} is not an agent{known}"))
    seen: dict[frozenset[str], int] = {}
    parent = {aid: aid for aid in t.shape}  # union-find over the desired graph

    def root(x: str) -> str:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for k, (a, b) in enumerate(t.edges):
        ok = True
        for end, name in enumerate((a, b)):
            if name not in index:
                add(Problem(f"task.edges[{k}][{end}]", f"{name!r} is not an agent{known}"))
                ok = False
        if a == b:
            add(Problem(f"task.edges[{k}]",
                        f"edge [{a}, {b}] joins {a!r} to itself; an edge joins two agents"))
            continue
        pair = frozenset((a, b))
        if pair in seen:
            add(Problem(f"task.edges[{k}]",
                        f"edge [{a}, {b}] repeats task.edges[{seen[pair]}]; edges are "
                        "undirected, so [a, b] and [b, a] are the same edge"))
            continue
        seen[pair] = k
        if ok and a in t.shape and b in t.shape:
            parent[root(a)] = root(b)
            length = math.dist(t.shape[a], t.shape[b])
            if length >= s.world.sensing_radius:
                add(Problem(f"task.edges[{k}]",
                            f"desired edge {a}-{b} is {length:.4g} m long in the shape; it must "
                            f"be shorter than world.sensing_radius {s.world.sensing_radius:g} m, "
                            "or the two could not sense each other in formation"))
    # Two agents of one connected formation at the same desired point would collide there.
    spot: dict[tuple[str, tuple[float, float]], str] = {}
    for aid, p in t.shape.items():
        other = spot.setdefault((root(aid), p), aid)
        if other != aid:
            add(Problem(format_path(("task", "shape", aid)),
                        f"{aid!r} has the same desired position {_pt(p)} as {other!r} in the "
                        "same formation, so the formation would be a collision"))


def _check_rendezvous(s: Scenario, t: RendezvousTask | FreeTask, index: dict[str, int],
                      add: Add) -> None:
    seen: dict[str, int] = {}
    for k, aid in enumerate(t.informed):
        if aid not in index:
            add(Problem(f"task.informed[{k}]",
                        f"{aid!r} is not an agent; agent ids are {_names(list(index))}"))
        if aid in seen:
            add(Problem(f"task.informed[{k}]", f"{aid!r} is already listed at "
                                               f"task.informed[{seen[aid]}]"))
        seen.setdefault(aid, k)
    if isinstance(t, RendezvousTask) and math.hypot(*t.goal) >= s.world.workspace_radius:
        add(Problem("task.goal",
                    f"goal {_pt(t.goal)} is outside the workspace; expected less than "
                    f"world.workspace_radius {s.world.workspace_radius:g} m from the origin"))


def _check_starts(s: Scenario, index: dict[str, int], add: Add) -> None:
    w = s.world
    obstacle_at = {p: k for k, p in reversed(list(enumerate(w.obstacles)))}
    agent_at: dict[tuple[float, float], int] = {}
    pos: dict[str, tuple[float, float]] = {}  # valid starts, by id (first use of the id)
    for i, a in enumerate(s.agents):
        if a.start is None or len(a.start) != _START_LENGTH[a.dynamics][0]:
            continue
        p = (a.start[0], a.start[1])
        path = f"agents[{i}].start"
        if math.hypot(*p) >= w.workspace_radius:
            add(Problem(path, f"start {_pt(p)} is outside the workspace: {math.hypot(*p):.4g} m "
                              f"from the origin, expected less than world.workspace_radius "
                              f"{w.workspace_radius:g} m"))
        if p in obstacle_at:
            add(Problem(path, f"start {_pt(p)} is on obstacle world.obstacles[{obstacle_at[p]}]; "
                              "agents must start in free space"))
        if p in agent_at:
            j = agent_at[p]
            add(Problem(path, f"start {_pt(p)} is the start of agents[{j}] "
                              f"({s.agents[j].id!r}) too; two agents cannot share a point"))
        agent_at.setdefault(p, i)
        if index.get(a.id) == i:
            pos[a.id] = p
    rc = w.sensing_radius
    if isinstance(s.task, FormationTask) and s.task.initial_graph == "connected":
        if (len(pos) == len(s.agents) and len(index) == len(s.agents)
                and all(math.hypot(*p) < w.workspace_radius for p in pos.values())):
            _check_connected(s, index, add)
    elif isinstance(s.task, FormationTask):
        for k, (a_id, b_id) in enumerate(s.task.edges):
            if a_id in pos and b_id in pos and a_id != b_id:
                d = math.dist(pos[a_id], pos[b_id])
                if d >= rc:
                    add(Problem(f"task.edges[{k}]",
                                f"desired edge {a_id}-{b_id} is {d:.4g} m long at the given "
                                f"starts, expected shorter than world.sensing_radius {rc:g} m: "
                                "the paper assumes the initial graph contains the desired graph"))
    elif (isinstance(s.task, RendezvousTask)
          and len(pos) == len(s.agents) and all(aid in pos for aid in s.task.informed)
          # a start outside is reported above; one at 1e308 m would overflow the k-d tree
          and all(math.hypot(*p) < w.workspace_radius for p in pos.values())):
        _check_rooted(s, s.task, index, add)


def _check_connected(s: Scenario, index: dict[str, int], add: Add) -> None:
    """task.initial_graph: connected: the initial proximity graph is connected.

    Only called when every agent has a valid start and the ids are unique.
    """
    labels = proximity_components(s.starts_array()[:, :2], s.world.sensing_radius)
    groups: dict[int, list[str]] = {}
    for i, label in enumerate(labels.tolist()):
        groups.setdefault(label, []).append(s.agents[i].id)
    if len(groups) < 2:
        return
    first = int(labels[0])
    for label, members in groups.items():
        if label == first:
            continue
        who = f"agent {members[0]} is" if len(members) == 1 else f"agents {_names(members)} are"
        add(Problem(f"agents[{index[members[0]]}].start",
                    f"{who} not linked to {s.agents[0].id!r} by a chain of agents closer than "
                    f"world.sensing_radius {s.world.sensing_radius:g} m; task.initial_graph: "
                    "connected needs a connected initial proximity graph"))


def _check_rooted(s: Scenario, t: RendezvousTask, index: dict[str, int], add: Add) -> None:
    """Assumption 1: every robot is linked to an informed robot in the proximity graph.

    Only called when every agent has a valid start and the ids are unique.
    """
    labels = proximity_components(s.starts_array()[:, :2], s.world.sensing_radius)
    rooted = {int(labels[index[a]]) for a in t.informed}
    groups: dict[int, list[str]] = {}
    for i, label in enumerate(labels.tolist()):
        groups.setdefault(label, []).append(s.agents[i].id)
    for label, members in groups.items():
        if label in rooted:
            continue
        who = f"robot {members[0]} is" if len(members) == 1 else f"robots {_names(members)} are"
        add(Problem(f"agents[{index[members[0]]}].start",
                    f"{who} not linked to any informed robot "
                    f"({_names(list(t.informed))}) by a chain of robots closer than "
                    f"world.sensing_radius {s.world.sensing_radius:g} m; the paper assumes the "
                    "initial graph has a spanning tree rooted at an informed robot (Assumption 1)"))


def proximity_components(points: np.ndarray, radius: float) -> np.ndarray:
    """Component label of each point in the graph of pairs strictly closer than `radius`."""
    n = len(points)
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    if len(pairs):
        d = np.linalg.norm(points[pairs[:, 0]] - points[pairs[:, 1]], axis=1)
        pairs = pairs[d < radius]  # query_pairs includes d == radius; the graph is strict
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    labels: np.ndarray = connected_components(graph, directed=False)[1]
    return labels


def _check_placement(s: Scenario, add: Add) -> None:
    pl = s.placement
    if pl is None or all(a.start is not None for a in s.agents):
        return
    usable = s.world.workspace_radius - s.task.collision_buffer
    if usable > 0 and math.hypot(*pl.center) - pl.radius >= usable:
        add(Problem("placement.center",
                    f"the placement disk (centre {_pt(pl.center)}, radius {pl.radius:g} m) does "
                    f"not reach the part of the workspace where agents may start, less than "
                    f"{usable:g} m (workspace_radius - collision_buffer) from the origin"))
