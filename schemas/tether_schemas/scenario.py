"""The scenario file as pydantic v2 models (DESIGN.md, "Scenario file").

These models check what one field (or one small model) can check on its own:
types, signs, finiteness, id patterns, size bounds. Rules that relate several
fields (ids that edges refer to, starts inside the workspace, connectivity of
the initial graph, ...) live in `checks.py`, so that a file with many mistakes
gets them all reported at once instead of one pydantic failure at a time.

Numbers are *strict* floats: YAML reads `yes`/`on` as booleans and `"0.1"`
as a string, and silently turning those into 1.0 or 0.1 hides typos.
Integers are accepted where floats are expected.
"""

from __future__ import annotations

import functools
import json
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from tether_core.plants import POSE
from tether_plants.registry import Plant, make_plant

from .faults import MAX_FAULTS, Fault, NoiseConfig

SCHEMA_VERSION = 1

MAX_TICKS = 1_000_000
MAX_OBSTACLES = 10_000
MAX_AGENTS = 10_000
MAX_TICK_AGENTS = 50_000_000  # ticks * agents: bounds the trajectory held in memory
MAX_PLACEMENT_ATTEMPTS = 100_000
# Bounds on sizes and parameters far beyond any sensible scenario, below which the
# float64 arithmetic of placement, the checks and the control laws cannot overflow
# (a workspace of 1e308 m, or alpha = 1e-308, would crash a run after it started).
MAX_LENGTH = 1e6  # m
ALPHA_RANGE = (0.1, 10.0)
MAX_GAIN = 1e6
MIN_REALTIME = 1e-3

# An agent id becomes one chunk of a Zenoh key expression (tether/{run}/agents/{id}/...),
# so it must not contain '/', or the wildcard/verbatim characters '*', '$', '?', '#'.
AGENT_ID_PATTERN = r"^[A-Za-z0-9_-]{1,64}$"
# The scenario name is used in run-directory names.
SCENARIO_NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"

Num = Annotated[float, Field(strict=True)]
Point = tuple[Num, Num]
AgentId = Annotated[str, Field(pattern=AGENT_ID_PATTERN)]

_CONFIG = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class TimeConfig(BaseModel):
    """Simulated time: forward Euler with a fixed step."""

    model_config = _CONFIG

    dt: Num = Field(0.1, gt=0, description="Integration step in seconds (> 0).")
    duration: Num = Field(
        gt=0, description="Simulated time in seconds (> 0); a whole number of steps of dt."
    )
    realtime: Num = Field(
        0.0,
        ge=0,
        description="Pace ticks at this multiple of wall-clock speed; 0 runs as fast as possible.",
    )
    integrator: Literal["euler", "rk4"] = Field(
        "euler", description="How plants given as a derivative are integrated (docs/dynamics.md): "
        "explicit Euler, or classical RK4; a plant's own integrator: overrides it.")

    @field_validator("realtime")
    @classmethod
    def _not_absurdly_slow(cls, realtime: float) -> float:
        if 0 < realtime < MIN_REALTIME:
            raise ValueError(f"{realtime!r} is not 0 (as fast as possible) and below "
                             f"{MIN_REALTIME:g}, the slowest pace allowed")
        return realtime

    @field_validator("duration")
    @classmethod
    def _whole_number_of_steps(cls, duration: float, info: ValidationInfo) -> float:
        dt = info.data.get("dt")
        if dt is None:  # dt itself was invalid; that error is reported on its own
            return duration
        steps = duration / dt
        if steps > 2 * MAX_TICKS:  # and round() cannot take an infinite 1e308 / 1e-10
            raise ValueError(
                f"duration {duration!r} at dt {dt!r} is {steps:.6g} steps; at most {MAX_TICKS} "
                "are allowed; shorten the duration or enlarge dt"
            )
        ticks = round(steps)
        if ticks < 1:
            raise ValueError(f"duration {duration!r} is shorter than one step of dt {dt!r}")
        if abs(steps - ticks) > 1e-9 * steps:
            raise ValueError(
                f"duration {duration!r} is not a whole number of steps of dt {dt!r} "
                f"({steps:.6g} steps); choose a duration that is a multiple of dt"
            )
        if ticks > MAX_TICKS:
            raise ValueError(
                f"duration {duration!r} at dt {dt!r} is {ticks} steps; at most {MAX_TICKS} "
                "are allowed; shorten the duration or enlarge dt"
            )
        return duration

    @property
    def ticks(self) -> int:
        """Number of integration steps; a trajectory holds ticks + 1 poses."""
        return round(self.duration / self.dt)


