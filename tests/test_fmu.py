"""FMU plants (docs/dynamics.md, "FMU plants"): FMUs built here (tests/fmukit.py) run as
the built-in double integrator does, and every broken one is refused at validation,
naming the scenario's field and the file."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from fmukit import Fmus, fmu_plant
from scenkit import ROOT
from tether_agent.registry import load_checked
from tether_core.errors import ScenarioError, SimulationError
from tether_plants import fmu
from tether_schemas.loading import load_scenario, parse_scenario
from tether_world.simulation import Simulation

STARTS = [([0.5, -1.0], {"vx": 0.3, "vy": -0.2}), ([2.0, 1.0], {}), ([-1.5, 0.25], {"vy": 1.0})]


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> Fmus:
    return Fmus(tmp_path_factory.mktemp("fmus"))


def team(dynamics: Any, dt: float = 0.1) -> dict[str, Any]:
    return {"name": "fmu-team", "time": {"dt": dt, "duration": 3.0},
            "world": {"workspace_radius": 100.0, "sensing_radius": 5.0},
            "task": {"kind": "formation", "controller": {"use": "damped-formation"},
                     "shape": {f"a{k}": [float(k), 0.0] for k in range(len(STARTS))}},
            "agents": [{"id": f"a{k}", "dynamics": dynamics, "start": p, "start_state": v}
                       for k, (p, v) in enumerate(STARTS)]}


def states(doc: dict[str, Any], control: np.ndarray) -> np.ndarray:
    sim = Simulation(parse_scenario(doc))
    try:
        for u in control:
            sim.step(u)
    finally:
        sim.close()
    return sim.trajectory()["state"]


CONTROL = np.random.default_rng(3).normal(size=(30, len(STARTS), 2))


@pytest.mark.parametrize("fmi", ["2.0", "3.0"])
def test_the_fmu_double_integrator_is_the_built_in_one(fmus: Fmus, fmi: str) -> None:
    got = states(team(fmu_plant(fmus("ok", fmi))), CONTROL)
    want = states(team("double_integrator"), CONTROL)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert got.tobytes() == want.tobytes()  # in fact bit for bit


def test_substeps_and_the_order_of_the_inputs(fmus: Fmus) -> None:
    swapped = fmu_plant(fmus(), substeps=4, inputs={"ay": "ay", "ax": "ax"})
    got = states(team(swapped), CONTROL)
    # the reference: four Euler steps of dt / 4 per tick, the command's numbers swapped
    s = parse_scenario(team("double_integrator")).start_states()
    ref = [s.copy()]
    for u in CONTROL[:, :, ::-1]:
        for _ in range(4):
            s = s + 0.025 * np.concatenate(
                [s[:, 3:], np.zeros((len(s), 1)), u], axis=1)
        ref.append(s.copy())
    np.testing.assert_allclose(got, np.array(ref), rtol=0, atol=1e-12)


def test_limits_saturate_the_fmu_inputs(fmus: Fmus) -> None:
    got = states(team(fmu_plant(fmus(), limits={"ax": [-0.5, 0.5]})), CONTROL)
    clipped = CONTROL.copy()
    clipped[:, :, 0] = np.clip(clipped[:, :, 0], -0.5, 0.5)
    assert got.tobytes() == states(team("double_integrator"), clipped).tobytes()


BROKEN = [("missing", "does not exist"), ("not_zip", "not a zip archive"),
          ("no_md", "no valid modelDescription.xml"), ("bad_xml", "no valid modelDescription"),
          ("me_only", "no co-simulation interface"), ("mismatch", "has no input 'ax'"),
          ("no_binary", "no binary for this platform"), ("wrong_id", "no binary for this"),
          ("missing_sym", "cannot be instantiated"), ("bad_guid", "cannot be instantiated")]


@pytest.mark.parametrize(("variant", "says"), BROKEN, ids=[b[0] for b in BROKEN])
def test_a_broken_fmu_is_refused_at_validation_naming_it(fmus: Fmus, tmp_path: Path,
                                                        variant: str, says: str) -> None:
    path = tmp_path / "gone.fmu" if variant == "missing" else fmus(variant)
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump(team(fmu_plant(path))))
    with pytest.raises(ScenarioError) as err:
        load_checked(scenario, resources=True)
    lines = err.value.lines()
    assert any(says in line and str(path) in line and "agents[0].dynamics" in line
               for line in lines), lines
    load_checked(scenario)  # an agent process does not look at the file


def test_tether_validate_exits_2_naming_the_fmu_and_names_the_variables(
        fmus: Fmus, tmp_path: Path) -> None:
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump(team(fmu_plant(fmus("mismatch", "3.0")))))
    done = subprocess.run([sys.executable, "-m", "tether_cli.main", "validate", str(scenario)],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert done.returncode == 2, done.stderr
    assert "inputs.ax: the FMU" in done.stderr and str(fmus("mismatch", "3.0")) in done.stderr
    assert "its inputs: thrust_x, thrust_y" in done.stderr
    assert "outputs.vx" in done.stderr


def test_a_failing_fmu_stops_the_run_naming_the_agent(fmus: Fmus) -> None:
    with pytest.raises(SimulationError, match=r"Tick 5: .*agents a0, a1, a2.*"
                       r"simulated plant failure"):
        states(team(fmu_plant(fmus("fails"))), CONTROL)


def test_a_start_the_fmu_cannot_take_is_refused(fmus: Fmus) -> None:
    plant = fmu_plant(fmus())
    del plant["params"]["starts"]  # the FMU starts at 0, the agents elsewhere
    with pytest.raises(SimulationError, match=r"Agent a0: after initialisation the FMU .* "
                       r"output 'x' .* map the start"):
        states(team(plant), CONTROL)


def test_a_relative_path_is_the_scenario_folder_s(fmus: Fmus, tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    folder = tmp_path / "here"
    (folder / "plants").mkdir(parents=True)
    (folder / "plants" / "di.fmu").write_bytes(fmus().read_bytes())
    (folder / "s.yaml").write_text(yaml.safe_dump(team(fmu_plant(Path("plants/di.fmu")))))
    monkeypatch.chdir(tmp_path)
    scenario = load_scenario(Path("here/s.yaml"))
    assert scenario.dynamics_of(0)[1]["path"] == str(folder / "plants" / "di.fmu")
    assert str(folder / "plants" / "di.fmu") in scenario.to_json()  # the run's scenario.json


def test_without_fmpy_the_extra_is_named(fmus: Fmus, tmp_path: Path,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    def missing() -> Any:
        raise ImportError("No module named 'fmpy'")

    monkeypatch.setattr(fmu, "_fmpy", missing)
    scenario = tmp_path / "s.yaml"
    scenario.write_text(yaml.safe_dump(team(fmu_plant(fmus()))))
    with pytest.raises(ScenarioError, match=r"pip install 'tether-cosim\[fmu\]'"):
        load_checked(scenario, resources=True)


def test_the_fmu_leaves_no_extracted_files(fmus: Fmus) -> None:
    sim = Simulation(parse_scenario(team(fmu_plant(fmus()))))
    model = sim.plants.groups[0].model
    assert isinstance(model, fmu.Fmu) and model._unzipped is not None
    unzipped = model._unzipped
    assert os.path.isdir(unzipped)
    sim.close()
    assert not os.path.exists(unzipped)
