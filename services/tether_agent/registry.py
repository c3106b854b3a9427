"""Which controller each agent of a scenario runs: the registry of installed controllers
(the entry-point group ``tether.controllers``) and the scenario's choices, checked.

``task.controller: {use, params}`` sets every agent's law, ``agents[i].controller``
one agent's; without either an agent runs its task's paper law (``formation``
or ``rendezvous``, registered like anyone's). ``use`` is a registered name or
an import path ``package.module:ClassName``. Everything is checked before a run
starts, each problem with its path: the class must import and be a
``tether.Controller``, the params must validate against its ``Params``, and it
must be made for the agent's dynamics (and task, if it names one).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pydantic import BaseModel, ValidationError

from tether_agent.api import Controller
from tether_core.errors import Problem, ScenarioInvalid
from tether_core.plugins import import_class

if TYPE_CHECKING:
    from tether_schemas.scenario import ControllerSpec, Scenario

GROUP = "tether.controllers"
PAPER_LAW = {"formation": "formation", "rendezvous": "rendezvous"}


@dataclass(frozen=True)
class Choice:
    """One agent's controller: the class, its validated params, and where it was chosen."""

    use: str
    cls: type[Controller[Any]]
    params: BaseModel
    path: str  # "task.controller", "agents[3].controller", or "task" (the paper's law)


def installed() -> dict[str, str]:
    """Registered name -> "module:Class", of every installed controller."""
    return {ep.name: ep.value for ep in entry_points(group=GROUP)}


def load_class(use: str) -> type[Controller[Any]]:
    """The class a ``use`` names; LookupError with a sentence saying why not."""
    names = installed()
    target = names.get(use, use)
    if ":" not in target:
        known = ", ".join(sorted(names)) or "none"
        raise LookupError(f"{use!r} is not an installed controller (installed: {known}) "
                          "nor an import path package.module:ClassName; names come from "
                          "installed packages (Tether's examples: pip install -e "
                          "examples/controllers)")
    return import_class(use, target, Controller, (
        "Tether imports controllers as Python does, from the installed packages and "
        "PYTHONPATH (not from the scenario's folder): install the package that holds "
        "{top!r} (pip install -e DIR), or put the folder that holds {top}/ on PYTHONPATH "
        "(PYTHONPATH=DIR tether run ...)"))


def load_checked(path: str | Path, resources: bool = False) -> tuple[Scenario, list[Choice]]:
    """A scenario file as `tether run` takes it: loaded, checked and resolved, and every
    agent's controller found, with its params validated (ScenarioError otherwise);
    ``resources``: the plants' resources too (an FMU's file and variables: `tether
    validate` and `tether run`, not an agent process, which loads no plant)."""
    from tether_schemas.checks import check_plant_resources
    from tether_schemas.loading import load_scenario

    scenario = load_scenario(path)
    chosen = choices(scenario, str(path))
    if resources:
        problems = check_plant_resources(scenario)
        if problems:
            raise ScenarioInvalid(problems, str(path))
    return scenario, chosen


def choices(scenario: Scenario, source: str = "") -> list[Choice]:
    """Every agent's controller in agent order; ScenarioInvalid naming every problem."""
    problems: list[Problem] = []
    out: list[Choice] = []
    cache: dict[tuple[str, str], Choice | None] = {}
    for i, (spec, path) in enumerate(_specs(scenario, problems)):
        if spec is None:
            continue
        key = (path, spec.model_dump_json())
        if key not in cache:
            cache[key] = _choose(spec, path, problems)
        choice = cache[key]
        if choice is None:
            continue
        _check_fits(scenario, i, choice, problems)
        out.append(choice)
    if problems:
        raise ScenarioInvalid(_unique(problems), source)
    return out


def _specs(scenario: Scenario,
           problems: list[Problem]) -> Iterator[tuple[ControllerSpec | None, str]]:
    from tether_schemas.scenario import ControllerSpec

    task = scenario.task
    default: ControllerSpec | None = task.controller
    path = "task.controller"
    if default is None and task.kind in PAPER_LAW:
        default, path = ControllerSpec(use=PAPER_LAW[task.kind]), "task"
    for i, agent in enumerate(scenario.agents):
        if agent.controller is not None:
            yield agent.controller, f"agents[{i}].controller"
        elif default is not None:
            yield default, path
        else:
            problems.append(Problem("task.controller", (
                f"required for kind {task.kind} (there is no built-in law) unless every agent "
                f"names its own; installed: {', '.join(sorted(installed()))}")))
            yield None, path


def _choose(spec: ControllerSpec, path: str, problems: list[Problem]) -> Choice | None:
    where = path if path != "task" else "task.kind"
    try:
        cls = load_class(spec.use)
    except LookupError as exc:
        problems.append(Problem(f"{where}.use" if path != "task" else where, str(exc)))
        return None
    try:
        text = json.dumps(spec.params, allow_nan=False)
    except (TypeError, ValueError) as exc:  # a NaN, or a value JSON cannot hold
        problems.append(Problem(f"{path}.params", f"not JSON values: {exc} (for {spec.use})"))
        return None
    try:
        params = validate_params(cls, text)
    except ValidationError as exc:
        for err in exc.errors():
            loc = ".".join(str(p) for p in err["loc"])
            problems.append(Problem(f"{path}.params" + (f".{loc}" if loc else ""),
                                    f"{err['msg']} (for {spec.use})"))
        return None
    return Choice(spec.use, cls, params, path)


def validate_params(cls: type[Controller[Any]], text: str) -> BaseModel:
    """A scenario's params (``text``: their JSON) as ``cls.Params``, strictly: a value must
    already have its field's type (JSON's types: ``"0.1"`` is no float, ``"no"`` no bool,
    an int is a float, a list a tuple), as the scenario's own numbers must."""
    return cls.Params.model_validate_json(text, strict=True)


def _check_fits(scenario: Scenario, i: int, choice: Choice, problems: list[Problem]) -> None:
    agent = scenario.agents[i]
    cls = choice.cls
    where = f"{choice.path}.use" if choice.path != "task" else "task.kind"
    kind = scenario.plant(i).kind
    if kind not in cls.dynamics:
        problems.append(Problem(f"agents[{i}].dynamics", (
            f"{choice.use} is for {' or '.join(cls.dynamics)} agents, and {agent.id} is a "
            f"{kind}")))
    tasks: Any = getattr(cls, "tasks", None)
    if tasks is not None and scenario.task.kind not in tasks:
        problems.append(Problem(where, (
            f"{choice.use} needs a {' or '.join(tasks)} task, and this one is "
            f"{scenario.task.kind}")))


def _unique(problems: list[Problem]) -> list[Problem]:
    """One line per problem, however many agents share it."""
    return list(dict.fromkeys(problems))
