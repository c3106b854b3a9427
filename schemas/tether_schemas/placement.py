"""Seeded random placement of the agents that have no start (DESIGN.md, "Random placement").

The configuration is grown along a graph rather than sampled all at once,
because uniform sampling of N points almost never meets N-1 edge-length
constraints: a formation grows by BFS over the desired edges (so each new
agent is placed next to its already placed desired neighbours), a rendezvous
grows a random tree from an informed robot (so every robot is linked to one).
Each new agent is drawn uniformly from the points that meet every rule with
respect to the agents placed so far (rejection sampling in the bounding box
of the disks it must lie in); when an agent cannot be placed, the whole
attempt restarts.

Uniform growth crumples shapes with many cycles (a 30 x 30 grid folds into a
few metres and runs out of room), so formation attempts after the first
`_UNIFORM_ATTEMPTS` are *guided*: each agent is drawn within
`_GUIDE_NOISE * limit` of where a randomly rotated, shrunken copy of the shape
would put it relative to its placed neighbours. Chains and trees such as the
paper's UF shape succeed uniformly and never reach guidance.

Everything is drawn from `numpy.random.default_rng(scenario.seed)` in a fixed
order, so a scenario always resolves to the same starts.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from tether_core.errors import PlacementError, Problem

from .checks import proximity_components
from .scenario import FormationTask, Scenario

_BATCH = 64  # candidates drawn and filtered at once (numpy) per proposal
_TRIES = 4  # proposals for an agent whose constraints are fixed, before it is stuck
_UNIFORM_ATTEMPTS = 10  # formation attempts drawn uniformly before guidance starts
_GUIDE_EDGE = 0.6  # guided: longest desired edge of the shrunken shape, as a fraction of limit
_GUIDE_NOISE = 0.4  # guided: radius of the noise disk, as a fraction of limit
_HOPELESS_AFTER = 10  # attempts of one kind before `_hopeless` may stop early


class _Grid:
    """Placed points hashed into cells of side `d`, to find the few near a candidate box.

    `d` must be at least the pair distance, so one ring of cells covers the margin.
    """

    def __init__(self, d: float) -> None:
        self.d = d
        self.cells: dict[tuple[int, int], list[tuple[float, float]]] = {}
        self.points: list[tuple[float, float]] = []

    def add(self, x: float, y: float) -> None:
        key = (math.floor(x / self.d), math.floor(y / self.d))
        self.cells.setdefault(key, []).append((x, y))
        self.points.append((x, y))

    def near(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """(m, 2) placed points that may lie within d of the box [lo, hi] (a superset)."""
        i0, j0 = (math.floor(v / self.d) - 1 for v in lo)
        i1, j1 = (math.floor(v / self.d) + 1 for v in hi)
        if (i1 - i0 + 1) * (j1 - j0 + 1) > len(self.cells):  # a big box: scan every point
            return np.array(self.points, dtype=np.float64).reshape(-1, 2)
        found = [p for i in range(i0, i1 + 1) for j in range(j0, j1 + 1)
                 for p in self.cells.get((i, j), ())]
        return np.array(found, dtype=np.float64).reshape(-1, 2)


def _sq(a: np.ndarray) -> np.ndarray:
    """Squared norms of (K, 2) rows (cheaper than np.linalg.norm on small arrays)."""
    out: np.ndarray = a[:, 0] ** 2 + a[:, 1] ** 2
    return out


class _Anchors:
    """Agents a new agent may be placed next to; one whose neighbourhood is full is dropped,
    so that growth continues from the frontier instead of retrying a crowded interior."""

    def __init__(self, rng: np.random.Generator, members: list[int]) -> None:
        self.rng, self.members = rng, list(members)
        self.where = {a: k for k, a in enumerate(self.members)}

    def add(self, a: int) -> None:
        self.where[a] = len(self.members)
        self.members.append(a)

    def pick(self) -> int | None:
        if not self.members:
            return None
        return self.members[int(self.rng.integers(len(self.members)))]

    def drop(self, a: int) -> None:  # O(1): the last member takes a's slot
        k, last = self.where.pop(a), self.members.pop()
        if last != a:
            self.members[k] = last
            self.where[last] = k


class _Placer:
    def __init__(self, s: Scenario) -> None:
        assert s.placement is not None
        self.s, self.pl = s, s.placement
        self.rng = np.random.default_rng(s.seed)
        self.n = len(s.agents)
        self.R = s.world.workspace_radius
        self.rc = s.world.sensing_radius
        self.d1 = s.task.collision_buffer
        self.limit = s.world.sensing_radius - s.task.connectivity_buffer
        self.center = np.array(self.pl.center, dtype=np.float64)
        self.given = np.array([a.start is not None for a in s.agents])
        self.given_xy = np.zeros((self.n, 2))
        for i, a in enumerate(s.agents):
            if a.start is not None:
                self.given_xy[i] = a.start[:2]
        obstacles = s.world.obstacles
        self.obstacles = cKDTree(np.array(obstacles)) if obstacles else None
        index = {a.id: i for i, a in reversed(list(enumerate(s.agents)))}
        self.nbrs: list[list[int]] = [[] for _ in range(self.n)]
        self.informed: list[int] = []
        self.shape = np.zeros((self.n, 2))
        # initial_graph: connected grows a connected proximity graph (as a free task does),
        # without the desired edges.
        self.by_edges = (isinstance(s.task, FormationTask)
                         and s.task.initial_graph == "contains_desired")
        if isinstance(s.task, FormationTask) and not self.by_edges:
            self.informed = [0]
        elif isinstance(s.task, FormationTask):
            for a_id, b_id in s.task.edges:
                self.nbrs[index[a_id]].append(index[b_id])
                self.nbrs[index[b_id]].append(index[a_id])
            self.shape = np.array([s.task.shape[a.id] for a in s.agents], dtype=np.float64)
        elif s.task.kind == "rendezvous":
            self.informed = [index[a] for a in s.task.informed]
        else:  # free: one connected proximity graph, grown from the first agent
            self.informed = [0]
        self.longest_edge = max((math.dist(self.shape[u], self.shape[v])
                                 for u in range(self.n) for v in self.nbrs[u]), default=0.0)
        self.rejected = {"region": 0, "obstacle": 0, "edge": 0, "pair": 0, "link": 0}
        self.guide: np.ndarray | None = None  # rotation * scale of the shape when guided

    # -- one attempt ---------------------------------------------------------------------

    def attempt(self, guided: bool) -> bool:
        self.xy = self.given_xy.copy()
        self.placed = self.given.copy()
        self.placed_list = [int(i) for i in np.flatnonzero(self.given)]
        # Cells of half the anchor disk: a candidate box spans ~4 x 4 cells.
        self.grid = _Grid(max(self.d1, self.limit / 2))
        for i in self.placed_list:
            self.grid.add(*self.xy[i])
        if not self.by_edges:
            return self._grow_rendezvous()
        self.guide = None
        if guided:
            longest = self.longest_edge
            scale = min(1.0, _GUIDE_EDGE * self.limit / longest) if longest > 0 else 1.0
            scale *= self.rng.uniform(0.7, 1.0)
            a = self.rng.uniform(-math.pi, math.pi)
            self.guide = scale * np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        return self._grow_formation()

    def _grow_formation(self) -> bool:
        queue = deque(self.placed_list)
        free = deque(int(i) for i in np.flatnonzero(~self.given))
        while True:
            while queue:  # BFS over desired edges: place v next to its placed neighbours
                u = queue.popleft()
                for v in self.nbrs[u]:
                    if not self.placed[v]:
                        if not self._place(v, None, self._target(v)):
                            return False
                        queue.append(v)
            while free and self.placed[free[0]]:
                free.popleft()
            if not free:
                return True
            # A new component of the desired graph: start it next to a random placed agent,
            # so that the initial proximity graph is connected too.
            v = free.popleft()
            if self.placed_list:
                ok = self._place(v, _Anchors(self.rng, self.placed_list), None)
            else:
                ok = self._place(v, None, self._target(v))
            if not ok:
                return False
            queue.append(v)

    def _target(self, v: int) -> np.ndarray | None:
        """Guided: where the rotated, scaled shape puts v relative to its placed neighbours."""
        if self.guide is None:
            return None
        placed = [j for j in self.nbrs[v] if self.placed[j]]
        if not placed:  # the very first agent: centre its component in the placement disk
            members = self._component(v)
            centred: np.ndarray = self.shape[v] - self.shape[members].mean(axis=0)
            placed_at: np.ndarray = self.center + self.guide @ centred
            return placed_at
        offsets = self.xy[placed] + (self.shape[v] - self.shape[placed]) @ self.guide.T
        target: np.ndarray = offsets.mean(axis=0)
        return target

    def _component(self, v: int) -> list[int]:
        seen, todo = {v}, [v]
        while todo:
            for w in self.nbrs[todo.pop()]:
                if w not in seen:
                    seen.add(w)
                    todo.append(w)
        return sorted(seen)

    def _grow_rendezvous(self) -> bool:
        given = np.flatnonzero(self.given)
        rooted: list[int] = []
        if len(given):  # given robots already linked to a given informed robot
            labels = proximity_components(self.xy[given], self.rc)
            roots = {labels[k] for k, i in enumerate(given) if i in self.informed}
            rooted = [int(i) for k, i in enumerate(given) if labels[k] in roots]
        if not rooted:
            first = next(i for i in self.informed if not self.placed[i])
            if not self._place(first, None, None):
                return False
            rooted = [first]
        anchors = _Anchors(self.rng, rooted)  # robots already linked to an informed one
        for v in np.flatnonzero(~self.placed):
            if not self._place(int(v), anchors, None):
                return False
            rooted.append(int(v))
            anchors.add(int(v))
        if len(rooted) == self.n:
            return True
        # Some given robots are not linked yet; only the new robots can bridge them.
        labels = proximity_components(self.xy, self.rc)
        if set(labels.tolist()) <= {labels[i] for i in self.informed}:
            return True
        self.rejected["link"] += 1
        return False

    # -- one agent -----------------------------------------------------------------------

    def _place(self, v: int, anchors: _Anchors | None, target: np.ndarray | None) -> bool:
        """Put agent v at a feasible point, within `limit` of one of `anchors` if given.

        With anchors, every fruitless proposal drops its anchor and v is stuck when none
        is left (at most N proposals per attempt in all); without, after `_TRIES` proposals.
        """
        nbr_xy = self.xy[[j for j in self.nbrs[v] if self.placed[j]]]
        if anchors is None:
            return any(self._propose(v, None, target, nbr_xy) for _ in range(_TRIES))
        while (anchor := anchors.pick()) is not None:
            if self._propose(v, anchor, target, nbr_xy):
                return True
            anchors.drop(anchor)
        return False

    def _propose(self, v: int, anchor: int | None, target: np.ndarray | None,
                 nbr_xy: np.ndarray) -> bool:
        """Draw `_BATCH` candidates for v; place it at the first feasible one."""
        # The disks v must lie in; candidates are drawn in their common bounding box.
        disks = [(self.pl.center, self.pl.radius), ((0.0, 0.0), self.R - self.d1)]
        if anchor is not None:
            disks.append((tuple(self.xy[anchor]), self.limit))
        if target is not None:
            disks.append((tuple(target), _GUIDE_NOISE * self.limit))
        disks += [(tuple(p), self.limit) for p in nbr_xy]
        lo = np.array([max(c[k] - r for c, r in disks) for k in (0, 1)])
        hi = np.array([min(c[k] + r for c, r in disks) for k in (0, 1)])
        if (lo >= hi).any():
            self.rejected["edge" if len(nbr_xy) else "region"] += _BATCH
            return False
        c = lo + (hi - lo) * self.rng.random((_BATCH, 2))
        # Outside the anchor's or the target's disk is an artefact of the box: not counted.
        ok = np.ones(_BATCH, dtype=bool)
        if anchor is not None:
            ok &= _sq(c - self.xy[anchor]) < self.limit**2
        if target is not None:
            ok &= _sq(c - target) <= (_GUIDE_NOISE * self.limit) ** 2
        inside = _sq(c - self.center) <= self.pl.radius**2
        inside &= _sq(c) < (self.R - self.d1) ** 2
        self.rejected["region"] += int((ok & ~inside).sum())
        ok &= inside
        if self.obstacles is not None and ok.any():
            clear = self.obstacles.query_ball_point(c, self.d1, return_length=True) == 0
            self.rejected["obstacle"] += int((ok & ~clear).sum())
            ok &= clear
        if len(nbr_xy) and ok.any():
            short = (cdist(c, nbr_xy, "sqeuclidean") < self.limit**2).all(axis=1)
            self.rejected["edge"] += int((ok & ~short).sum())
            ok &= short
        others = self.grid.near(lo, hi)
        if len(others) and ok.any():
            apart = (cdist(c, others, "sqeuclidean") > self.d1**2).all(axis=1)
            self.rejected["pair"] += int((ok & ~apart).sum())
            ok &= apart
        if not ok.any():
            return False
        x, y = c[int(np.argmax(ok))].tolist()  # the first feasible candidate
        self.xy[v] = (x, y)
        self.placed[v] = True
        self.placed_list.append(v)
        self.grid.add(x, y)
        return True

    # -- giving up -----------------------------------------------------------------------

    def capacity(self) -> float:
        """Upper bound on points more than d1 apart in the placement region (Oler, 1961)."""
        r = min(self.pl.radius, self.R - self.d1)
        return 2.0 * math.pi * r * r / (math.sqrt(3.0) * self.d1**2) + math.pi * r / self.d1 + 1

    def failure(self, free: int, attempts: int | None, best: int = 0) -> PlacementError:
        d1, lim, pl = f"{self.d1:g}", f"{self.limit:g}", self.pl
        where = (f"{free} agent{'s' if free != 1 else ''} in a disk of radius {pl.radius:g} m "
                 f"around ({pl.center[0]:g}, {pl.center[1]:g})")
        if attempts is None:
            return PlacementError([Problem("placement", (
                f"cannot place {where}: agents more than collision_buffer {d1} m apart fit at "
                f"most {int(self.capacity())} in it; enlarge placement.radius or reduce "
                "task.collision_buffer"))])
        if self.by_edges:
            rules = f"every desired edge shorter than {lim} m"
        elif self.s.task.kind == "rendezvous":
            rules = f"every robot linked to an informed robot by hops shorter than {lim} m"
        else:
            rules = f"every agent linked to the others by hops shorter than {lim} m"
        rules += f", every pair farther than {d1} m, clear of obstacles and the boundary by {d1} m"
        hints = {
            "region": "move placement.center or enlarge placement.radius so that the disk lies "
                      "inside the workspace",
            "obstacle": "obstacles cover too much of the disk; move or enlarge it",
            "edge": "enlarge placement.radius or shorten the shape's edges",
            "pair": "the disk is too crowded; enlarge placement.radius or reduce "
                    "task.collision_buffer",
            "link": "robots with a given start are not linked to an informed robot; move them "
                    "closer to the others or leave their start out",
        }
        worst = max(self.rejected, key=lambda k: self.rejected[k])
        if self.rejected["link"]:
            worst = "link"
        return PlacementError([Problem("placement", (
            f"could not place {where} with {rules} after {attempts} attempts (the best attempt "
            f"placed {best}); {hints[worst]}"))])


def resolve_starts(s: Scenario) -> Scenario:
    """A copy of `s` in which every agent has a start; given starts are kept as they are.

    Expects a scenario that passed `check_scenario`. Raises PlacementError (path
    `placement`) when no feasible start is found within `placement.max_attempts`, or
    earlier when restarting is hopeless (see `_hopeless`).
    """
    free = [i for i, a in enumerate(s.agents) if a.start is None]
    if not free:
        return s
    if s.placement is None:
        raise PlacementError([Problem("placement", (
            f"{len(free)} agents have no start and the scenario has no placement section"))])
    placer = _Placer(s)
    if len(free) > placer.capacity():
        raise placer.failure(len(free), None)
    attempts = s.placement.max_attempts
    formation = placer.by_edges
    # Formation attempts from `first_guided` on are guided (see the module docstring).
    first_guided = min(_UNIFORM_ATTEMPTS, attempts // 2) if formation else attempts
    best, kind_start = 0, 0  # most free agents placed by one attempt of the current kind
    for k in range(attempts):
        guided = k >= first_guided
        if k == first_guided:
            best, kind_start = 0, k
        if placer.attempt(guided):
            break
        best = max(best, int(placer.placed.sum() - placer.given.sum()))
        if (guided or not formation) and _hopeless(k + 1 - kind_start, best, len(free)):
            raise placer.failure(len(free), k + 1, best)
    else:
        raise placer.failure(len(free), attempts, best)
    agents = list(s.agents)
    for i in free:
        a = s.agents[i]
        start = [float(placer.xy[i, 0]), float(placer.xy[i, 1])]
        if s.plant(i).heading:  # a unicycle's theta, as every plant with a heading
            start.append(float(placer.rng.uniform(-math.pi, math.pi)))
        agents[i] = a.model_copy(update={"start": start})
    return s.model_copy(update={"agents": agents})


def _hopeless(tried: int, best: int, free: int) -> bool:
    """True when `tried` attempts of one kind all got stuck far from the end.

    Restarts rescue an unlucky attempt that gets stuck near the end; when every attempt
    leaves more than a tenth of the agents (at least 2) unplaced, the disk is systematically
    too small or crowded and the remaining attempts would only cost time (a 1000-agent
    attempt takes ~0.2 s). Deterministic, unlike a wall-clock limit.
    """
    return tried >= _HOPELESS_AFTER and best < free - max(2, free // 10)