class WorldConfig(BaseModel):
    """The disk-shaped workspace centred at the origin, and what is in it."""

    model_config = _CONFIG

    workspace_radius: Num = Field(
        gt=0, le=MAX_LENGTH,
        description="Radius in m of the workspace disk at the origin (R, or R_w).",
    )
    sensing_radius: Num = Field(
        gt=0, le=MAX_LENGTH,
        description="Sensing and communication radius in m (R_c = R_s, or R).",
    )
    obstacles: list[Point] = Field(
        default_factory=list,
        max_length=MAX_OBSTACLES,
        description="Stationary point obstacles p_k as [x, y] in m.",
    )


# "name" (a registered controller) or "package.module:ClassName".
CONTROLLER_PATTERN = r"^[A-Za-z_][A-Za-z0-9_.-]*(:[A-Za-z_][A-Za-z0-9_.]*)?$"


class ControllerSpec(BaseModel):
    """Which controller an agent runs (tether_agent.registry), and its parameters."""

    model_config = _CONFIG

    use: str = Field(
        pattern=CONTROLLER_PATTERN, max_length=200,
        description="A registered controller name (`tether controllers` lists them) or an "
        "import path package.module:ClassName.",
    )
    params: dict[str, Any] = Field(
        default_factory=dict,
        description="The controller's parameters, validated against its Params model.",
    )


# A plant: a registered name (`tether dynamics` lists them), a name of the scenario's
# plants section, or "package.module:ClassName".
PLANT_PATTERN = CONTROLLER_PATTERN


class DynamicsSpec(BaseModel):
    """An agent's plant (tether_plants.registry), its parameters and integrator."""

    model_config = _CONFIG

    use: str = Field(
        pattern=PLANT_PATTERN, max_length=200,
        description="A registered plant name (`tether dynamics` lists them: single_integrator, "
        "unicycle, double_integrator, fmu, ...) or an import path package.module:ClassName.",
    )
    params: dict[str, Any] = Field(
        default_factory=dict,
        description="The plant's parameters, validated against its Params model.",
    )
    integrator: Literal["euler", "rk4"] | None = Field(
        None, description="euler or rk4 for a plant given as a derivative; default: "
        "time.integrator.")


PlantName = Annotated[str, Field(pattern=PLANT_PATTERN, max_length=200)]


_CONTROLLER_FIELD = Field(
    None, description="The agents' controller; default: the paper's law for the task.")


class FormationTask(BaseModel):
    """Formation control of single integrators with the decentralized navigation function."""

    model_config = _CONFIG

    kind: Literal["formation"] = Field(description="Task kind.")
    alpha: Num = Field(1.5, ge=ALPHA_RANGE[0], le=ALPHA_RANGE[1],
                       description="Tuning exponent alpha of phi_i (0.1 to 10).")
    gain: Num = Field(1.0, gt=0, le=MAX_GAIN,
                      description="Control gain K in u_i = -K grad phi_i (> 0).")
    collision_buffer: Num = Field(
        0.4, gt=0, description="delta_1 in m: collision zone around agents, obstacles, boundary."
    )
    connectivity_buffer: Num = Field(
        0.4, gt=0, description="delta_2 in m: escape ring inside the sensing radius."
    )
    shape: dict[str, Point] = Field(
        description="Desired position [x, y] of every agent; c_ij = shape[i] - shape[j]."
    )
    edges: list[tuple[str, str]] = Field(
        default_factory=list,
        description="Desired neighbourhood N_i^f as undirected [id, id] pairs.",
    )
    tolerance: Num = Field(
        1e-3,
        gt=0,
        description="Converged when the sum over desired edges of the squared error is below it.",
    )
    initial_graph: Literal["contains_desired", "connected"] = Field(
        "contains_desired",
        description="What the start must give: contains_desired (the paper's assumption: every "
                    "desired edge within sensing range) or connected (a connected proximity "
                    "graph only).",
    )
    controller: ControllerSpec | None = _CONTROLLER_FIELD


