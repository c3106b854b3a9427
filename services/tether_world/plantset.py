"""The world's plants: every agent's dynamics, stepped a plant at a time.

The run's state is one (N, S) array whose columns are the scenario's ``state_names``
(x, y, theta, then every plant's own state); agents that share a plant spec (use,
params, integrator) share one :class:`tether_core.plants.Dynamics` instance, which
steps their rows of its state's columns at once. Commands are saturated to the plant's
bounds first (the recorded command stays the controller's), theta of a plant without
heading stays 0, and a plant that fails or leaves its state non-finite stops the run
(SimulationError naming the agents and the plant).

Plants are started (an FMU's instances made) where the state is, in the world's process
(the world service, or the in-process runner) and closed when the run ends.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from tether_core.errors import SimulationError
from tether_core.geometry import FloatArray
from tether_core.plants import Dynamics

if TYPE_CHECKING:
    from tether_plants.registry import Plant
    from tether_schemas.scenario import Scenario


@dataclass
class Group:
    """The agents of one plant spec: their rows, the plant's state columns, its bounds."""

    plant: Plant
    rows: np.ndarray  # (n,) intp: scenario indices
    cols: np.ndarray  # (S_plant,) intp: the plant's state names' columns
    lo: np.ndarray | None  # (2,) lower bounds of the control, None: unbounded
    hi: np.ndarray | None
    ids: tuple[str, ...]
    model: Dynamics[Any] | None = None

    @property
    def name(self) -> str:
        return self.plant.use


class Plants:
    """Every agent's plant for one run; :meth:`start` before the first step, then
    :meth:`advance` once per tick, :meth:`close` at the end."""

    def __init__(self, scenario: Scenario) -> None:
        self.names = scenario.state_names
        column = {name: k for k, name in enumerate(self.names)}
        members: dict[tuple[str, str, str | None], list[int]] = {}
        for i in range(len(scenario.agents)):
            use, params, integrator = scenario.dynamics_of(i)
            members.setdefault((use, json.dumps(params), integrator), []).append(i)
        self.groups = []
        ids = scenario.agent_ids  # a tuple built per call: once, not per agent
        for rows in members.values():
            plant = scenario.plant(rows[0])
            (lo0, hi0), (lo1, hi1) = plant.bounds()
            bounded = any(np.isfinite([lo0, hi0, lo1, hi1]))
            self.groups.append(Group(
                plant, np.array(rows, dtype=np.intp),
                np.array([column[n] for n in plant.state], dtype=np.intp),
                np.array([lo0, lo1]) if bounded else None,
                np.array([hi0, hi1]) if bounded else None,
                tuple(ids[i] for i in rows)))
        self.started = False

    @property
    def width(self) -> int:
        """S, the number of state columns."""
        return len(self.names)

    def start(self, state: FloatArray) -> None:
        """Build and start every plant with its agents' start states."""
        self.started = True
        for g in self.groups:
            g.model = g.plant.build()
            try:
                g.model.start(state[np.ix_(g.rows, g.cols)].copy(), g.ids)
            except Exception as exc:  # users' code, FMUs
                self.close()  # the plants started so far
                raise SimulationError(f"The plant {g.name} of {_who(g.ids)} could not start: "
                                      f"{_said(exc)}") from exc

    def advance(self, state: FloatArray, control: FloatArray, dt: float,
                tick: int) -> FloatArray:
        """The state one step later, every plant stepped on its own agents' rows."""
        out = state.copy()
        for g in self.groups:
            assert g.model is not None, "the plants were not started"
            u = control[g.rows]
            if g.lo is not None and g.hi is not None:
                u = np.clip(u, g.lo, g.hi)
            mine = state[np.ix_(g.rows, g.cols)]
            try:
                nxt = np.asarray(g.model.advance(mine, u, dt), dtype=np.float64)
            except Exception as exc:  # users' code, FMUs
                raise SimulationError(f"Tick {tick}: the plant {g.name} of {_who(g.ids)} "
                                      f"failed: {_said(exc)}") from exc
            if nxt.shape != mine.shape or not np.all(np.isfinite(nxt)):
                bad = (_who(g.ids) if nxt.shape != mine.shape else
                       _who([g.ids[r] for r in np.flatnonzero(~np.isfinite(nxt).all(axis=1))]))
                raise SimulationError(
                    f"Tick {tick}: the plant {g.name} returned "
                    + (f"a state of shape {nxt.shape}, expected {mine.shape}, for {bad}"
                       if nxt.shape != mine.shape else f"a state that is not finite for {bad}"))
            if not g.plant.heading:
                nxt[:, 2] = 0.0
            out[np.ix_(g.rows, g.cols)] = nxt
        return out

    def close(self) -> None:
        """Close every started plant (once; errors are the plant's, not the run's)."""
        if not self.started:
            return
        self.started = False
        for g in self.groups:
            if g.model is not None:
                try:
                    g.model.close()
                except Exception as exc:  # a plant's cleanup must not mask the run's end
                    print(f"tether: closing the plant {g.name} failed: "
                          f"{type(exc).__name__}: {exc}", file=sys.stderr)
                g.model = None


def _said(exc: Exception) -> str:
    """An exception as a clause: Tether's own sentence, or its type and message."""
    return str(exc) if isinstance(exc, SimulationError) else f"{type(exc).__name__}: {exc}"


def _who(ids: tuple[str, ...] | list[str]) -> str:
    shown = ", ".join(ids[:5])
    return ("agent " if len(ids) == 1 else "agents ") + shown + (
        f" and {len(ids) - 5} more" if len(ids) > 5 else "")
