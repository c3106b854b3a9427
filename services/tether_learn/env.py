"""The PettingZoo environment over the in-process simulation (``tether.envs.parallel_env``).

One ``step(actions)`` is one tick of tether_world.lockstep's loop, the code of ``tether
run --inprocess`` and of the world service: faults, noise, neighbour messages, the miss
policy, the integrator. Only the way the commands of a tick are gathered differs
(:class:`EnvAgents`: the actions given to ``step``, clipped to the action space as the
``policy`` controller clips its model's output). So an episode of seed s is the run of
``env.scenario`` (the episode's resolved scenario), and a policy that gave these actions
from these observations gives the same trajectory in a distributed ``tether run``.

An agent's observation is :class:`~tether_learn.observation.Observation`'s encoding of
its own reading (or a user's encoder's); rewards and terminations are
tether_learn.rewards'. ``reset(seed=s)`` starts the episode of scenario seed s (with
``starts="random"``: every start dropped and placed by the scenario's ``placement``, as
``tether sweep`` and campaigns do for seed s); ``reset()`` the next seed after the last
one (the first: ``seed`` if given, else the scenario's own).
"""

from __future__ import annotations

import copy
import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np

from tether_agent.api import Reading
from tether_agent.team import INVALID_COMMAND
from tether_bus.codec import pack_message
from tether_core.controllers import Command
from tether_core.errors import InputError
from tether_core.reading import BatchReading, from_readings
from tether_learn.actions import Action, message_of
from tether_learn.mlp import LEARN_EXTRA
from tether_learn.observation import Observation
from tether_learn.rewards import Reward, Rewarder, State, UserReward, check_terminations
from tether_orchestrator.sweep import seeded_variant
from tether_schemas.loading import parse_scenario, read_document
from tether_schemas.scenario import Scenario
from tether_world.faults import Readings, TickFaults
from tether_world.lockstep import Answers, LockStep, SameProcessAgents
from tether_world.simulation import Event, Simulation

try:
    from gymnasium import spaces
    from pettingzoo import ParallelEnv
except ImportError as exc:
    raise ImportError(f"tether.envs needs pettingzoo and gymnasium ({exc.name} is not "
                      f"installed), which are in Tether's 'learn' extra: {LEARN_EXTRA}.",
                      name=exc.name) from None

MAX_SEED = 2**32 - 1
DEFAULT_TERMINATIONS = ("contact", "disconnected")


class EnvAgents(SameProcessAgents):
    """The environment's side of the lock-step loop (a tether_world.lockstep.Agents): the
    commands of a tick are the (clipped) actions that ``step`` was given."""

    def __init__(self, scenario: Scenario, action: Action) -> None:
        super().__init__()
        self.n = len(scenario.agents)
        self.action = action
        self.limit = scenario.network.max_message_bytes
        self.readings: Readings = []
        self.faults = TickFaults()
        self.actions = np.zeros((self.n, action.size))
        self.tick = 0

    def send(self, readings: Readings, faults: TickFaults) -> None:
        self.readings, self.faults = readings, faults

    def gather(self, faults: TickFaults) -> Answers:
        a = self.actions
        # An agent without a reading computes nothing; a lost command never arrives.
        skip = faults.no_reading | faults.command_lost
        good = np.asarray(np.isfinite(a[:, :2]).all(axis=1))
        self._mail = self._messages(good, skip)
        if not skip and good.all():
            self._failed = {}
            return np.ascontiguousarray(a[:, :2]), np.zeros(self.n)
        self._failed = {k: (INVALID_COMMAND, "the action is not two finite numbers")
                        for k in np.flatnonzero(~good).tolist() if k not in skip}
        return {k: Command(self.tick, (float(a[k, 0]), float(a[k, 1])), 0.0)
                for k in range(self.n) if good[k] and k not in skip}

    def _messages(self, good: np.ndarray,
                  skip: set[int]) -> tuple[dict[int, bytes], dict[int, str]]:
        if not self.action.messages:
            return {}, {}
        sent: dict[int, bytes] = {}
        errors: dict[int, str] = {}
        for k in range(self.n):
            if good[k] and k not in skip:
                try:
                    sent[k] = pack_message(message_of(self.actions[k], self.action), self.limit)
                except ValueError as exc:
                    errors[k] = str(exc)
        return sent, errors



