"""The controllers of some agents of a run and how they answer: one place for agent
processes (one agent), agent hosts (many) and the in-process runner (all).

A controller is users' code, so everything it does wrong is caught here, per
agent: an exception in ``step`` (or ``step_batch``) is a *controller error*, an
answer that is not two finite numbers an *invalid command*. Either way the agent
sends no command for that tick and says why (tether_bus.agentwire's
``no_command``), so that the world applies the miss policy at once instead of
waiting for the deadline. The traceback goes to the process's log, once per
agent and distinct error. A neighbour message is packed here, and one that is too
large or no msgpack value is not sent: the command goes without it, with the reason
(the world's ``message_error`` event).
"""

from __future__ import annotations

import math
import sys
import traceback
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from tether_agent.api import AgentInfo, Batch, Command, Controller, Reading, batch_data
from tether_agent.registry import Choice, choices
from tether_bus.codec import pack_message
from tether_core import controllers as core
from tether_core.errors import ControllerError
from tether_core.reading import BatchReading, SensorReading

if TYPE_CHECKING:
    from tether_schemas.scenario import Scenario

# (reason, error): why an agent answered a tick without a command.
Failure = tuple[str, str]
CONTROLLER_ERROR, INVALID_COMMAND = "controller_error", "invalid_command"
MAX_ERROR_TEXT = 300


@dataclass
class Replies:
    """A tick's answers of a team: its commands, by agent (scenario index) or as the arrays
    of every row of the batch, and the agents that answered without one; with the arrays,
    the agents' neighbour messages (packed) and why some were not sent (in the dict
    form, each Command holds its own)."""

    commands: dict[int, core.Command] | tuple[np.ndarray, np.ndarray]
    failed: dict[int, Failure]
    messages: dict[int, bytes] = field(default_factory=dict)
    message_errors: dict[int, str] = field(default_factory=dict)

    def mail(self) -> tuple[dict[int, bytes], dict[int, str]]:
        """The messages by sender, and the message errors by agent, in either form."""
        if not isinstance(self.commands, dict):
            return self.messages, self.message_errors
        return ({k: c.message for k, c in self.commands.items() if c.message is not None},
                {k: c.message_error for k, c in self.commands.items() if c.message_error})


def agent_info(scenario: Scenario, k: int) -> AgentInfo:
    """What agent k knows of itself and its task (api.AgentInfo)."""
    a = scenario.agents[k]
    task = scenario.task
    plant = scenario.plant(k)
    return AgentInfo(id=a.id, index=k, dynamics=plant.kind, dt=scenario.time.dt,
                     sensing_radius=scenario.world.sensing_radius,
                     informed=a.id in getattr(task, "informed", ()), task=task,
                     rng=AgentInfo.rng_for(scenario.seed, a.id), own=plant.own,
                     bounds=plant.bounds())


