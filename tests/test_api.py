"""The public API as a user's unit test meets it (no bus): value equality of readings,
batches and commands, the typed generic Controller, strict params, the tasks a law needs,
and the rule for a step_batch that fails (no controller's memory is updated twice)."""

from __future__ import annotations

from typing import Any, ClassVar, Self

import numpy as np
import pytest
from pydantic import ValidationError

import tether
from scenkit import paper
from tether_agent.registry import Choice, choices, validate_params
from tether_agent.team import CONTROLLER_ERROR, INVALID_COMMAND, Team
from tether_core.errors import ScenarioInvalid
from tether_core.reading import SensorReading, from_readings
from tether_schemas.loading import parse_scenario


def reading(tick: int = 3, rel: tuple[tuple[float, float], ...] = ((1.0, 0.5),)) -> tether.Reading:
    return tether.Reading(tick=tick, t=0.1 * tick, neighbor_ids=tuple(f"n{k}" for k in
                                                                      range(len(rel))),
                          neighbor_rel=np.array(rel, dtype=float).reshape(-1, 2),
                          neighbor_heading=np.zeros(len(rel)), obstacle_rel=np.zeros((0, 2)),
                          boundary=np.array([5.0, 0.0]), heading=0.25,
                          position=np.array([1.0, 2.0]))


# -- values ---------------------------------------------------------------------------


def test_readings_compare_and_hash_by_value() -> None:
    a, b = reading(), reading()
    assert a == b and hash(a) == hash(b)
    assert a != reading(tick=4)
    assert a != reading(rel=((1.0, 0.25),))
    assert a != reading(rel=())
    assert len({a, b, reading(tick=4)}) == 2
    with pytest.raises(AttributeError):
        a.tick = 5  # type: ignore[misc]  # frozen


def test_commands_compare_as_numbers_whatever_holds_them() -> None:
    assert tether.Command(control=(0.0, 0.0)) == tether.Command(control=(0.0, 0.0))
    assert tether.Command(control=np.array([0.5, -0.0])) == tether.Command(control=(0.5, 0.0))
    assert tether.Command(control=(0.5, 0.0), phi=1.0) != tether.Command(control=(0.5, 0.0))
    assert tether.Command(control=(1.0, 0.0)) != tether.Command(control=(0.0, 1.0))
    assert (hash(tether.Command(control=[0.5, 2.0]))
            == hash(tether.Command(control=np.array([0.5, 2.0]))))
    nan = tether.Command(control=(float("nan"), 0.0))
    assert nan == tether.Command(control=(float("nan"), 0.0))  # the same value, NaN alike


def test_batches_compare_by_their_rows() -> None:
    ids = ("a0", "a1", "a2")
    rows = [SensorReading(tick=1, t=0.1, neighbor_ids=("a1",), neighbor_rel=[[1.0, 0.0]],
                          neighbor_heading=[0.0], obstacle_rel=[], boundary=[2.0, 0.0],
                          heading=0.0),
            SensorReading(tick=1, t=0.1, neighbor_ids=("a0",), neighbor_rel=[[-1.0, 0.0]],
                          neighbor_heading=[0.0], obstacle_rel=[], boundary=[1.0, 0.0],
                          heading=0.0)]
    index = {a: k for k, a in enumerate(ids)}
    one = tether.Batch(from_readings(rows, [0, 1], index), ids)
    two = tether.Batch(from_readings(rows, [0, 1], index), ids)
    assert one == two and hash(one) == hash(two)
    assert one != one.take([0])
    assert one.neighbor.tolist() == [1, 0] and one.starts.tolist() == [0, 1, 2]
    assert one.tick == 1 and len(one) == 2 and not one.neighbor_rel.flags.writeable


# -- the class ----------------------------------------------------------------------------


class LawParams(tether.Params):
    gain: float = 1.0


class ByBase(tether.Controller[LawParams]):
    pass


class Nested(tether.Controller["Nested.Params"]):
    class Params(tether.Params):
        gain: float = 2.0


def test_a_controller_generic_in_its_params_has_them_as_its_params() -> None:
    assert ByBase.Params is LawParams
    assert Nested.Params().gain == 2.0
    with pytest.raises(TypeError, match="declared a Controller"):
        class Wrong(tether.Controller[LawParams]):
            class Params(tether.Params):
                other: int = 0