class Episode:
    """One episode: its simulation, lock-step loop, rewards, events."""

    def __init__(self, scenario: Scenario, action: Action, reward: Reward | UserReward,
                 terminate_on: Iterable[str]) -> None:
        self.scenario = scenario
        self.sim = Simulation(scenario)
        self.agents = EnvAgents(scenario, action)
        self.events: list[Event] = []
        self.loop = LockStep(self.sim, self.agents, self.events.append)
        self.rewarder = Rewarder(self.sim, reward, terminate_on)
        self.loop.start()
        self.state = self.rewarder.state()


class TetherParallelEnv(ParallelEnv):  # type: ignore[misc]
    """A Tether scenario as a PettingZoo ParallelEnv (``tether.envs.parallel_env``)."""

    metadata: ClassVar[dict[str, Any]] = {
        "name": "tether_v0", "render_modes": ["rgb_array"], "render_fps": 10,
        "is_parallelizable": True}

    def __init__(self, scenario: str | Path | Mapping[str, Any] | Scenario, *,
                 observation: Any = None, action: Action | None = None,
                 reward: Reward | UserReward | None = None,
                 terminate_on: Iterable[str] = DEFAULT_TERMINATIONS,
                 starts: Literal["scenario", "random"] = "scenario",
                 seed: int | None = None, render_mode: str | None = None) -> None:
        self._doc, self._base = _scenario(scenario)
        if starts not in ("scenario", "random"):
            raise ValueError(f"starts is 'scenario' or 'random', not {starts!r}")
        if starts == "random":
            seeded_variant(self._doc, 0)  # a clear error now if there is no placement
        self.starts = starts
        self.encoder = observation if observation is not None else Observation()
        self.action = action if action is not None else Action()
        self.reward: Reward | UserReward = reward if reward is not None else Reward()
        self.terminate_on = tuple(terminate_on)
        check_terminations(self.terminate_on)
        self.render_mode = render_mode
        self.possible_agents = list(self._base.agent_ids)
        self.agents: list[str] = []
        low, high = (np.asarray(b, dtype=np.float64) for b in self.encoder.bounds())
        self._observation_space = spaces.Box(low, high, dtype=np.float64)
        boxes: dict[Any, Any] = {}
        rows_low, rows_high = [], []
        plants = [self._base.plant(k) for k in range(len(self._base.agents))]
        kinds = [(p.kind, p.bounds()) for p in plants]
        for kind in kinds:
            lo, hi = self.action.bounds(*kind)
            if kind not in boxes:
                boxes[kind] = spaces.Box(lo, hi, dtype=np.float64)
            rows_low.append(lo)
            rows_high.append(hi)
        self._action_spaces = {a.id: boxes[kind] for a, kind in zip(self._base.agents, kinds,
                                                                    strict=True)}
        self._low, self._high = np.array(rows_low), np.array(rows_high)
        self._next_seed = self._base.seed if seed is None else _seed(seed)
        self._episode: Episode | None = None
        self._obs = np.zeros((len(self.possible_agents), self._observation_space.shape[0]))
        self._renderer: Any = None

    # -- spaces (the same objects on every call, as PettingZoo asks) ---------------------

    def observation_space(self, agent: str) -> Any:
        return self._observation_space

    def action_space(self, agent: str) -> Any:
        return self._action_spaces[agent]

    # -- the episode ---------------------------------------------------------------------

    @property
    def scenario(self) -> Scenario:
        """The current episode's resolved scenario (its seed and starts): ``tether run``
        of it is this episode."""
        if self._episode is None:
            raise RuntimeError("reset() the environment first: there is no episode yet")
        return self._episode.scenario

    @property
    def sim(self) -> Simulation:
        if self._episode is None:
            raise RuntimeError("reset() the environment first: there is no episode yet")
        return self._episode.sim

    @property
    def events(self) -> list[Event]:
        """The episode's events so far (faults, dropped commands, edge breaks)."""
        return [] if self._episode is None else self._episode.events

    def scenario_document(self, controller: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """The episode's scenario as a document, every agent on ``controller`` (e.g.
        ``{"use": "policy", "params": {"path": "policy.npz"}}``) if given."""
        doc: dict[str, Any] = json.loads(self.scenario.to_json())
        if controller is not None:
            doc["task"]["controller"] = dict(controller)
            for spec in doc["agents"]:
                spec.pop("controller", None)
        return doc

    def trajectory(self) -> dict[str, np.ndarray]:
        """trajectory.npz's arrays of the episode so far."""
        return self.sim.trajectory()

    def reset(self, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
        if seed is not None:
            self._next_seed = _seed(seed)
        s = self._next_seed
        self._next_seed = (s + 1) % (MAX_SEED + 1)
        episode = Episode(self._episode_scenario(s), self.action, self.reward,
                          self.terminate_on)
        self._episode = episode
        self.agents = list(self.possible_agents)
        self._obs = self._encode(episode.agents.readings, episode.sim)
        infos = {a: {"seed": s} for a in self.agents}
        return dict(zip(self.agents, self._obs, strict=True)), infos

    def step(self, actions: Mapping[str, Any]) -> tuple[dict[str, Any], ...]:
        episode = self._episode
        if episode is None or not self.agents:
            raise RuntimeError("the episode is over (or never began): call reset()")
        ids = self.possible_agents
        try:
            a = np.array([actions[k] for k in ids], dtype=np.float64)
        except KeyError as exc:
            raise ValueError(f"step() needs an action for every agent; none for {exc}") from None
        if a.shape != self._low.shape:
            raise ValueError(f"the actions have shape {a.shape}; {len(ids)} agents of "
                             f"{self._low.shape[1]} numbers each were expected")
        sim = episode.sim
        episode.agents.actions = self.action.clip(a, self._low, self._high)
        episode.agents.tick = sim.tick
        prev = episode.state
        stop = episode.loop.step()
        now = episode.state = episode.rewarder.state()
        rewards = episode.rewarder.rewards(prev, now)
        truncated = sim.done or stop is not None
        terminated = not truncated and episode.rewarder.terminated(now)
        if sim.done:
            obs = self._encode(sim.read_batch(), sim)  # the last state's: no faults to apply
        else:
            obs = self._encode(episode.agents.readings, sim)
        blind = episode.agents.faults.no_reading if not sim.done else set()
        for k in blind:  # no reading this tick: the agent keeps what it saw last
            obs[k] = self._obs[k]
        self._obs = obs
        infos: dict[str, dict[str, Any]] = {agent: {} for agent in ids}
        for k in blind:
            infos[ids[k]]["no_reading"] = True
        if stop is not None:
            for info in infos.values():
                info["stop"] = stop[1]
        out = (dict(zip(ids, obs, strict=True)), dict(zip(ids, rewards.tolist(), strict=True)),
               dict.fromkeys(ids, terminated), dict.fromkeys(ids, truncated), infos)
        if terminated or truncated:
            self.agents = []
        return out

    def state(self) -> np.ndarray:
        """The true poses (N, 3) of the current state."""
        return self.sim.pose.copy()

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        from tether_learn.render import Renderer

        sim = self.sim
        if self._renderer is None or self._renderer[0] is not sim.scenario:
            self._renderer = (sim.scenario, Renderer(sim))
        frame: np.ndarray = self._renderer[1].frame(sim)
        return frame

    def close(self) -> None:
        self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        """Pickled without its episode and figure (vectorising wrappers copy the env
        before the first reset)."""
        out = dict(self.__dict__)
        out.update(_episode=None, _renderer=None, agents=[])
        return out

    # -- helpers -------------------------------------------------------------------------

    def _episode_scenario(self, seed: int) -> Scenario:
        if self.starts == "random":
            return parse_scenario(seeded_variant(self._doc, seed))
        if all(isinstance(a, dict) and a.get("start") is not None
               for a in self._doc.get("agents", [])):
            return self._base.model_copy(update={"seed": seed})
        doc = copy.deepcopy(self._doc)
        doc["seed"] = seed
        return parse_scenario(doc)

    def _encode(self, readings: Readings, sim: Simulation) -> np.ndarray:
        r_s = sim.sensor.sensing_radius
        if isinstance(self.encoder, Observation):
            batch = readings if isinstance(readings, BatchReading) else from_readings(
                readings, range(sim.n), {a: k for k, a in enumerate(sim.agent_ids)})
            return self.encoder.encode_batch(batch, r_s)
        plain = readings.readings(sim.agent_ids) if isinstance(readings, BatchReading) \
            else readings
        rows = [np.asarray(self.encoder.encode(Reading.of(r), r_s), dtype=np.float64).reshape(-1)
                for r in plain]
        return np.stack(rows)


def _seed(seed: int) -> int:
    seed = int(seed)
    if not 0 <= seed <= MAX_SEED:
        raise ValueError(f"a seed is an integer from 0 to {MAX_SEED}, not {seed}")
    return seed


def _scenario(source: str | Path | Mapping[str, Any] | Scenario) -> tuple[dict[str, Any],
                                                                          Scenario]:
    """The scenario's document and its resolved Scenario (InputError if it is not one)."""
    if isinstance(source, Scenario):
        return json.loads(source.to_json()), source
    if isinstance(source, str | Path):
        doc = read_document(source)
        return doc, parse_scenario(copy.deepcopy(doc), str(source))
    if isinstance(source, Mapping):
        doc = copy.deepcopy(dict(source))
        return doc, parse_scenario(copy.deepcopy(doc))
    raise InputError(f"A scenario is a file, a mapping or a Scenario, not "
                     f"{type(source).__name__}.")


def parallel_env(scenario: str | Path | Mapping[str, Any] | Scenario, *,
                 observation: Any = None, action: Action | None = None,
                 reward: Reward | UserReward | None = None,
                 terminate_on: Iterable[str] = DEFAULT_TERMINATIONS,
                 starts: Literal["scenario", "random"] = "scenario",
                 seed: int | None = None, render_mode: str | None = None) -> TetherParallelEnv:
    """A PettingZoo ParallelEnv of ``scenario`` (a file, a document or a Scenario):

    * ``observation``: an :class:`Observation` (default ``Observation()``), or your own
      encoder: an object with ``bounds() -> (low, high)`` and ``encode(reading:
      tether.Reading, sensing_radius) -> array``;
    * ``action``: the :class:`Action` bounds (default ``Action()``);
    * ``reward``: the default rewards' :class:`Reward` weights, or ``fn(prev: State, now:
      State, agent_id) -> float``;
    * ``terminate_on``: any of "contact", "disconnected", "edge_lost" (default the first
      two; ``()`` for none); truncation comes at the scenario's duration;
    * ``starts``: "scenario" (its starts, placement only for agents without one) or
      "random" (every start placed by its ``placement`` for the episode's seed);
    * ``seed``: the seed of the first ``reset()`` without one (default: the scenario's);
    * ``render_mode``: "rgb_array" for ``render()`` frames.
    """
    return TetherParallelEnv(scenario, observation=observation, action=action, reward=reward,
                             terminate_on=terminate_on, starts=starts, seed=seed,
                             render_mode=render_mode)


__all__ = ["EnvAgents", "Episode", "State", "TetherParallelEnv", "parallel_env"]
