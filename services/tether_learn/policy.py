"""The ``policy`` controller: a trained policy (tether.envs.save_mlp's ``.npz``, or an
ONNX model) run on the agent's own reading, encoded by the same
:class:`~tether_learn.observation.Observation` as the environment's, its output clipped
by the same :class:`~tether_learn.actions.Action` bounds:

    task:
      controller: {use: policy, params: {path: runs/policy.npz}}

``observation`` and ``action`` default to those saved in the file (``save_mlp(...,
observation=..., action=...)``), else to their defaults; given in the scenario, they must
agree with the file's. Everything about the file is checked when the params are
validated, so ``tether validate`` and ``tether run`` exit 2 on a missing or unreadable
file, a model whose input size is not the observation's or whose output is not the
action's (an ONNX model is run once on a zero observation to find out). A model that
answers NaN at run time gives a non-finite command, dropped as any controller's.

Relative paths are read from the current directory of the process (``tether run``'s
agent processes inherit it); on other machines the file must be at the same path.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar, Self

import numpy as np
from pydantic import Field, PrivateAttr, field_validator, model_validator

from tether_agent.api import AgentInfo, Batch, BatchAnswer, Command, Controller, Params, Reading
from tether_agent.api import batch_data as _batch_data
from tether_core.errors import InputError
from tether_learn.actions import Action, message_of
from tether_learn.mlp import MLP, LoadedPolicy, load_policy
from tether_learn.observation import Observation

# Loaded policies by (absolute path, size, mtime): every agent of a process that names the
# same file shares one read-only model, loaded once.
_LOADED: dict[tuple[str, int, int], LoadedPolicy] = {}


def loaded(path: str) -> LoadedPolicy:
    """The policy in ``path``, loaded once per process while the file is unchanged."""
    p = Path(path)
    try:
        stat = p.stat()
        key = (str(p.resolve()), stat.st_size, stat.st_mtime_ns)
    except OSError:
        return load_policy(path)  # raises the InputError that says why
    if key not in _LOADED:
        _LOADED[key] = load_policy(path)
    return _LOADED[key]


class PolicyParams(Params):
    path: str = Field(min_length=1, description="The policy file: a .npz written by "
                      "tether.envs.save_mlp, or an .onnx model; relative to the current "
                      "directory.")
    observation: Observation | None = Field(
        default=None, description="How the reading is encoded (tether.envs.Observation); "
        "default: the file's, else Observation's defaults.")
    action: Action | None = Field(
        default=None, description="The action's bounds (tether.envs.Action); default: the "
        "file's, else Action's defaults.")
    _model: Any = PrivateAttr(default=None)
    _observation: Observation = PrivateAttr(default_factory=Observation)
    _action: Action = PrivateAttr(default_factory=Action)

    @field_validator("path")
    @classmethod
    def _readable(cls, path: str) -> str:
        try:
            loaded(path)
        except InputError as exc:
            raise ValueError(str(exc)) from None
        return path

    @model_validator(mode="after")
    def _fits(self) -> Self:
        model = loaded(self.path)
        observation = _agreed("observation", self.observation, model, Observation)
        action = _agreed("action", self.action, model, Action)
        if model.in_size is not None and model.in_size != observation.size:
            raise ValueError(f"the policy {self.path} takes {model.in_size} inputs, and the "
                             f"observation {_shown(observation)} has {observation.size}")
        if model.out_size is None or model.in_size is None:
            _probe(model, observation.size)
        if model.out_size is not None and model.out_size != action.size:
            raise ValueError(f"the policy {self.path} gives {model.out_size} outputs, and the "
                             f"action {_shown(action)} has {action.size}")
        self._model, self._observation, self._action = model, observation, action
        return self

    def resolved(self) -> tuple[LoadedPolicy, Observation, Action]:
        return self._model, self._observation, self._action


def _agreed(name: str, given: Any, model: LoadedPolicy, cls: Any) -> Any:
    saved = model.meta.get(name)
    if saved is None:
        return given if given is not None else cls()
    try:
        theirs = cls.model_validate(saved)
    except ValueError as exc:
        raise ValueError(f"the {name} saved in {model.path} is not valid: {exc}") from None
    if given is not None and given != theirs:
        raise ValueError(f"the policy {model.path} was trained with the {name} "
                         f"{_shown(theirs)}, and the scenario says {_shown(given)}")
    return theirs


def _probe(model: LoadedPolicy, size: int) -> None:
    """Run the model once on a zero observation: its sizes, where the file leaves them
    open (an ONNX model's batch axes)."""
    try:
        out = model.act(np.zeros((1, size)))
    except Exception as exc:  # onnxruntime's errors have no common base
        raise ValueError(f"the policy {model.path} does not take an observation of {size} "
                         f"numbers: {exc}") from None
    if out.shape[0] != 1 or out.ndim != 2:
        raise ValueError(f"the policy {model.path} answered one observation with shape "
                         f"{out.shape}")
    model.out_size = out.shape[1]
    model.in_size = size


def _shown(spec: Any) -> str:
    return str(spec.model_dump(mode="json"))


class Policy(Controller[PolicyParams]):
    """A trained policy (tether.envs.save_mlp's .npz, or ONNX) on the agent's own reading,
    encoded as tether.envs.Observation, clipped to tether.envs.Action's bounds
    (docs/learning.md)."""

    Params: ClassVar[type[PolicyParams]] = PolicyParams
    #: The built-in plants; for a plug-in plant subclass it and name the plant's kind.
    dynamics: ClassVar[tuple[str, ...]] = ("single_integrator", "unicycle",
                                           "double_integrator")

    def __init__(self, agent: AgentInfo, params: PolicyParams) -> None:
        super().__init__(agent, params)
        self.model, self.observation, self.action = params.resolved()
        self.low, self.high = self.action.bounds(agent.dynamics, agent.bounds)

    def encode(self, reading: Reading) -> np.ndarray:
        """The observation row (1, size) of a reading (override for your own encoder)."""
        return self.observation.encode(reading, self.agent.sensing_radius)

    def step(self, reading: Reading) -> Command:
        row = self.action.clip(self.model.act(self.encode(reading)), self.low, self.high)[0]
        return Command(control=(float(row[0]), float(row[1])),
                       message=message_of(row, self.action))

    @classmethod
    def step_batch(cls, controllers: Sequence[Self], batch: Batch) -> BatchAnswer:
        """All rows in one pass when they share one policy, encoding and dynamics and the
        model is the NumPy MLP (whose rows do not depend on each other); else one by one."""
        first = controllers[0]
        same = all(c.params is first.params and c.agent.dynamics == first.agent.dynamics
                   and c.agent.bounds == first.agent.bounds
                   and type(c).encode is Policy.encode for c in controllers)
        if not (same and isinstance(first.model, MLP)):
            return super().step_batch(controllers, batch)
        x = first.observation.encode_batch(_batch_data(batch), first.agent.sensing_radius)
        rows = first.action.clip(first.model.act(x), first.low, first.high)
        control = np.ascontiguousarray(rows[:, :2])
        phi = np.zeros(len(rows))
        if not first.action.messages:
            return control, phi
        return control, phi, [message_of(r, first.action) for r in rows]
