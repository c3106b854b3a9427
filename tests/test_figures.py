"""`tether plot` and `tether field`: the figures are written, and bad input is exit 2."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
import yaml

from rrdkit import static_entities
from tether_cli.main import main as tether
from tether_figures.field import compute_field
from tether_figures.plot import FIGURES
from tether_orchestrator.inprocess import run_inprocess
from tether_schemas.loading import parse_scenario
from tether_schemas.scenario import Scenario
from tether_world.rundir import RunDirectory

ROOT = Path(__file__).resolve().parent.parent


def scenario_file(tmp: Path, name: str, duration: float) -> Path:
    doc = yaml.safe_load((ROOT / "scenarios" / f"{name}.yaml").read_text())
    doc["time"]["duration"] = duration
    path = tmp / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def load(path: Path) -> Scenario:
    return parse_scenario(yaml.safe_load(path.read_text()))


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Finished in-process runs of both paper scenarios, shortened."""
    tmp = tmp_path_factory.mktemp("runs")
    out = {}
    for name, duration in (("uf_formation", 6.0), ("unicycle_rendezvous", 6.0)):
        path = tmp / name
        run_inprocess(load(scenario_file(tmp, name, duration)), RunDirectory.create(path))
        out[name] = path
    return out


def assert_png(path: Path, min_bytes: int = 15_000) -> None:
    assert path.exists(), path
    assert path.stat().st_size > min_bytes, f"{path} is only {path.stat().st_size} bytes"
    pixels = np.asarray(mpimg.imread(path))[..., :3]
    assert pixels.std() > 0.05, f"{path} is nearly blank"


@pytest.mark.parametrize("name", ["uf_formation", "unicycle_rendezvous"])
def test_plot_writes_the_paper_s_figures(runs: dict[str, Path], name: str,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    assert tether(["plot", str(runs[name]), "--dpi", "80"]) == 0
    printed = capsys.readouterr().out.split()
    assert [Path(p).name for p in printed] == [f"{f}.png" for f in FIGURES]
    for figure in FIGURES:
        assert_png(runs[name] / "figures" / f"{figure}.png", 8_000)


def test_plot_bad_input_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert tether(["plot", str(tmp_path / "missing")]) == 2
    (tmp_path / "empty").mkdir()
    assert tether(["plot", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'missing'}: no such run directory." in err
    assert (f"{tmp_path / 'empty'} is not a finished run directory: no scenario.json, "
            "trajectory.npz, metrics.npz.") in err
    assert "Traceback" not in err


@pytest.mark.parametrize(("name", "agent", "law"), [
    ("uf_formation", "u1", "formation"),
    ("unicycle_rendezvous", "r0", "dipolar"),
    ("unicycle_rendezvous", "r3", "consensus"),
])
def test_field_png_and_rerun_recording(tmp_path: Path, name: str, agent: str, law: str,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    path = scenario_file(tmp_path, name, 6.0)
    out = tmp_path / f"{agent}.png"
    assert tether(["field", str(path), "--agent", agent, "--out", str(out),
                   "--resolution", "60"]) == 0
    assert capsys.readouterr().out.split() == [str(out), str(out.with_suffix(".rrd"))]
    assert_png(out)
    assert {"/world/map/field", "/field/phi", "/world/map/agents"} <= static_entities(
        out.with_suffix(".rrd"))
    field = compute_field(load(path), agent, load(path).starts_array(), resolution=40)
    assert field.law == law
    inside = np.isfinite(field.phi)
    assert inside.any() and np.all((field.phi[inside] >= 0) & (field.phi[inside] <= 1))


def test_field_at_a_tick_of_a_run(runs: dict[str, Path]) -> None:
    run = runs["uf_formation"]
    assert tether(["field", str(run / "scenario.json"), "--agent", "u1", "--run", str(run),
                   "--at", "30", "--resolution", "40"]) == 0
    assert_png(run / "figures" / "field-u1-t30.png")


def test_field_minimum_is_where_the_formation_wants_the_agent() -> None:
    """With every other agent at its place in the shape, phi_i is 0 at the agent's place."""
    doc = yaml.safe_load((ROOT / "scenarios" / "uf_formation.yaml").read_text())
    scenario = parse_scenario(doc)
    shape = np.array([doc["task"]["shape"][a] for a in scenario.agent_ids]) - [3.0, 2.0]
    pose = np.c_[shape, np.zeros(len(shape))]
    field = compute_field(scenario, "u1", pose, resolution=81)
    k = np.unravel_index(np.nanargmin(field.phi), field.phi.shape)
    found = np.array([field.x[k[1]], field.y[k[0]]])
    step = field.x[1] - field.x[0]
    assert np.linalg.norm(found - shape[scenario.agent_ids.index("u1")]) <= step


@pytest.mark.parametrize(("args", "message"), [
    (["--agent", "nobody"], "not an agent of"),
    (["--agent", "u1", "--at", "5"], "--at needs --run"),
    (["--agent", "u1", "--resolution", "3"], "--resolution"),
])
def test_field_bad_input_is_exit_2(tmp_path: Path, args: list[str], message: str,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    path = scenario_file(tmp_path, "uf_formation", 1.0)
    assert tether(["field", str(path), *args]) == 2
    assert message in capsys.readouterr().err


def test_field_bad_run_or_tick_is_exit_2(runs: dict[str, Path], tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    run = runs["uf_formation"]
    assert tether(["field", str(run / "scenario.json"), "--agent", "u1", "--run", str(run),
                   "--at", "9999"]) == 2
    assert tether(["field", str(run / "scenario.json"), "--agent", "u1", "--run",
                   str(tmp_path)]) == 2
    assert tether(["field", str(tmp_path / "missing.yaml"), "--agent", "u1"]) == 2
    err = capsys.readouterr().err
    assert "the run has ticks 0..60" in err
    assert f"{tmp_path} is not a finished run directory: no scenario.json" in err
    assert "Traceback" not in err