class RendezvousTask(BaseModel):
    """Rendezvous of unicycles: dipolar navigation for informed robots, consensus for followers."""

    model_config = _CONFIG

    kind: Literal["rendezvous"] = Field(description="Task kind.")
    goal: Point = Field((0.0, 0.0), description="Common destination p* as [x, y] in m.")
    goal_heading: Num = Field(0.0, description="Desired final heading theta* in rad.")
    informed: list[str] = Field(
        min_length=1, description="Ids of the informed robots V_L, which know the goal."
    )
    alpha: Num = Field(1.2, ge=ALPHA_RANGE[0], le=ALPHA_RANGE[1],
                       description="Tuning exponent alpha (0.1 to 10).")
    epsilon: Num = Field(0.05, gt=0, le=MAX_GAIN,
                         description="epsilon_nh of the dipolar factor H_d (> 0).")
    gain_linear: Num = Field(1.0, gt=0, le=MAX_GAIN, description="Linear-speed gain k_v (> 0).")
    gain_angular: Num = Field(2.0, gt=0, le=MAX_GAIN, description="Turn-rate gain k_w (> 0).")
    collision_buffer: Num = Field(
        0.4, gt=0, description="delta_1 in m: collision zone at the workspace boundary."
    )
    connectivity_buffer: Num = Field(
        0.4, gt=0, description="delta_2 in m: escape ring inside the sensing radius."
    )
    tolerance: Num = Field(
        0.05,
        gt=0,
        description="Converged when every robot is within this distance (m) of the goal.",
    )
    heading_mode: Literal["paper", "reverse"] = Field(
        "paper",
        description=(
            '"paper" is the law as published; "reverse" lets robots drive backwards and adds '
            "an orientation term for followers so that theta* is reached; see docs/heading.md."
        ),
    )
    controller: ControllerSpec | None = _CONTROLLER_FIELD


class FreeTask(BaseModel):
    """No built-in goal: the agents run the controllers the scenario names, and the run is
    measured by the generic metrics only (connectivity, Fiedler value, distances)."""

    model_config = _CONFIG

    kind: Literal["free"] = Field(description="Task kind.")
    controller: ControllerSpec | None = Field(
        None, description="The agents' controller (required unless every agent names one).")
    informed: list[str] = Field(
        default_factory=list,
        description="Ids of the agents whose sensor also reads their own absolute position.",
    )
    collision_buffer: Num = Field(
        0.4, gt=0, description="delta_1 in m: random placement keeps agents this far apart, "
        "and from obstacles and the boundary.",
    )
    connectivity_buffer: Num = Field(
        0.4, gt=0, description="delta_2 in m: random placement links agents closer than "
        "sensing_radius - delta_2.",
    )


Task = Annotated[FormationTask | RendezvousTask | FreeTask, Field(discriminator="kind")]


class AgentSpec(BaseModel):
    """One agent: its id, its dynamics and optionally where it starts."""

    model_config = _CONFIG

    id: AgentId = Field(
        description="1 to 64 letters, digits, '_' or '-'; part of the agent's Zenoh keys."
    )
    dynamics: PlantName | DynamicsSpec = Field(
        description="The agent's plant: single_integrator (formation), unicycle (rendezvous), "
        "double_integrator, a name of the plants section, or {use, params, integrator} "
        "(docs/dynamics.md)."
    )
    start: list[Num] | None = Field(
        None,
        min_length=2,
        max_length=3,
        description="[x, y] for a plant without heading (single_integrator, "
        "double_integrator), [x, y, theta] for one with (unicycle); omitted: chosen by "
        "`placement`.",
    )
    start_state: dict[str, Num] = Field(
        default_factory=dict, max_length=64,
        description="Start of the plant's own state beyond x, y, theta, by name (e.g. "
        "{vx: 0.5}); a name left out starts at 0.",
    )
    controller: ControllerSpec | None = Field(
        None, description="This agent's own controller, instead of task.controller (mixed "
        "teams).")


