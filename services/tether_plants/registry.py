"""Which plant each agent has: the registry of installed plants (the entry-point group
``tether.dynamics``, and the built-in ones, registered or not) and a plant's spec made
into a checked :class:`Plant`.

``use`` is a registered name or an import path ``package.module:ClassName``, exactly as
for controllers (tether_agent.registry). A spec's problems are sentences; the scenario's
checks (tether_schemas.checks) put the field paths on them. The registry lives below the
scenario's schema because a plant decides what a scenario's start is (whether theta is
given, and placement draws it) and what its own state is called.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any

from pydantic import BaseModel, ValidationError

from tether_core.plants import BUILT_IN, INTEGRATORS, Bounds, Dynamics
from tether_core.plugins import import_class

GROUP = "tether.dynamics"
# The plants every Tether has, whatever is installed (pyproject.toml registers them too).
KNOWN = {name: f"{cls.__module__}:{cls.__qualname__}" for name, cls in BUILT_IN.items()}
KNOWN["fmu"] = "tether_plants.fmu:Fmu"


class PlantProblem(Exception):
    """What is wrong with one plant spec: (field below the spec, e.g. ``params.path``, or
    "" for the spec itself; sentence) pairs."""

    def __init__(self, problems: list[tuple[str, str]]) -> None:
        self.problems = problems
        super().__init__("; ".join(m for _, m in problems))


@dataclass(frozen=True)
class Plant:
    """One plant of a scenario: its class, validated params and integrator, and the cheap
    instance that says its state, control and bounds (the world builds its own)."""

    use: str
    cls: type[Dynamics[Any]]
    params: BaseModel
    integrator: str
    model: Dynamics[Any] = field(compare=False, repr=False)

    @property
    def kind(self) -> str:
        """What controllers declare they are for (Controller.dynamics)."""
        return self.model.kind or self.use

    @property
    def state(self) -> tuple[str, ...]:
        return tuple(self.model.state)

    @property
    def own(self) -> tuple[str, ...]:
        return self.model.own()

    @property
    def heading(self) -> bool:
        return bool(self.model.heading)

    @property
    def control(self) -> tuple[str, str]:
        return self.model.control

    def bounds(self) -> Bounds:
        return self.model.bounds()

    def build(self) -> Dynamics[Any]:
        """A fresh instance for a run (the world's)."""
        return self.cls(self.params, integrator=self.integrator)


def installed() -> dict[str, str]:
    """Registered name -> "module:Class" of every plant: the built-ins and the installed."""
    return KNOWN | {ep.name: ep.value for ep in entry_points(group=GROUP)}


def load_class(use: str) -> type[Dynamics[Any]]:
    """The class a ``use`` names; LookupError with a sentence saying why not."""
    if use in BUILT_IN:
        return BUILT_IN[use]
    names = installed()
    target = names.get(use, use)
    if ":" not in target:
        known = ", ".join(sorted(names))
        raise LookupError(f"{use!r} is not an installed plant (installed: {known}) nor an "
                          "import path package.module:ClassName")
    return import_class(use, target, Dynamics, (
        "Tether imports plants as Python does, from the installed packages and PYTHONPATH: "
        "install the package that holds {top!r} (pip install -e DIR)"))


def make_plant(use: str, params: dict[str, Any], integrator: str | None,
               default_integrator: str = "euler") -> Plant:
    """The plant of a spec, checked: its class loads, its params validate, its declared
    state and control make sense, and the integrator applies; PlantProblem otherwise."""
    try:
        cls = load_class(use)
    except LookupError as exc:
        raise PlantProblem([("use", str(exc))]) from None
    try:
        text = json.dumps(params, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise PlantProblem([("params", f"not JSON values: {exc} (for {use})")]) from None
    try:
        validated = cls.Params.model_validate_json(text, strict=True)
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            loc = ".".join(str(p) for p in err["loc"])
            problems.append(("params" + (f".{loc}" if loc else ""), f"{err['msg']} (for {use})"))
        raise PlantProblem(problems) from None
    if integrator is not None and not cls.integrated():
        raise PlantProblem([("integrator", (
            f"{use} steps itself (it defines advance, not derivative), so Tether's "
            f"integrator does not apply; leave integrator out"))])
    chosen = integrator or default_integrator
    if chosen not in INTEGRATORS:
        raise PlantProblem([("integrator", f"{chosen!r} is not one of {INTEGRATORS}")])
    try:
        model = cls(validated, integrator=chosen)
    except Exception as exc:  # users' code
        raise PlantProblem([("", f"{use}({type(validated).__name__}) raised "
                                 f"{type(exc).__name__}: {exc}")]) from None
    _check_names(use, model)
    return Plant(use, cls, validated, chosen, model)


def _check_names(use: str, model: Dynamics[Any]) -> None:
    state, control = tuple(model.state), tuple(model.control)
    problems = []
    if state[:3] != ("x", "y", "theta"):
        problems.append(("", f"{use}'s state {list(state)} does not start with x, y, theta"))
    if len(set(state)) != len(state):
        problems.append(("", f"{use}'s state {list(state)} names a variable twice"))
    if len(control) != 2:
        problems.append(("", f"{use}'s control {list(control)} is not two names (a command "
                             "is two numbers)"))
    try:
        (lo0, hi0), (lo1, hi1) = model.bounds()
        if not (lo0 <= hi0 and lo1 <= hi1):
            problems.append(("", f"{use}'s bounds {model.bounds()} have a low above a high"))
    except Exception as exc:  # users' code
        problems.append(("", f"{use}.bounds() raised {type(exc).__name__}: {exc}"))
    if problems:
        raise PlantProblem(problems)


def resolve_paths(use: str, params: dict[str, Any], folder: str) -> dict[str, Any]:
    """``params`` with the plant's file paths made absolute against ``folder`` (the
    scenario file's); as they are when the plant does not load (validation says why)."""
    cls = _class_or_none(use)
    return params if cls is None else cls.resolve_paths(params, folder)


@functools.lru_cache(maxsize=256)
def _class_or_none(use: str) -> type[Dynamics[Any]] | None:
    """:func:`load_class`, once per name (10,000 agents' specs name a handful of plants)."""
    try:
        return load_class(use)
    except LookupError:
        return None
