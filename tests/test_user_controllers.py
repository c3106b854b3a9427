"""Users' controllers installed with pip (the example package examples/controllers, which
tests/run.sh installs): they validate, list, and run distributed equal bit for bit to the
in-process run, with one agent per process, agent hosts and the per-host wire, also the
controller that draws from agent.rng, and in a mixed team with the paper's law."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
import yaml
from tether_examples.ji_egerstedt import JiEgerstedt

import tether
from runkit import ROOT, assert_same_trajectory, run_document
from runkit import tether as run_tether
from tether_agent.catalog import describe
from tether_agent.registry import installed
from tether_orchestrator.inprocess import run_inprocess
from tether_schemas.loading import parse_scenario

EXAMPLES = {"ji-egerstedt": "tether_examples.ji_egerstedt:JiEgerstedt",
            "leader-follower": "tether_examples.leader_follower:LeaderFollower",
            "lambda2-formation": "tether_examples.connectivity:Lambda2Formation",
            "flood": "tether_examples.flooding:Flood"}
SCENARIOS = ("ji_egerstedt", "ji_egerstedt_plain", "leader_follower", "mixed_team",
             "lambda2_grid", "flood_chain")


@pytest.fixture(autouse=True, scope="module")
def _examples_installed() -> None:
    names = installed()
    missing = [n for n in EXAMPLES if names.get(n) != EXAMPLES[n]]
    assert not missing, (f"{missing} not installed: .venv/bin/python -m pip install -e "
                         "examples/controllers (tests/run.sh does)")


def scenario(name: str, duration: float) -> dict[str, Any]:
    """scenarios/NAME.yaml as a document, ``duration`` seconds long."""
    doc: dict[str, Any] = yaml.safe_load((ROOT / "scenarios" / f"{name}.yaml").read_text())
    doc["time"]["duration"] = duration
    return doc


def trajectory(doc: dict[str, Any]) -> dict[str, np.ndarray]:
    sim, outcome = run_inprocess(parse_scenario(doc))
    assert outcome.status == "completed", outcome
    return dict(sim.trajectory())


# -- without a bus ------------------------------------------------------------------------


def test_the_example_scenarios_validate_and_the_controllers_are_listed() -> None:
    result = run_tether("validate", *(f"scenarios/{n}.yaml" for n in SCENARIOS))
    assert result.returncode == 0, result.stderr
    for name, target in EXAMPLES.items():
        entry = describe(name, target)
        assert "error" not in entry, entry
        props = entry["params"]["properties"]
        assert props and all(p.get("description") for p in props.values()), (name, props)
    listed = run_tether("controllers", "--json")
    assert listed.returncode == 0, listed.stderr
    assert set(EXAMPLES) <= set(json.loads(listed.stdout))


class JiEgerstedtStepwise(tether.Controller):
    """The example's law with the base class's step_batch (agent by agent through step)."""

    Params: ClassVar[type[tether.Params]] = JiEgerstedt.Params
    dynamics = JiEgerstedt.dynamics

    def __init__(self, agent: tether.AgentInfo, params: Any) -> None:
        super().__init__(agent, params)
        self.law = JiEgerstedt(agent, params)

    def step(self, reading: tether.Reading) -> tether.Command:
        return self.law.step(reading)


def _with_mixed_params(doc: dict[str, Any], use: str) -> dict[str, Any]:
    """``doc`` with every agent naming ``use``, some with params of their own."""
    own = [{"gain": 0.7, "margin": 0.3}, {"tension": False}, {"max_speed": None},
           {"hysteresis": 0.0, "gain": 1.3}]
    base = doc["task"]["controller"]["params"]
    doc["task"]["controller"]["use"] = use
    for k, agent in enumerate(doc["agents"]):
        params = {**base, **own[k % len(own)]} if k % 3 == 0 else base
        agent["controller"] = {"use": use, "params": params}
    return doc


def test_ji_egerstedt_step_batch_equals_step_bit_for_bit(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The in-process run answers a whole batch with the vectorised step_batch; agent by
    agent through step it is the same, bit for bit, with params mixed within the batch."""
    answered: list[int] = []
    vectorised = JiEgerstedt.step_batch

    def counted(cls: Any, controllers: Any, batch: tether.Batch) -> Any:
        out = vectorised(controllers, batch)  # an exception would fall back to step
        answered.append(len(batch))
        return out

    monkeypatch.setattr(JiEgerstedt, "step_batch", classmethod(counted))
    batched = trajectory(_with_mixed_params(scenario("ji_egerstedt", 6.0), "ji-egerstedt"))
    assert answered == [10] * 60, answered
    monkeypatch.undo()
    stepwise = trajectory(_with_mixed_params(
        scenario("ji_egerstedt", 6.0), f"{__name__}:JiEgerstedtStepwise"))
    for key in ("pose", "control", "phi"):
        assert batched[key].tobytes() == stepwise[key].tobytes(), key
    assert np.abs(batched["control"]).max() > 0.1  # it moved