class Team:
    """The controllers of agents ``agents`` (scenario indices, ascending)."""

    def __init__(self, scenario: Scenario, agents: Sequence[int],
                 chosen: Sequence[Choice] | None = None) -> None:
        self.agent_ids = scenario.agent_ids
        self.message_limit = scenario.network.max_message_bytes
        chosen = chosen if chosen is not None else choices(scenario)
        self.controllers: dict[int, Controller[Any]] = {}
        groups: dict[type[Controller[Any]], list[int]] = {}
        for k in agents:
            choice = chosen[k]
            self.controllers[k] = _build(choice, agent_info(scenario, k))
            groups.setdefault(choice.cls, []).append(k)
        self.groups = list(groups.items())
        self._reported: set[tuple[int, str]] = set()

    def answer_one(self, k: int, reading: SensorReading) -> core.Command | Failure:
        """Agent k's answer to its reading of this tick."""
        controller = self.controllers[k]
        try:
            if getattr(controller, "_plain", False):  # the paper's laws (laws.py)
                return self._plain_checked(
                    k, reading.tick, controller._law_command(reading))  # type: ignore[attr-defined]
            command = controller.step(Reading.of(reading))
        except Exception as exc:
            return self._error(k, exc)
        return self._checked(k, reading.tick, command)

    def answer(self, batch: BatchReading) -> Replies:
        """The answers of the batch's agents (each on its own rows only)."""
        rows = batch.agents.tolist()
        if len(self.groups) == 1:
            return self._answer_group(self.groups[0][0], Batch(batch, self.agent_ids))
        position = {k: r for r, k in enumerate(rows)}
        out = Replies({}, {})
        whole = Batch(batch, self.agent_ids)
        for cls, members in self.groups:
            mine = [position[k] for k in members if k in position]
            if not mine:
                continue
            share = whole.take(mine)
            part = self._answer_group(cls, share)
            out.failed.update(part.failed)
            assert isinstance(out.commands, dict)
            messages, errors = part.mail()
            for k, c in commands_by_agent(part.commands, batch_data(share)).items():
                out.commands[k] = core.Command(c.tick, c.control, c.phi, messages.get(k),
                                               errors.get(k, ""))
        return out

    # -- one class of controllers on its rows ----------------------------------------------

    def _answer_group(self, cls: type[Controller[Any]], batch: Batch) -> Replies:
        agents = batch.agents.tolist()
        members = [self.controllers[k] for k in agents]
        own = getattr(cls.step_batch, "__func__", None)  # None: not a classmethod (a bug)
        if own is Controller.step_batch.__func__:  # type: ignore[attr-defined]
            return self._each(agents, batch)  # the default: each agent on its own
        # A batch that fails fails for every agent of it: calling step now would update
        # memory that step_batch may already have changed, twice in one tick.
        try:
            answered = cls.step_batch(members, batch)
        except Exception as exc:
            failure = self._error(agents[0], exc, batch=len(agents))
            return Replies({}, dict.fromkeys(agents, failure))
        if isinstance(answered, tuple):
            return self._checked_arrays(agents, batch.tick, answered)
        if not isinstance(answered, list) or len(answered) != len(agents):
            got = (f"a list of {len(answered)}" if isinstance(answered, list)
                   else type(answered).__name__)
            error = f"step_batch returned {got} for {len(agents)} agents"
            return Replies({}, dict.fromkeys(agents, (INVALID_COMMAND, error)))
        return self._collect(agents, batch.tick, answered)

    def _each(self, agents: list[int], batch: Batch) -> Replies:
        answers: list[Command | BaseException] = []
        for r, k in enumerate(agents):
            try:
                answers.append(self.controllers[k].step(batch.reading(r)))
            except Exception as exc:
                answers.append(exc)
        return self._collect(agents, batch.tick, answers)

    def _collect(self, agents: list[int], tick: int, answers: Sequence[Any]) -> Replies:
        out = Replies({}, {})
        assert isinstance(out.commands, dict)
        for k, answer in zip(agents, answers, strict=True):
            got = (self._error(k, answer) if isinstance(answer, BaseException)
                   else self._checked(k, tick, answer))
            if isinstance(got, core.Command):
                out.commands[k] = got
            else:
                out.failed[k] = got
        return out

    def _checked_arrays(self, agents: list[int], tick: int, arrays: tuple[Any, ...]) -> Replies:
        control, phi = (np.asarray(a, dtype=np.float64) for a in arrays[:2])
        n = len(agents)
        if len(arrays) not in (2, 3) or control.shape != (n, 2) or phi.shape != (n,):
            error = (f"step_batch returned arrays of shapes {control.shape} and {phi.shape}, "
                     f"expected ({n}, 2) and ({n},)" if len(arrays) in (2, 3) else
                     f"step_batch returned a tuple of {len(arrays)}, expected (control, phi) "
                     "or (control, phi, messages)")
            return Replies({}, {k: (INVALID_COMMAND, error) for k in agents})
        messages, errors = self._batch_messages(agents, arrays[2] if len(arrays) == 3 else None)
        good = np.isfinite(control).all(axis=1) & np.isfinite(phi)
        if good.all():
            return Replies((control, phi), {}, messages, errors)
        out = Replies({}, {})
        assert isinstance(out.commands, dict)
        for r, k in enumerate(agents):
            if good[r]:
                out.commands[k] = core.Command(
                    tick, (float(control[r, 0]), float(control[r, 1])), float(phi[r]),
                    messages.get(k), errors.get(k, ""))
            else:
                out.failed[k] = (INVALID_COMMAND, "the command is not two finite numbers")
        return out

    def _batch_messages(self, agents: list[int],
                        given: Any) -> tuple[dict[int, bytes], dict[int, str]]:
        """The messages step_batch returned with its arrays, packed, by agent."""
        if given is None:
            return {}, {}
        try:
            values = list(given)
        except TypeError:
            values = []
        if len(values) != len(agents):
            error = f"step_batch returned {len(values)} messages for {len(agents)} agents"
            return {}, dict.fromkeys(agents, error)
        messages, errors = {}, {}
        for k, value in zip(agents, values, strict=True):
            packed, error = self._message(value)
            if packed is not None:
                messages[k] = packed
            if error:
                errors[k] = error
        return messages, errors

    def _message(self, value: Any) -> tuple[bytes | None, str]:
        """A controller's message packed for the world, or why it cannot be sent."""
        if value is None:
            return None, ""
        try:
            return pack_message(value, self.message_limit), ""
        except ValueError as exc:
            return None, str(exc)[:MAX_ERROR_TEXT]

    # -- one answer ----------------------------------------------------------------------

    def _checked(self, k: int, tick: int, command: Any) -> core.Command | Failure:
        """The wire's rule: two finite numbers and a finite phi (else the world would drop
        the message as malformed)."""
        if not isinstance(command, Command):
            return INVALID_COMMAND, f"step returned {type(command).__name__}, not a Command"
        try:
            control = tuple(float(x) for x in command.control)
            phi = float(command.phi)
        except (TypeError, ValueError):
            return INVALID_COMMAND, "the command's control or phi is not numbers"
        if len(control) != 2 or not all(math.isfinite(x) for x in (*control, phi)):
            return INVALID_COMMAND, (f"the command is not two finite numbers and a finite phi: "
                                     f"control {command.control!r}, phi {command.phi!r}")
        message, error = self._message(command.message)
        return core.Command(tick, (control[0], control[1]), phi, message, error)

    def _plain_checked(self, k: int, tick: int, c: core.Command) -> core.Command | Failure:
        """A law's own command as :meth:`_checked` takes its :class:`Command` (control,
        phi, no message): as it is when it holds two floats and a float, all finite (one
        sum: an inf or NaN makes it non-finite; an overflow only takes the long way)."""
        control, phi = c.control, c.phi
        if (type(control) is tuple and len(control) == 2 and type(control[0]) is float
                and type(control[1]) is float and type(phi) is float and c.tick == tick
                and c.message is None and not c.message_error
                and math.isfinite(control[0] + control[1] + phi)):
            return c
        return self._checked(k, tick, Command(control, phi))

    def _error(self, k: int, exc: BaseException, batch: int = 0) -> Failure:
        """The failure of agent k's controller (``batch``: of a step_batch of that many
        agents, k the first)."""
        text = f"{type(exc).__name__}: {exc}"[:MAX_ERROR_TEXT]
        if (k, text) not in self._reported:  # the traceback once per agent and error
            self._reported.add((k, text))
            whose = (f"the step_batch of {batch} agents from {self.agent_ids[k]}" if batch
                     else f"agent {self.agent_ids[k]}: its controller")
            print(f"{whose} raised:", file=sys.stderr)
            traceback.print_exception(exc, file=sys.stderr)
        return CONTROLLER_ERROR, text


def _build(choice: Choice, info: AgentInfo) -> Controller:
    try:
        return choice.cls(info, choice.params)
    except Exception as exc:
        raise ControllerError(
            f"The controller of agent {info.id} ({choice.use}) raised "
            f"{type(exc).__name__} when it was built: {exc}") from exc


def commands_by_agent(commands: dict[int, core.Command] | tuple[np.ndarray, np.ndarray],
                      batch: BatchReading | None) -> dict[int, core.Command]:
    """Commands by agent index, from arrays of ``batch``'s rows (or as they are)."""
    if isinstance(commands, dict):
        return commands
    assert batch is not None, "arrays of commands come with their batch"
    control, phi = commands
    return {k: core.Command(batch.tick, (c[0], c[1]), p) for k, c, p in
            zip(batch.agents.tolist(), control.tolist(), phi.tolist(), strict=True)}