class RandomPlacement(BaseModel):
    """Seeded random placement of the agents that have no start (see placement.py)."""

    model_config = _CONFIG

    kind: Literal["random"] = Field(description="Placement kind.")
    center: Point = Field((0.0, 0.0), description="Centre [x, y] in m of the placement disk.")
    radius: Num = Field(gt=0, le=MAX_LENGTH, description="Radius in m of the placement disk (> 0).")
    max_attempts: int = Field(
        1000,
        ge=1,
        le=MAX_PLACEMENT_ATTEMPTS,
        strict=True,
        description="Restarts before giving up with an error.",
    )


# A union of one for now; discriminated so that more kinds can be added without
# changing how files are read or how errors are reported.
Placement = Annotated[RandomPlacement, Field(discriminator="kind")]


class LockstepConfig(BaseModel):
    """How the world waits for commands in a distributed run (DESIGN.md, "Lock-step time")."""

    model_config = _CONFIG

    deadline: Num = Field(
        2.0,
        gt=0,
        le=3600,
        description="Wall-clock seconds the world waits each tick for every agent's command.",
    )
    on_miss: Literal["hold", "zero", "abort"] = Field(
        "hold",
        description="For an agent whose command missed the deadline: hold its last command, "
        "apply zero, or abort the run. Every miss is recorded as an event.",
    )


class MetricsConfig(BaseModel):
    """How often the costlier per-tick metrics are computed."""

    model_config = _CONFIG

    fiedler_every: int = Field(
        1,
        ge=1,
        le=10**6,
        strict=True,
        description="Compute the Fiedler value lambda_2 every this many ticks (NaN between; "
        "connectivity itself is checked exactly every tick). A sparse lambda_2 of 10,000 "
        "agents costs ~0.2 s, far more than the tick.",
    )


MAX_MESSAGE_BYTES = 65536


class NetworkConfig(BaseModel):
    """Neighbour messages: who hears an agent's broadcast, and how big it may be."""

    model_config = _CONFIG

    comm_radius: Num | None = Field(
        None, gt=0, le=MAX_LENGTH,
        description="A message sent with the commands of tick k reaches every agent within "
        "this distance (m) of its sender at state k; default: world.sensing_radius.")
    max_message_bytes: int = Field(
        256, ge=1, le=MAX_MESSAGE_BYTES, strict=True,
        description="Largest message, packed as msgpack (bytes); a larger one is dropped "
        "with a message_error event (the command still applies).")


