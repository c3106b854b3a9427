"""Choosing controllers in a scenario: registered names and import paths, params checked
against the controller's Params, its dynamics; every mistake exits 2 naming its path
before anything starts. `tether controllers` and `tether schema --wire`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from runkit import ROOT, tether
from scenkit import paper
from tether_orchestrator.inprocess import run_inprocess
from tether_schemas.loading import parse_scenario


@pytest.fixture(autouse=True)
def _kit_importable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PYTHONPATH", str(ROOT / "tests"))


def short(**task: Any) -> dict[str, Any]:
    doc = paper("uf_formation", 1.0)
    doc["task"].update(task)
    return doc


def refused(doc: dict[str, Any], tmp_path: Path) -> list[str]:
    """`tether validate` and `tether run` both exit 2; run leaves no run directory."""
    path = tmp_path / "s.json"
    path.write_text(json.dumps(doc))
    checked = tether("validate", str(path))
    assert checked.returncode == 2, checked.stdout + checked.stderr
    out = tmp_path / "run"
    ran = tether("run", str(path), "--out", str(out), "-q")
    assert ran.returncode == 2, ran.stderr
    assert not out.exists()
    assert "Traceback" not in checked.stderr + ran.stderr
    return [line.removeprefix(f"{path}: ") for line in checked.stderr.splitlines()]


def test_an_unknown_name_is_refused_naming_the_path_and_the_installed(tmp_path: Path) -> None:
    lines = refused(short(controller={"use": "offset-concensus"}), tmp_path)
    assert lines[0].startswith("task.controller.use: 'offset-concensus' is not an installed")
    assert "formation" in lines[0] and "rendezvous" in lines[0]


@pytest.mark.parametrize(("use", "why"), [
    ("no_such_module:Law", "cannot import 'no_such_module'"),
    ("controllerkit:Missing", "has no 'Missing'"),
    ("controllerkit:NotAController", "not a subclass of tether.Controller"),
])
def test_a_bad_import_path_is_refused(tmp_path: Path, use: str, why: str) -> None:
    doc = short()
    doc["agents"][2]["controller"] = {"use": use}
    lines = refused(doc, tmp_path)
    assert lines[0].startswith("agents[2].controller.use: ") and why in lines[0]


def test_wrong_params_are_refused_naming_the_param(tmp_path: Path) -> None:
    doc = short(controller={"use": "controllerkit:RaiseAt",
                            "params": {"ticks": "soon", "colour": 1}})
    lines = refused(doc, tmp_path)
    assert any(x.startswith("task.controller.params.ticks: ") for x in lines), lines
    assert any(x.startswith("task.controller.params.colour: ") for x in lines), lines


def test_the_paper_law_takes_its_params_the_same_way(tmp_path: Path) -> None:
    doc = paper("unicycle_rendezvous", 1.0)
    doc["task"]["controller"] = {"use": "rendezvous", "params": {"heading_mode": "sideways"}}
    lines = refused(doc, tmp_path)
    assert lines[0].startswith("task.controller.params.heading_mode: ")


def test_a_controller_for_other_dynamics_is_refused(tmp_path: Path) -> None:
    doc = short()
    doc["agents"][0]["controller"] = {"use": "controllerkit:OnlyUnicycles"}
    lines = refused(doc, tmp_path)
    assert lines == ["agents[0].dynamics: controllerkit:OnlyUnicycles is for unicycle agents, "
                     "and u0 is a single_integrator"]


def test_a_free_task_needs_a_controller(tmp_path: Path) -> None:
    doc = short()
    doc["task"] = {"kind": "free"}
    lines = refused(doc, tmp_path)
    assert lines[0].startswith("task.controller: required for kind free")


def test_a_free_task_has_the_generic_metrics_only() -> None:
    doc = short()
    doc["task"] = {"kind": "free", "controller": {"use": "controllerkit:Still"}}
    _, outcome = run_inprocess(parse_scenario(doc))
    m = outcome.metrics
    assert outcome.status == "completed" and m["connected_throughout"] is True
    assert m["fiedler_min"] > 0 and m["min_pair_distance"] > 0
    for absent in ("final_error", "converged", "convergence_time", "tolerance"):
        assert absent not in m


def test_mixed_teams_run_each_agents_own_law() -> None:
    doc = short()
    doc["agents"][5]["controller"] = {"use": "controllerkit:Still"}
    sim, _ = run_inprocess(parse_scenario(doc))
    control = sim.trajectory()["control"]
    assert not control[:, 5].any() and control[:, 4].any()


def test_tether_controllers_lists_the_installed_with_their_params() -> None:
    listed = tether("controllers")
    assert listed.returncode == 0, listed.stderr
    assert "formation  (tether_agent.laws:Formation)" in listed.stdout
    assert "params.heading_mode" in listed.stdout
    as_json = json.loads(tether("controllers", "--json").stdout)
    assert as_json["rendezvous"]["dynamics"] == ["unicycle"]
    assert "heading_mode" in as_json["rendezvous"]["params"]["properties"]


def test_tether_schema_wire_prints_every_message() -> None:
    result = tether("schema", "--wire")
    assert result.returncode == 0
    defs = json.loads(result.stdout)["$defs"]
    for name in ("SensorMsg", "CommandMsg", "NoCommandMsg", "HostSensorMsg", "HostCommandMsg",
                 "StateMsg", "EventMsg", "ControlMsg"):
        assert name in defs
    assert defs["NoCommandMsg"]["properties"]["reason"]["enum"] == ["controller_error",
                                                                    "invalid_command"]


def test_the_readme_controller_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The README's example controller, as printed, in a free task of 20 agents."""
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Your own controller", 1)[1]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    (tmp_path / "readme_law.py").write_text(code)
    monkeypatch.syspath_prepend(str(tmp_path))
    doc = short()
    doc["task"] = {"kind": "free", "controller": {"use": "readme_law:Consensus",
                                                  "params": {"gain": 0.3}}}
    sim, outcome = run_inprocess(parse_scenario(doc))
    assert outcome.status == "completed" and outcome.metrics["controller_errors"] == 0
    assert sim.trajectory()["control"].any()


def test_a_package_beside_the_scenario_is_not_imported_and_the_error_says_what_to_do(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "my_pkg").mkdir()
    (tmp_path / "my_pkg" / "__init__.py").write_text("")
    (tmp_path / "my_pkg" / "laws.py").write_text(
        "import tether\n\nclass Still(tether.Controller):\n"
        "    def step(self, reading):\n        return tether.Command(control=(0.0, 0.0))\n")
    doc = short()
    doc["task"] = {"kind": "free", "controller": {"use": "my_pkg.laws:Still"}}
    monkeypatch.delenv("PYTHONPATH")
    lines = refused(doc, tmp_path)
    assert lines[0].startswith("task.controller.use: cannot import 'my_pkg.laws'")
    assert "pip install -e DIR" in lines[0] and "PYTHONPATH=DIR" in lines[0]
    monkeypatch.setenv("PYTHONPATH", str(tmp_path))  # as the message says
    (tmp_path / "s.json").write_text(json.dumps(doc))
    assert tether("validate", str(tmp_path / "s.json")).returncode == 0
