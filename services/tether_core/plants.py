"""Plants: an agent's dynamics as a class (``tether.Dynamics``), the two integrators, and
the built-in plants. Pure numpy; the world steps every agent of one plant at once.

A plant's state is a row of floats named by ``state``; the first three are always x, y
and theta, what the sensors see (theta stays 0 for a plant without ``heading``), the rest
(velocities, ...) its own, which only its agent's controller reads (``reading.own``). Its
control is two numbers named by ``control``, saturated to ``bounds()`` before each step
(zero-order hold: constant over the step). A plant says how its state changes either as
a derivative ``derivative(state, control)`` (then Tether integrates it, by explicit Euler
or RK4) or as a whole step ``advance(state, control, dt)`` (a discrete plant, an FMU).

The built-ins, Euler by default, are today's plants bit for bit: ``single_integrator``
(x' = x + dt u) and ``unicycle`` (x' = x + dt v cos theta, y' = y + dt v sin theta,
theta' = wrap(theta + dt w)), the very expressions of :func:`tether_core.dynamics.euler_step`;
and ``double_integrator`` (state x, y, vx, vy; control ax, ay; x' = x + dt v,
v' = v + dt a, with the old v in x').
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, Generic, get_args

import numpy as np
from pydantic import BaseModel, Field
from typing_extensions import TypeVar

from tether_core.geometry import FloatArray, wrap_angles
from tether_core.params import Params

P = TypeVar("P", bound=Params, default=Params)
# ((lo, hi) of control[0], (lo, hi) of control[1])
Bounds = tuple[tuple[float, float], tuple[float, float]]
UNBOUNDED: Bounds = ((-math.inf, math.inf), (-math.inf, math.inf))
INTEGRATORS = ("euler", "rk4")
POSE = ("x", "y", "theta")

Derivative = Callable[[FloatArray, FloatArray], FloatArray]


def euler(f: Derivative, state: FloatArray, control: FloatArray, dt: float) -> FloatArray:
    """Explicit Euler with zero-order hold: x + dt f(x, u)."""
    return state + dt * f(state, control)


def rk4(f: Derivative, state: FloatArray, control: FloatArray, dt: float) -> FloatArray:
    """The classical fourth-order Runge-Kutta step, u held constant over the step."""
    half = 0.5 * dt
    k1 = f(state, control)
    k2 = f(state + half * k1, control)
    k3 = f(state + half * k2, control)
    k4 = f(state + dt * k3, control)
    return state + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


STEPS = {"euler": euler, "rk4": rk4}


class Dynamics(Generic[P]):
    """Base of every plant. Subclass it, declare ``Params`` (subclass :class:`Params`),
    ``state`` (starting with x, y, theta), ``control`` (two names), ``heading`` (whether
    theta is a state of the plant), and write ``derivative`` (integrated by Tether) or
    ``advance`` (a whole step). One instance serves every agent of the scenario that has
    the same plant and params; its arrays have one row per such agent.

    ``__init__`` must be cheap and open nothing: Tether builds plants to check a scenario.
    Files and libraries are opened in :meth:`start`, in the world's process only.
    """

    #: The params model; the scenario's ``params`` are validated against it.
    Params: ClassVar[type[BaseModel]] = Params
    #: The state's names: x, y, theta, then the plant's own (reading.own).
    state: tuple[str, ...] = POSE
    #: The two controls' names (what a controller's Command.control holds).
    control: tuple[str, str] = ("ux", "uy")
    #: theta is a state (a start is [x, y, theta], placement draws it); else theta is 0.
    heading: bool = False
    #: The kind controllers declare they are for (Controller.dynamics); None: the name the
    #: scenario uses for the plant.
    kind: str | None = None

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        given = [a for b in getattr(cls, "__orig_bases__", ()) for a in get_args(b)
                 if isinstance(a, type) and issubclass(a, BaseModel)]
        if given and "Params" not in cls.__dict__:
            cls.Params = given[0]  # Dynamics[PlantParams]: its Params is PlantParams

    def __init__(self, params: P, integrator: str = "euler") -> None:
        self.params: P = params
        self.integrator = integrator

    @classmethod
    def integrated(cls) -> bool:
        """Whether Tether integrates the plant (it defines ``derivative``), so that the
        scenario's ``integrator`` applies; a plant that defines ``advance`` steps itself."""
        return cls.derivative is not Dynamics.derivative

    @classmethod
    def resolve_paths(cls, params: dict[str, Any], folder: str) -> dict[str, Any]:
        """The scenario's params (unvalidated) with any file path made absolute against
        ``folder``, the scenario file's folder (an FMU's ``path``); default: as they are."""
        return params

    def own(self) -> tuple[str, ...]:
        """The state's names beyond x, y, theta: what the controller reads in reading.own."""
        return tuple(self.state[3:])

    def bounds(self) -> Bounds:
        """(lo, hi) of each control; the world saturates every command to them."""
        return UNBOUNDED

    def check(self, agents: int) -> list[str]:
        """What is wrong with the plant's resources (an FMU's file, its variables), for
        ``agents`` agents, as sentences; [] when it can run. Called by ``tether validate``
        and before every run, never in agent processes."""
        return []

    def derivative(self, state: FloatArray, control: FloatArray) -> FloatArray:
        """f(x, u): the rate of change of every row of ``state`` (n, S) under ``control``
        (n, 2), as an (n, S) array."""
        raise NotImplementedError(f"{type(self).__name__} defines neither derivative(state, "
                                  "control) nor advance(state, control, dt)")

    def advance(self, state: FloatArray, control: FloatArray, dt: float) -> FloatArray:
        """The state one step of ``dt`` later (n, S), the control held over the step;
        default: the integrator's step of :meth:`derivative`, theta wrapped."""
        return self.normalize(STEPS[self.integrator](self.derivative, state, control, dt))

    def normalize(self, state: FloatArray) -> FloatArray:
        """The state after a step, theta wrapped to (-pi, pi] for a plant with heading."""
        if self.heading:
            state[:, 2] = wrap_angles(state[:, 2])
        return state

    def start(self, state: FloatArray, agents: Sequence[str]) -> None:
        """Called once in the world before tick 0 with the agents' start states (n, S) and
        ids: open what the plant needs (an FMU's instances)."""

    def close(self) -> None:
        """Called once when the run ends, however it ends: release what :meth:`start` got."""