def test_leader_follower_draws_from_agent_rng_and_is_deterministic() -> None:
    doc = scenario("leader_follower", 5.0)
    first, again = trajectory(doc), trajectory(doc)
    assert first["pose"].tobytes() == again["pose"].tobytes()
    doc["task"]["controller"]["params"]["noise"] = 0.0
    quiet = trajectory(doc)
    assert first["control"].tobytes() != quiet["control"].tobytes()  # the noise is there


@pytest.mark.slow
def test_the_lambda2_estimates_converge_and_the_law_is_the_papers() -> None:
    """Each agent's phi is its own lambda_2 estimate, from neighbour messages alone; its
    motion is the paper's formation law's, bit for bit."""
    doc = scenario("lambda2_grid", 40.0)
    sim, _ = run_inprocess(parse_scenario(doc))
    estimate = sim.trajectory()["phi"]
    truth = sim.series.arrays()["fiedler"][:-1]
    last = slice(3 * len(truth) // 4, len(truth))  # from 30 s on
    error = np.abs(estimate[last] - truth[last, None]) / truth[last, None]
    assert error.max() < 0.02 and error[-1].max() < 0.01, (error.max(), error[-1].max())
    paper = dict(doc, task={**doc["task"], "controller": {"use": "formation"}})
    assert trajectory(paper)["pose"].tobytes() == sim.trajectory()["pose"].tobytes()
    lossless = dict(doc, faults=[{"kind": "drop_messages", "channel": "neighbour",
                                  "probability": 1.0, "from": 0.0, "to": 40.0}])
    deaf = run_inprocess(parse_scenario(lossless))[0].trajectory()["phi"]
    assert np.abs(deaf[last] - truth[last, None]).min() > 0.1  # no messages, no estimate


def hops(xy: np.ndarray, radius: float, source: int) -> list[int]:
    """BFS hop distances from ``source`` in the proximity graph (d <= radius)."""
    d = np.sqrt(((xy[:, None, :] - xy[None, :, :]) ** 2).sum(-1))
    far = [-1] * len(xy)
    far[source], frontier = 0, [source]
    while frontier:
        reached = sorted({j for i in frontier for j in np.flatnonzero(d[i] <= radius).tolist()
                          if far[j] < 0})
        for j in reached:
            far[j] = far[frontier[0]] + 1
        frontier = reached
    return far


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_flooding_reaches_each_agent_at_its_hop_count(seed: int) -> None:
    from tether_orchestrator.sweep import seeded_variant

    doc = scenario("flood_chain", 2.0)
    doc["placement"] = {"kind": "random", "center": [0.0, 0.0], "radius": 4.0}
    s = parse_scenario(seeded_variant(doc, seed))
    sim, _ = run_inprocess(s)
    known = sim.trajectory()["phi"][-1].astype(int).tolist()
    assert known == hops(s.starts_array()[:, :2], s.world.sensing_radius, 0)
    assert max(known) > 1


# -- distributed, against the in-process run ---------------------------------------------

RUNS = [
    ("ji_egerstedt", 6.0, ()),
    ("ji_egerstedt", 6.0, ("--agents-per-process", "3")),
    ("ji_egerstedt", 6.0, ("--agents-per-process", "3", "--wire", "per-host")),
    ("leader_follower", 10.0, ()),
    ("leader_follower", 10.0, ("--agents-per-process", "3", "--wire", "per-host")),
    ("mixed_team", 8.0, ("--agents-per-process", "3")),
    ("mixed_team", 8.0, ("--agents-per-process", "3", "--wire", "per-host", "--no-recorder")),
    ("lambda2_grid", 2.0, ("--agents-per-process", "7", "--no-recorder")),
    ("lambda2_grid", 2.0, ("--agents-per-process", "7", "--wire", "per-host", "--no-recorder")),
    ("flood_chain", 1.5, ("--no-recorder",)),
]


@pytest.mark.e2e
@pytest.mark.usefixtures("no_orphans")
@pytest.mark.parametrize(("name", "duration", "flags"), RUNS,
                         ids=[f"{n}-{'-'.join(f).lstrip('-') or 'per-agent'}"
                              for n, _, f in RUNS])
def test_distributed_equals_inprocess(tmp_path: Path, name: str, duration: float,
                                      flags: tuple[str, ...]) -> None:
    doc = scenario(name, duration)
    out = run_document(doc, tmp_path, *flags)
    assert_same_trajectory(out, doc)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["controller_errors"] == 0 and metrics["commands_dropped"] == 0, metrics
    assert metrics["connected_throughout"], metrics
