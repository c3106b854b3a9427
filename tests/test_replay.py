"""`tether replay DIR --agent ID`: the readings an agent got, rebuilt from the recorded
states with the world's sensor model, noise and faults, reproduce its recorded commands
bit for bit (both paper scenarios, in process and distributed, with noise and faults,
with a controller that keeps memory); another law is reported at its first divergence;
bad input exits 2 with a sentence naming the flag or the file."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import tether
from runkit import ROOT, run_document
from runkit import tether as run_tether
from scenkit import paper
from tether_agent.laws import Formation
from tether_cli.main import main as cli

TESTS = str(ROOT / "tests")
DRIFT_FROM = 12


class Drift(tether.Controller):
    """The paper's formation law, with 1e-6 added to u_x from tick DRIFT_FROM: the law a
    user changed, for the replay to find where it diverges."""

    dynamics = ("single_integrator",)

    def __init__(self, agent: tether.AgentInfo, params: tether.Params) -> None:
        super().__init__(agent, params)
        self.law = Formation(agent, Formation.Params())

    def step(self, reading: tether.Reading) -> tether.Command:
        c = self.law.step(reading)
        if reading.tick >= DRIFT_FROM:
            return tether.Command(control=(c.control[0] + 1e-6, c.control[1]), phi=c.phi)
        return c


@pytest.fixture(autouse=True)
def _tests_importable(monkeypatch: pytest.MonkeyPatch) -> None:
    """`module:Class` controllers of tests/ (this module, controllerkit) import in the
    processes the tests start, and in this one."""
    monkeypatch.setenv("PYTHONPATH", TESTS)
    monkeypatch.syspath_prepend(TESTS)


def replay(*args: str, capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """`tether replay ARGS` in this process: (exit code, stdout, stderr)."""
    code = cli(["replay", *args])
    out, err = capsys.readouterr()
    return code, out, err


def events(run_dir: Path) -> list[dict[str, Any]]:
    return [json.loads(x) for x in (run_dir / "events.jsonl").read_text().splitlines()]


# -- runs, made once per module ------------------------------------------------------------


def _made(factory: pytest.TempPathFactory, name: str, doc: dict[str, Any],
          *flags: str) -> Path:
    return run_document(doc, factory.mktemp(name), *flags)


@pytest.fixture(scope="module")
def uf_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _made(tmp_path_factory, "uf", paper("uf_formation", 3.0), "--inprocess")


@pytest.fixture(scope="module")
def rv_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _made(tmp_path_factory, "rv", paper("unicycle_rendezvous", 5.0), "--inprocess")


# -- replay reproduces the recorded commands -----------------------------------------------


def test_every_agent_of_a_uf_formation_run_is_reproduced(uf_run: Path) -> None:
    result = run_tether("replay", str(uf_run), "--agent", "all")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "20 of 20 agents identical" in result.stdout
    assert result.stdout.count("30 ticks compared, identical; none skipped") == 20


def test_every_agent_of_a_rendezvous_run_is_reproduced_and_memory_is_kept(
        rv_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = replay(str(rv_run), "--agent", "all", capsys=capsys)
    assert code == 0, out
    assert "6 of 6 agents identical" in out
    # A comparison from tick 20 still sees the controller's memory of tick 19: the
    # controller is fed from tick 0.
    code, out, _ = replay(str(rv_run), "--agent", "r0", "--from", "20", "--to", "35",
                          capsys=capsys)
    assert code == 0, out
    assert "ticks 20-35 compared" in out and "r0 (rendezvous): 16 ticks compared, identical" in out


@pytest.mark.e2e
def test_a_distributed_per_host_run_is_reproduced(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    run = run_document(paper("unicycle_rendezvous", 3.0), tmp_path, "--agents-per-process",
                       "3", "--wire", "per-host", "--no-recorder")
    code, out, _ = replay(str(run), "--agent", "all", capsys=capsys)
    assert code == 0, out
    assert "distributed, per-host wire" in out and "6 of 6 agents identical" in out


def test_noise_drops_and_delays_are_rebuilt_from_the_seed(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = paper("uf_formation", 4.0)
    doc["noise"] = {"range_std": 0.01, "bearing_std": 0.01}
    doc["faults"] = [
        {"kind": "drop_messages", "agent": "u3", "channel": "sensor", "probability": 0.3,
         "from": 0.5, "to": 3.0},
        {"kind": "drop_messages", "agent": "u3", "channel": "command", "probability": 0.3,
         "from": 0.5, "to": 3.0},
        {"kind": "delay", "agent": "u5", "ticks": 3, "from": 1.0, "to": 2.5},
        {"kind": "partition", "agents": ["f0"], "from": 2.0, "to": 2.5},
    ]
    run = run_document(doc, tmp_path, "--inprocess")
    code, out, _ = replay(str(run), "--agent", "all", capsys=capsys)
    assert code == 0, out
    assert "20 of 20 agents identical" in out and "warning" not in out
    lost = {}
    for e in events(run):
        if e["kind"] == "command_lost":
            lost.setdefault(e["agent"], []).append(e["cause"])
    assert set(lost) == {"u3", "f0"}
    u3 = re.search(r"u3 \(formation\): (\d+) ticks compared, identical; (\d+) skipped", out)
    assert u3 is not None, out
    assert (int(u3[1]), int(u3[2])) == (40 - len(lost["u3"]), len(lost["u3"]))
    assert lost["u3"].count("no_reading") > 0 and lost["u3"].count("command_lost") > 0
    assert "f0 (formation): 35 ticks compared, identical; 5 skipped (5 no reading)" in out
    # One agent alone: the noise drawn for everyone's readings before it still counts.
    for agent in ("u5", "f8"):
        code, out, _ = replay(str(run), "--agent", agent, capsys=capsys)
        assert code == 0, out


def test_a_controller_with_memory_is_stepped_when_its_command_is_lost(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Its reading arrived, so it computed (and remembered) the tick; only the command
    was lost on the way."""
    doc = paper("unicycle_rendezvous", 4.0)
    doc["faults"] = [
        {"kind": "drop_messages", "agent": "r0", "channel": "command", "probability": 0.4,
         "from": 0.3, "to": 3.5},
        {"kind": "drop_messages", "agent": "r1", "channel": "sensor", "probability": 0.4,
         "from": 0.3, "to": 3.5},
    ]
    run = run_document(doc, tmp_path, "--inprocess")
    code, out, _ = replay(str(run), "--agent", "r0,r1", capsys=capsys)
    assert code == 0, out
    assert re.search(r"r0 \(rendezvous\): \d+ ticks compared, identical; \d+ skipped "
                     r"\(\d+ command lost\)", out), out
    assert re.search(r"r1 \(rendezvous\): \d+ ticks compared, identical; \d+ skipped "
                     r"\(\d+ no reading\)", out), out