def _limit(value: float | None) -> tuple[float, float]:
    return (-math.inf, math.inf) if value is None else (-value, value)


class SingleIntegrator(Dynamics["SingleIntegrator.Params"]):
    """x' = u: the paper's formation agents. Control [ux, uy] (m/s)."""

    class Params(Params):
        max_speed: float | None = Field(None, gt=0, description="|ux| and |uy| at most (m/s).")

    control = ("ux", "uy")

    def bounds(self) -> Bounds:
        limit = _limit(self.params.max_speed)
        return (limit, limit)

    def derivative(self, state: FloatArray, control: FloatArray) -> FloatArray:
        out = np.zeros_like(state)
        out[:, 0] = control[:, 0]
        out[:, 1] = control[:, 1]
        return out


class Unicycle(Dynamics["Unicycle.Params"]):
    """x' = v cos theta, y' = v sin theta, theta' = w: the paper's rendezvous robots.
    Control [v, w] (m/s, rad/s), optionally limited."""

    class Params(Params):
        max_speed: float | None = Field(None, gt=0, description="|v| at most (m/s).")
        max_turn_rate: float | None = Field(None, gt=0, description="|w| at most (rad/s).")

    control = ("v", "w")
    heading = True

    def bounds(self) -> Bounds:
        return (_limit(self.params.max_speed), _limit(self.params.max_turn_rate))

    def derivative(self, state: FloatArray, control: FloatArray) -> FloatArray:
        out = np.zeros_like(state)
        theta, v = state[:, 2], control[:, 0]
        out[:, 0] = v * np.cos(theta)
        out[:, 1] = v * np.sin(theta)
        out[:, 2] = control[:, 1]
        return out


class DoubleIntegrator(Dynamics["DoubleIntegrator.Params"]):
    """p'' = a: state x, y, vx, vy (theta 0), control [ax, ay] (m/s^2), optionally
    limited. Euler: x' = x + dt vx, vx' = vx + dt ax."""

    class Params(Params):
        max_accel: float | None = Field(None, gt=0, description="|ax| and |ay| at most "
                                        "(m/s^2).")

    state = ("x", "y", "theta", "vx", "vy")
    control = ("ax", "ay")

    def bounds(self) -> Bounds:
        limit = _limit(self.params.max_accel)
        return (limit, limit)

    def derivative(self, state: FloatArray, control: FloatArray) -> FloatArray:
        out = np.zeros_like(state)
        out[:, 0] = state[:, 3]
        out[:, 1] = state[:, 4]
        out[:, 3] = control[:, 0]
        out[:, 4] = control[:, 1]
        return out


# Always there, installed or not (the entry points of pyproject.toml name them too).
BUILT_IN: dict[str, type[Dynamics[Any]]] = {
    "single_integrator": SingleIntegrator,
    "unicycle": Unicycle,
    "double_integrator": DoubleIntegrator,
}
