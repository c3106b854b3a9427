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
from tether_core.plants import BUILT_IN
from tether_plants.registry import KNOWN, Plant, PlantProblem

from .faults import KillAgent, StallAgent
from .scenario import MAX_TICK_AGENTS, FormationTask, FreeTask, RendezvousTask, Scenario

Add = Callable[[Problem], None]

_PLAIN_KEY = re.compile(r"^[A-Za-z0-9_-]+$")
# A task's need of its agents' plants: the paper's formation is of points, its rendezvous
# of robots with a heading (the heading error is measured).
_TASK_HEADING = {"formation": (False, "single_integrator"), "rendezvous": (True, "unicycle")}
_START_FORM = {False: (2, "[x, y]"), True: (3, "[x, y, theta]")}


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
    plants = _check_plants(s, add)
    index = _check_agents(s, plants, add)
    _check_world(s, add)
    if isinstance(s.task, FormationTask):
        _check_formation(s, s.task, index, add)
    else:
        _check_rendezvous(s, s.task, index, add)
    _check_starts(s, plants, index, add)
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
    order = {"time": 0, "world": 1, "task": 2, "plants": 3, "agents": 3, "placement": 4}
    problems = list(dict.fromkeys(problems))  # a plants entry's problem once, not per agent
    problems.sort(key=lambda p: order.get(re.split(r"[.\[]", p.path)[0], 5))
    return problems


def _check_plants(s: Scenario, add: Add) -> dict[int, Plant]:
    """Every agent's plant (tether_plants.registry): agent index -> plant, for the agents
    whose plant loads; a problem for each that does not, at the spec's path."""
    for name in s.plants:
        if name in BUILT_IN or name in KNOWN:
            add(Problem(format_path(("plants", name)),
                        f"{name!r} is the name of a built-in plant; name this one otherwise"))
    out: dict[int, Plant] = {}
    by_name: dict[str, Plant] = {}  # most agents name a plant: one lookup per name
    for i, a in enumerate(s.agents):
        d = a.dynamics
        if isinstance(d, str) and d in by_name:
            out[i] = by_name[d]
            continue
        if isinstance(d, str) and d in s.plants:
            where, whole = format_path(("plants", d)), False
        else:
            where, whole = f"agents[{i}].dynamics", isinstance(d, str)
        try:
            out[i] = s.plant(i)
            if isinstance(d, str):
                by_name[d] = out[i]
        except PlantProblem as exc:
            for sub, message in exc.problems:
                add(Problem(where if whole or not sub else f"{where}.{sub}", message))
        except (TypeError, ValueError) as exc:  # params that are no JSON values
            add(Problem(f"{where}.params", f"not JSON values: {exc}"))
    return out


def check_plant_resources(s: Scenario) -> list[Problem]:
    """What the plants' resources lack (an FMU's file, its variables; Dynamics.check), at
    each plant's path: for `tether validate` and before a run, not for every reader of a
    scenario (agent processes, run directories). Expects a checked scenario."""
    seen: dict[tuple[str, str, str | None], tuple[str, list[int]]] = {}
    for i, a in enumerate(s.agents):
        use, params, integrator = s.dynamics_of(i)
        d = a.dynamics
        where = (format_path(("plants", d)) if isinstance(d, str) and d in s.plants
                 else f"agents[{i}].dynamics")
        key = (use, json.dumps(params), integrator)
        seen.setdefault(key, (where, []))[1].append(i)
    problems: list[Problem] = []
    for where, agents in seen.values():
        model = s.plant(agents[0]).build()
        try:
            found = model.check(len(agents))
        except Exception as exc:  # users' code
            found = [f"{type(model).__name__}.check raised {type(exc).__name__}: {exc}"]
        problems.extend(Problem(where, message) for message in found)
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


def _label(s: Scenario, i: int) -> str:
    """The name an agent's plant goes by in messages."""
    d = s.agents[i].dynamics
    return d if isinstance(d, str) else d.use


def _check_agents(s: Scenario, plants: dict[int, Plant], add: Add) -> dict[str, int]:
    """Ids, plants and start lengths; returns id -> index of its first use."""
    index: dict[str, int] = {}
    want = _TASK_HEADING.get(s.task.kind)  # a free task takes any plant
    for i, a in enumerate(s.agents):
        if a.id in index:
            add(Problem(f"agents[{i}].id",
                        f"agent id {a.id!r} is already used by agents[{index[a.id]}]; "
                        "ids must be unique"))
        else:
            index[a.id] = i
        if a.start is None and s.placement is None:
            add(Problem(f"agents[{i}].start",
                        f"agent {a.id!r} has no start and the scenario has no placement; give a "
                        "start or add e.g. placement: {kind: random, radius: 3.0}"))
        plant = plants.get(i)
        if plant is None:
            continue
        if want is not None and plant.heading != want[0]:
            label = _label(s, i)
            other = "with" if want[0] else "without"
            add(Problem(f"agents[{i}].dynamics",
                        f"a {s.task.kind} task needs {want[1]} agents, got {label} (or "
                        f"another plant {other} heading)"))
        n, form = _START_FORM[plant.heading]
        if a.start is not None and len(a.start) != n:
            add(Problem(f"agents[{i}].start", f"expected {n} numbers {form} for a "
                                              f"{_label(s, i)}, got {len(a.start)}"))
        for name in a.start_state:
            if name not in plant.own:
                own = ", ".join(plant.own) or "none"
                add(Problem(format_path(("agents", i, "start_state", name)),
                            f"{_label(s, i)} has no state {name!r} beyond x, y, theta (its own: "
                            f"{own}); x, y and theta start from start"))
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


def _check_starts(s: Scenario, plants: dict[int, Plant], index: dict[str, int],
                  add: Add) -> None:
    w = s.world
    obstacle_at = {p: k for k, p in reversed(list(enumerate(w.obstacles)))}
    agent_at: dict[tuple[float, float], int] = {}
    pos: dict[str, tuple[float, float]] = {}  # valid starts, by id (first use of the id)
    for i, a in enumerate(s.agents):
        if (a.start is None or i not in plants
                or len(a.start) != _START_FORM[plants[i].heading][0]):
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