def test_a_controller_that_failed_must_fail_again(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    doc = paper("uf_formation", 2.0)
    doc["agents"][3]["controller"] = {"use": "controllerkit:RaiseAt",
                                      "params": {"ticks": [5, 6, 7]}}
    run = run_document(doc, tmp_path, "--inprocess")
    code, out, _ = replay(str(run), "--agent", "u3", capsys=capsys)
    assert code == 0, out
    assert 'u3 (controllerkit:RaiseAt {"ticks": [5, 6, 7]}): 20 ticks compared, identical' in out
    code, out, _ = replay(str(run), "--agent", "u3", "--use", "formation", capsys=capsys)
    assert code == 1, out
    assert "u3 (formation): 20 ticks compared, 3 differ" in out
    assert "first difference at tick 5 " in out
    assert "recorded: no command (controller_error)" in out


# -- another law ------------------------------------------------------------------------


def test_a_changed_controller_is_reported_at_its_first_divergence(uf_run: Path) -> None:
    result = run_tether("replay", str(uf_run), "--agent", "u0,u7", "--use", "test_replay:Drift")
    assert result.returncode == 1, result.stdout + result.stderr
    out = result.stdout
    assert out.count(f"first difference at tick {DRIFT_FROM} (t = 1.2 s)") == 2, out
    assert "u0 (test_replay:Drift): 30 ticks compared, 18 differ" in out
    assert "largest difference: control 1e-06" in out
    assert "0 of 2 agents identical; different: u0, u7" in out
    recorded = np.load(uf_run / "trajectory.npz")["control"][DRIFT_FROM, 0]
    assert f"recorded: control ({float(recorded[0])!r}, {float(recorded[1])!r})" in out
    # Compared only before the change, it is the same law.
    result = run_tether("replay", str(uf_run), "--agent", "u0", "--use", "test_replay:Drift",
                        "--to", str(DRIFT_FROM - 1))
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_other_heading_mode_diverges(rv_run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = replay(str(rv_run), "--agent", "r0", "--use", "rendezvous", "--params",
                          '{"heading_mode": "reverse"}', capsys=capsys)
    assert code == 1, out
    assert 'r0 (rendezvous {"heading_mode": "reverse"})' in out
    assert "first difference at tick 0 (t = 0 s)" in out and "largest difference" in out
    # --params alone replaces the recorded controller's parameters.
    code, again, _ = replay(str(rv_run), "--agent", "r0", "--params",
                            '{"heading_mode": "reverse"}', capsys=capsys)
    assert code == 1 and again.splitlines()[1:] == out.splitlines()[1:]
    code, out, _ = replay(str(rv_run), "--agent", "r0", "--params",
                          '{"heading_mode": "paper"}', capsys=capsys)
    assert code == 0, out


# -- what is not compared -----------------------------------------------------------------


def test_commands_the_miss_policy_filled_are_skipped(uf_run: Path, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """A late command (a distributed run's deadline) is not the agent's own: edit a
    recorded run as a late u2 at tick 7 would have left it (hold); and what the replay
    cannot know is said (a restart, an outside agent)."""
    edited = tmp_path / "edited"
    edited.mkdir()
    (edited / "scenario.json").write_bytes((uf_run / "scenario.json").read_bytes())
    metrics = json.loads((uf_run / "metrics.json").read_text())
    (edited / "metrics.json").write_text(json.dumps({**metrics, "external_agents": ["u2"]}))
    with np.load(uf_run / "trajectory.npz") as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["control"][7, 2] = arrays["control"][6, 2]
    arrays["phi"][7, 2] = np.nan
    np.savez(edited / "trajectory.npz", **arrays)  # type: ignore[arg-type]
    (edited / "metrics.npz").write_bytes((uf_run / "metrics.npz").read_bytes())
    lines = (uf_run / "events.jsonl").read_text().splitlines(keepends=True)
    late = {"kind": "deadline_missed", "tick": 7, "t": 0.7, "agent": "u2",
            "cause": "deadline", "policy": "hold"}
    restart = {"kind": "agent_restarted", "tick": 9, "t": 0.9, "agents": ["u2"],
               "process": "agent-u2", "attempt": 1}
    (edited / "events.jsonl").write_text("".join([lines[0], json.dumps(late) + "\n",
                                                  json.dumps(restart) + "\n", *lines[1:]]))
    code, out, _ = replay(str(edited), "--agent", "u2", capsys=capsys)
    assert code == 0, out
    assert "u2 (formation): 29 ticks compared, identical; 1 skipped (1 deadline missed)" in out
    assert "restarted at tick(s) 9" in out and "an outside agent of this run" in out
    # Without its event, the NaN phi still says the miss policy filled it.
    (edited / "events.jsonl").write_text("".join(lines))
    code, out, _ = replay(str(edited), "--agent", "u2", capsys=capsys)
    assert code == 0 and "1 filled by the miss policy without an event" in out, out


# -- bad input ------------------------------------------------------------------------------


@pytest.mark.parametrize("args,expected", [
    (["--agent", "u99"], "--agent u99: no agent u99 in"),
    (["--agent", "u1", "--from", "30"], "--from 30: the run's commands are ticks 0-29."),
    (["--agent", "u1", "--to", "-1"], "--to -1: the run's commands are ticks 0-29."),
    (["--agent", "u1", "--from", "9", "--to", "3"], "--from 9 --to 3: the range is empty"),
    (["--agent", "u1", "--use", "nosuch"], "--use nosuch: 'nosuch' is not an installed "
                                            "controller"),
    (["--agent", "u1", "--use", "no_such_module:X"], "--use no_such_module:X: cannot import"),
    (["--agent", "u1", "--use", "rendezvous"], "--use rendezvous: rendezvous is for unicycle "
                                                "agents, and u1 is a single_integrator"),
    (["--agent", "u1", "--use", "bad name!"], "--use bad name!: "),
    (["--agent", "u1", "--use", "controllerkit:NotAController"],
     "--use controllerkit:NotAController: controllerkit:NotAController is not a subclass"),
    (["--agent", "u1", "--use", "controllerkit:BadInit"], "--use controllerkit:BadInit: The "
     "controller of agent u1 (controllerkit:BadInit) raised ValueError when it was built"),
    (["--agent", "u1", "--params", "{oops"], "--params: not JSON"),
    (["--agent", "u1", "--params", "[1]"], "--params: expected a JSON object, got list."),
    (["--agent", "u1", "--params", '{"gain": 2}'], "--params: gain: Extra inputs are not "
                                                   "permitted (for formation)"),
])
def test_bad_input_exits_2_naming_the_flag(uf_run: Path, args: list[str], expected: str,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = replay(str(uf_run), *args, capsys=capsys)
    assert code == 2, out + err
    assert expected in err, err
    assert out == ""


def test_bad_params_of_another_law_name_params(rv_run: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = replay(str(rv_run), "--agent", "r2", "--use", "rendezvous", "--params",
                          '{"heading_mode": "sideways"}', capsys=capsys)
    assert code == 2 and err.startswith("tether replay: --params: heading_mode: "), err


def test_a_missing_run_directory_is_a_sentence_not_a_traceback(uf_run: Path,
                                                               tmp_path: Path) -> None:
    result = run_tether("replay", str(tmp_path / "nothing"), "--agent", "u0")
    assert result.returncode == 2
    assert result.stderr == f"tether replay: {tmp_path / 'nothing'}: no such run directory.\n"
    result = run_tether("replay", str(tmp_path), "--agent", "u0")
    assert result.returncode == 2
    assert result.stderr == (f"tether replay: {tmp_path} is not a run directory: no "
                             "scenario.json; no states (neither trajectory.npz and metrics.npz "
                             "nor ticks.log).\n")
    for name in ("trajectory.npz", "metrics.npz"):
        (tmp_path / name).write_bytes((uf_run / name).read_bytes())
    (tmp_path / "scenario.json").write_text("{}")
    result = run_tether("replay", str(tmp_path), "--agent", "u0")
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    assert str(tmp_path / "scenario.json") in result.stderr


def test_help_names_the_command_and_its_flags() -> None:
    top = run_tether("--help")
    assert "replay" in top.stdout
    result = run_tether("replay", "--help")
    assert result.returncode == 0
    for flag in ("--agent", "--use", "--params", "--from", "--to"):
        assert flag in result.stdout


def test_a_run_without_its_arrays_is_replayed_from_its_tick_log(
        rv_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A run still going (or crashed, not finished) has only ticks.log."""
    from tether_world.ticklog import LOG_NAME, TickLog

    (tmp_path / "scenario.json").write_bytes((rv_run / "scenario.json").read_bytes())
    with np.load(rv_run / "trajectory.npz") as npz:
        pose, control, phi = npz["pose"], npz["control"], npz["phi"]
        ids = tuple(str(a) for a in npz["agent_ids"])
    log = TickLog(tmp_path / LOG_NAME, ids, ())
    for k in range(20):  # the first 20 states only
        log.append(k, k * 0.1, pose[k], control[k - 1] if k else None,
                   phi[k - 1] if k else None, {})
    log.close()
    code, out, _ = replay(str(tmp_path), "--agent", "r0", capsys=capsys)
    assert code == 0, out
    assert "r0 (rendezvous): 19 ticks compared, identical" in out


def test_files_of_different_runs_are_bad_input(uf_run: Path, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    scenario = json.loads((uf_run / "scenario.json").read_text())
    start = scenario["agents"][4]["start"]
    scenario["agents"][4]["start"] = [start[0] + 1e-9, *start[1:]]
    (tmp_path / "scenario.json").write_text(json.dumps(scenario))
    for name in ("trajectory.npz", "metrics.npz"):
        (tmp_path / name).write_bytes((uf_run / name).read_bytes())
    code, _, err = replay(str(tmp_path), "--agent", "u1", capsys=capsys)
    assert code == 2 and "not of the same run" in err, err
    (tmp_path / "trajectory.npz").unlink()
    code, _, err = replay(str(tmp_path), "--agent", "u1", capsys=capsys)
    assert code == 2 and "neither trajectory.npz and metrics.npz nor ticks.log" in err, err