def test_the_package_says_its_version_and_exports_its_errors() -> None:
    assert tether.__version__ and tether.__version__[0].isdigit()
    assert issubclass(tether.ScenarioError, tether.InputError)
    assert issubclass(tether.ControllerError, tether.SimulationError)
    assert issubclass(tether.InputError, tether.TetherError)
    assert set(tether.__all__) <= set(dir(tether))


@pytest.mark.parametrize(("given", "field"), [
    ({"gain": "yes"}, "gain"), ({"gain": "0.1"}, "gain"), ({"gain": True}, "gain"),
    ({"tension": "no"}, "tension"), ({"count": 1.5}, "count")])
def test_params_are_strict_as_the_scenario_is(given: dict[str, Any], field: str) -> None:
    class Strict(tether.Controller["Strict.Params"]):
        class Params(tether.Params):
            gain: float = 1.0
            tension: bool = True
            count: int = 1
            goal: tuple[float, float] = (0.0, 0.0)

    import json

    with pytest.raises(ValidationError) as info:
        validate_params(Strict, json.dumps(given))
    assert info.value.errors()[0]["loc"] == (field,)
    ok = validate_params(Strict, json.dumps({"gain": 2, "goal": [1, 2], "count": 3}))
    assert ok == Strict.Params(gain=2.0, goal=(1.0, 2.0), count=3)


def test_a_law_for_another_task_is_refused_naming_what_it_needs() -> None:
    doc = paper("uf_formation", 1.0)
    doc["task"] = {"kind": "free", "controller": {"use": "formation"}}
    with pytest.raises(ScenarioInvalid) as info:
        choices(parse_scenario(doc))
    assert info.value.lines() == [
        "task.controller.use: formation needs a formation task, and this one is free"]


def test_tasks_is_declared_on_the_base() -> None:
    assert tether.Controller.tasks is None
    assert "tasks" in tether.Controller.__dict__


# -- a failing step_batch -----------------------------------------------------------------


class Counting(tether.Controller[tether.Params]):
    """Counts its steps in memory; its batch counts too, then fails as told."""

    fail: ClassVar[str] = ""

    def __init__(self, agent: tether.AgentInfo, params: tether.Params) -> None:
        super().__init__(agent, params)
        self.memory = 0
        self.steps = 0

    def step(self, reading: tether.Reading) -> tether.Command:
        self.steps += 1
        self.memory += 1
        return tether.Command(control=(0.0, 0.0))

    @classmethod
    def step_batch(cls, controllers: Any, batch: tether.Batch) -> Any:
        members: list[Self] = list(controllers)
        for c in members:
            c.memory += 1  # what the batch did to memory, before it failed
        if cls.fail == "raise":
            raise RuntimeError("the batch broke")
        if cls.fail == "short":
            return [tether.Command(control=(0.0, 0.0))]
        return [tether.Command(control=(0.0, 0.0)) for _ in members]


@pytest.fixture
def team() -> Team:
    doc = paper("uf_formation", 1.0, agents=3)
    doc["task"] = {"kind": "free", "controller": {"use": "formation"}}
    scenario = parse_scenario(doc)
    chosen = [Choice("counting", Counting, tether.Params(), "task.controller")] * 3
    return Team(scenario, [0, 1, 2], chosen)


@pytest.mark.parametrize(("fail", "reason"), [
    ("", None), ("raise", CONTROLLER_ERROR), ("short", INVALID_COMMAND)])
def test_a_failing_step_batch_never_updates_memory_twice(
        team: Team, monkeypatch: pytest.MonkeyPatch, fail: str, reason: str | None) -> None:
    monkeypatch.setattr(Counting, "fail", fail)
    readings = [SensorReading(tick=0, t=0.0, neighbor_ids=(), neighbor_rel=[],
                              neighbor_heading=[], obstacle_rel=[], boundary=[1.0, 0.0],
                              heading=0.0) for _ in range(3)]
    replies = team.answer(from_readings(readings, [0, 1, 2], {"u0": 0, "u1": 1, "u2": 2}))
    controllers = [team.controllers[k] for k in range(3)]
    assert all(isinstance(c, Counting) and c.memory == 1 and c.steps == 0
               for c in controllers)
    if reason is None:
        assert not replies.failed
    else:
        assert set(replies.failed) == {0, 1, 2}
        assert {why for why, _ in replies.failed.values()} == {reason}
