"""The one run-directory reader (tether_world.runread): a finished run read back as the
world wrote it, a crashed one from its tick log, and every bad directory a
RunDirectoryError (exit 2) naming the directory and what is wrong."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from test_ticklog import crashed_run, scenario
from tether_core.errors import InputError, RunDirectoryError
from tether_orchestrator.inprocess import run_inprocess
from tether_world.rundir import RunDirectory
from tether_world.runread import read_events, read_run
from tether_world.ticklog import LOG_NAME

TICKS = 20  # of test_ticklog's scenario (dt 0.1 s), 2 s


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("finished")
    run_inprocess(scenario(TICKS * 0.1), RunDirectory.create(path))
    return path


@pytest.fixture
def copy(finished: Path, tmp_path: Path) -> Path:
    """A copy of the finished run, to break."""
    return Path(shutil.copytree(finished, tmp_path / "run"))


def test_a_finished_run_is_read_as_the_world_wrote_it(finished: Path) -> None:
    run = read_run(finished)
    assert run.finished and run.states == TICKS + 1
    assert run.agent_ids == ("r0", "r1", "r2", "r3") == run.scenario.agent_ids
    with np.load(finished / "trajectory.npz") as traj, np.load(finished / "metrics.npz") as m:
        for key in ("t", "pose", "control", "phi"):
            assert getattr(run, key).tobytes() == traj[key].tobytes(), key
        assert set(run.series) == set(m.files) - {"t"}
        assert all(run.series[k].tobytes() == m[k].tobytes() for k in run.series)
    kinds = [e["kind"] for e in run.events()]
    assert kinds[0] == "run_start" and kinds[-1] == "run_stop"
    assert run.metrics["status"] == "completed"
    assert run.run_id is None and run.name == f"log-{finished.name}"  # in-process: no run id


def test_the_arrays_are_read_at_their_first_use_and_once(copy: Path) -> None:
    used, unused = read_run(copy), read_run(copy)  # checked from the headers only
    pose = used.pose
    (copy / "trajectory.npz").unlink()
    assert used.pose is pose and len(used.phi) == TICKS  # kept
    with pytest.raises(RunDirectoryError, match=r"trajectory\.npz cannot be read"):
        _ = unused.pose


def test_the_run_id_comes_from_metrics_json(copy: Path) -> None:
    metrics = json.loads((copy / "metrics.json").read_text())
    (copy / "metrics.json").write_text(json.dumps(metrics | {"run_id": "log-0123abcd"}))
    assert read_run(copy).name == "log-0123abcd"
    (copy / "metrics.json").write_text("{torn")
    assert read_run(copy).run_id is None and read_run(copy).metrics == {}


def test_a_torn_last_event_is_left_out(copy: Path) -> None:
    whole = list(read_events(copy))
    with (copy / "events.jsonl").open("a") as f:
        f.write('{"tick": 3, "kind": "edge_b')
    assert list(read_events(copy)) == whole
    (copy / "events.jsonl").unlink()
    assert list(read_events(copy)) == []


def test_a_crashed_run_is_read_from_its_tick_log_only_when_asked(tmp_path: Path) -> None:
    crashed_run(tmp_path, 7)  # scenario.json and ticks.log only
    run = read_run(tmp_path, tick_log=True)
    assert not run.finished and run.states == 8
    assert run.pose.shape == (8, 4, 3) and run.control.shape == (7, 4, 2)
    assert run.phi.shape == (7, 4) and run.t[-1] == pytest.approx(0.7)
    with pytest.raises(RunDirectoryError) as info:
        read_run(tmp_path)
    assert str(info.value) == (
        f"{tmp_path} is not a finished run directory: no trajectory.npz, metrics.npz; its "
        f"ticks.log holds a run still going or crashed (`tether finish {tmp_path}` finishes "
        "a crashed one).")


def _remove(name: str) -> Callable[[Path], None]:
    return lambda path: (path / name).unlink()


def _edit_npz(name: str, **arrays: np.ndarray) -> Callable[[Path], None]:
    def edit(path: Path) -> None:
        with np.load(path / name) as npz:
            kept = {k: npz[k] for k in npz.files}
        np.savez(path / name, **(kept | arrays))  # type: ignore[arg-type]
    return edit


def _without(name: str, key: str) -> Callable[[Path], None]:
    def edit(path: Path) -> None:
        with np.load(path / name) as npz:
            kept = {k: npz[k] for k in npz.files if k != key}
        np.savez(path / name, **kept)  # type: ignore[arg-type]
    return edit


def _other_agents(path: Path) -> None:
    doc = json.loads((path / "scenario.json").read_text())
    doc["agents"][1]["id"] = "x1"
    (path / "scenario.json").write_text(json.dumps(doc))


@pytest.mark.parametrize(("breaks", "says"), [
    (_remove("scenario.json"), "{run} is not a finished run directory: no scenario.json."),
    (_remove("trajectory.npz"), "{run} is not a finished run directory: no trajectory.npz."),
    (_remove("metrics.npz"), "{run} is not a finished run directory: no metrics.npz."),
    (_other_agents, "{run}: trajectory.npz and scenario.json name other agents: the two files "
                    "are not of the same run."),
    (_edit_npz("trajectory.npz", pose=np.zeros((TICKS + 1, 3, 3))),
     "{run}: trajectory.npz's arrays do not have the shapes of a run of 4 agents"),
    (_edit_npz("trajectory.npz", phi=np.zeros((TICKS + 1, 4))),
     "{run}: trajectory.npz's arrays do not have the shapes of a run of 4 agents"),
    (_without("trajectory.npz", "control"), "{run}: trajectory.npz has no control array(s)."),
    (_edit_npz("metrics.npz", error=np.zeros(3)),
     "{run}: metrics.npz does not hold one value per state (21) in error."),
    (lambda path: (path / "trajectory.npz").write_bytes(b"not a zip"),
     "{run}/trajectory.npz cannot be read: File is not a zip file."),
    (lambda path: (path / "scenario.json").write_text("{}"), "{run}/scenario.json: "),
])
def test_each_bad_directory_names_its_cause(copy: Path, breaks: Callable[[Path], None],
                                            says: str) -> None:
    read_run(copy)  # whole, it is read
    breaks(copy)
    with pytest.raises(RunDirectoryError) as info:
        read_run(copy)
    assert str(info.value).startswith(says.format(run=copy)), str(info.value)
    assert isinstance(info.value, InputError)  # exit 2


def test_what_is_no_run_directory_at_all(tmp_path: Path) -> None:
    with pytest.raises(RunDirectoryError, match=r"nowhere: no such run directory\.$"):
        read_run(tmp_path / "nowhere")
    (tmp_path / "file").write_text("")
    with pytest.raises(RunDirectoryError, match=r"file is not a directory, so not a run "):
        read_run(tmp_path / "file")
    with pytest.raises(RunDirectoryError) as info:
        read_run(tmp_path, tick_log=True)
    assert str(info.value) == (f"{tmp_path} is not a run directory: no scenario.json; no "
                               "states (neither trajectory.npz and metrics.npz nor ticks.log).")


def test_a_torn_tick_log_header_is_named(tmp_path: Path) -> None:
    crashed_run(tmp_path, 2)
    (tmp_path / LOG_NAME).write_bytes(b"TETHER-TICKLOG 1\n{tor")
    with pytest.raises(RunDirectoryError, match=r"ticks\.log cannot be read: .* no valid tick "):
        read_run(tmp_path, tick_log=True)