class Scenario(BaseModel):
    """A complete scenario; `loading.load_scenario` returns it checked and resolved."""

    model_config = _CONFIG

    name: str = Field(
        pattern=SCENARIO_NAME_PATTERN,
        description="1 to 64 letters, digits, '_', '.' or '-', starting with a letter or digit; "
        "used in run-directory names.",
    )
    seed: int = Field(
        0, ge=0, le=2**32 - 1, strict=True, description="Seed of random placement and noise."
    )
    time: TimeConfig = Field(description="Simulated time.")
    world: WorldConfig = Field(description="Workspace, sensing radius and obstacles.")
    task: Task = Field(description="The control task: formation, rendezvous or free.")
    agents: list[AgentSpec] = Field(
        min_length=1, max_length=MAX_AGENTS, description="The agents, in the order commands apply."
    )
    placement: Placement | None = Field(
        None, description="How to place agents without a start; required if any lacks one."
    )
    lockstep: LockstepConfig = Field(
        default_factory=LockstepConfig,
        description="Deadline and missed-command policy of distributed runs.",
    )
    faults: list[Fault] = Field(
        default_factory=list, max_length=MAX_FAULTS,
        description="Faults to inject (kill_agent, stall_agent, drop_messages, delay, partition).",
    )
    noise: NoiseConfig = Field(
        default_factory=NoiseConfig, description="Seeded sensor noise on ranges and bearings."
    )
    metrics: MetricsConfig = Field(
        default_factory=MetricsConfig, description="Cadence of the costlier per-tick metrics."
    )
    network: NetworkConfig = Field(
        default_factory=NetworkConfig,
        description="Neighbour messages: range (comm_radius) and size bound.")
    plants: dict[Annotated[str, Field(pattern=AGENT_ID_PATTERN)], DynamicsSpec] = Field(
        default_factory=dict, max_length=1000,
        description="Named plants the agents' dynamics may name (shared params, one grid path "
        "for a campaign): name -> {use, params, integrator}.")

    @property
    def comm_radius(self) -> float:
        """The range of neighbour messages (the sensing radius unless network says)."""
        r = self.network.comm_radius
        return self.world.sensing_radius if r is None else r

    def to_json(self) -> str:
        """The resolved scenario as a file the loader reads back (aliases: a fault's
        ``from``/``to``), with a final newline."""
        return json.dumps(self.model_dump(mode="json", by_alias=True), indent=2) + "\n"

    @property
    def agent_ids(self) -> tuple[str, ...]:
        """Agent ids in scenario order (the order of every per-agent array)."""
        return tuple(a.id for a in self.agents)

    def index_of(self, agent_id: str) -> int:
        """Index of an agent in scenario order; O(N), build a dict for hot loops."""
        try:
            return self.agent_ids.index(agent_id)
        except ValueError:
            raise KeyError(f"no agent with id {agent_id!r}") from None

    def dynamics_of(self, i: int) -> tuple[str, dict[str, Any], str | None]:
        """Agent i's plant as (use, params, integrator), its plants-section name resolved."""
        d = self.agents[i].dynamics
        if isinstance(d, str):
            if d not in self.plants:
                return d, {}, None
            d = self.plants[d]
        return d.use, d.params, d.integrator

    def plant(self, i: int) -> Plant:
        """Agent i's plant, checked (tether_plants.registry); PlantProblem if it is not
        one, which a checked scenario's never is."""
        use, params, integrator = self.dynamics_of(i)
        text = json.dumps(params) if params else "{}"  # a name: no params (most agents)
        return cached_plant(use, text, integrator, self.time.integrator)

    @property
    def state_names(self) -> tuple[str, ...]:
        """The names of the run's state columns: x, y, theta, then every plant's own
        state, in the order the agents first name them."""
        names = dict.fromkeys(POSE)
        for i in range(len(self.agents)):
            names.update(dict.fromkeys(self.plant(i).own))
        return tuple(names)

    def start_states(self) -> np.ndarray:
        """(N, S) float64 start states in the columns of :attr:`state_names`: the pose of
        :meth:`starts_array`, each plant's own state from ``start_state`` (0 if not
        given), NaN in the columns of states an agent's plant does not have."""
        names = self.state_names
        out = np.full((len(self.agents), len(names)), np.nan)
        out[:, :3] = self.starts_array()
        column = {name: k for k, name in enumerate(names)}
        for i, a in enumerate(self.agents):
            for name in self.plant(i).own:
                out[i, column[name]] = a.start_state.get(name, 0.0)
        return out

    def starts_array(self) -> np.ndarray:
        """(N, 3) float64 start poses x, y, theta (theta 0 for single integrators).

        Only valid once resolved (every agent has a start); raises ValueError otherwise.
        """
        out = np.zeros((len(self.agents), 3), dtype=np.float64)
        for i, a in enumerate(self.agents):
            if a.start is None or len(a.start) not in (2, 3):
                raise ValueError(f"agents[{i}] ({a.id!r}) has no resolved start")
            out[i, : len(a.start)] = a.start
        return out


@functools.lru_cache(maxsize=1024)
def cached_plant(use: str, params: str, integrator: str | None, default: str) -> Plant:
    """One plant per distinct spec (``params`` as JSON, in order: an FMU's mapping order
    is its control's), built once per process."""
    return make_plant(use, json.loads(params), integrator, default)


def scenario_json_schema() -> dict[str, object]:
    """The JSON Schema of a scenario file, as printed by `tether schema`."""
    schema: dict[str, object] = {"$schema": "https://json-schema.org/draft/2020-12/schema"}
    schema.update(Scenario.model_json_schema())
    schema["$comment"] = f"Tether scenario schema version {SCHEMA_VERSION}"
    return schema
