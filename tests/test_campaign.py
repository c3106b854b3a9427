"""`tether campaign`: the file, the grid, checking every cell, runs on a Dask LocalCluster,
on a scheduler and workers started as separate processes, and resume after kill -9."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from proctools import wait_until
from scenkit import paper
from tether_campaign.campaign import parse_campaign
from tether_campaign.grid import parse_path, set_path
from tether_campaign.report import wilson
from tether_campaign.runner import WALL_KEYS, RunSpec, run_one
from tether_cli.main import main as tether
from tether_core.errors import ScenarioInvalid

GRID = {"task.gain": [0.5, 1.0], "time.dt": [0.05, 0.1]}


def write_campaign(tmp: Path, *, duration: float = 1.0, seeds: int = 3,
                   grid: dict[str, list[Any]] | None = None, name: str = "tiny") -> Path:
    (tmp / "scenario.yaml").write_text(yaml.safe_dump(paper("uf_formation", duration)))
    doc = {"name": name, "scenario": "scenario.yaml", "seeds": {"first": 0, "count": seeds},
           "grid": GRID if grid is None else grid}
    path = tmp / "campaign.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def table(out: Path) -> list[dict[str, Any]]:
    import pyarrow.parquet as pq

    return pq.read_table(out / "results.parquet").to_pylist()


def results(out: Path) -> list[dict[str, Any]]:
    """The table without wall times (the only columns allowed to differ)."""
    return [{k: v for k, v in r.items() if k not in WALL_KEYS} for r in table(out)]


# -- the file and the grid (no Dask) ------------------------------------------------------


def test_paths_reach_keys_list_items_and_new_mappings() -> None:
    assert parse_path("faults[0].probability") == ["faults", 0, "probability"]
    doc: dict[str, Any] = {"task": {"gain": 1.0}, "faults": [{"probability": 0.1}]}
    set_path(doc, "faults[0].probability", 0.3)
    set_path(doc, "task.controller.params.gain", 2.0)
    assert doc["faults"][0]["probability"] == 0.3
    assert doc["task"]["controller"] == {"params": {"gain": 2.0}}
    with pytest.raises(ScenarioInvalid, match=r"faults\[2\]: no item 2"):
        set_path(doc, "faults[2].probability", 0.1)
    with pytest.raises(ValueError):
        parse_path("task..gain")


def test_campaign_file_errors_name_their_paths() -> None:
    with pytest.raises(ScenarioInvalid) as e:
        parse_campaign({"name": "x", "scenario": "s.yaml", "seeds": {"count": 0},
                        "grid": {"task.gain": [], "bad path": [1]}, "extra": 1})
    text = "\n".join(e.value.lines())
    assert "seeds.count" in text and "extra" in text and 'grid' in text


def test_cells_are_the_product_in_file_order() -> None:
    c = parse_campaign({"name": "x", "scenario": "s.yaml", "seeds": {"count": 2},
                        "grid": GRID})
    from tether_campaign.grid import cells

    got = [cell.values for cell in cells(c.grid)]
    assert got == [{"task.gain": g, "time.dt": d} for g in (0.5, 1.0) for d in (0.05, 0.1)]
    assert c.run_count() == 8


def test_a_failing_run_is_a_row_with_its_error() -> None:
    doc = paper("uf_formation", 0.3)
    del doc["placement"]  # a sweep needs placement: this run cannot start
    row = run_one(RunSpec(cell=0, seed=1), doc)
    assert row["status"] == "error" and "placement" in row["error"] and not row["success"]


def test_wilson_interval() -> None:
    low, high = wilson(20, 20)
    assert high == 1.0 and 0.83 < low < 0.84
    low, high = wilson(0, 20)
    assert low == 0.0 and 0.16 < high < 0.17


def test_wilson_is_exactly_0_and_1_at_the_ends() -> None:
    # A formula by hand gave 2.8e-17 for 0 of 6: a negative error bar, and matplotlib
    # refused to draw it after every run of the campaign had run.
    for n in range(1, 101):
        assert wilson(0, n)[0] == 0.0 and wilson(n, n)[1] == 1.0, n
    assert wilson(0, 6)[0] == 0.0 and wilson(6, 6)[1] == 1.0
    assert wilson(0, 0) == (0.0, 1.0)


def test_a_bad_grid_value_exits_2_naming_the_cell_and_nothing_runs(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    file = write_campaign(tmp_path, grid={"task.gain": [1.0, -1.0], "time.dt": [0.1]})
    out = tmp_path / "out"
    assert tether(["campaign", str(file), "--out", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert "cell 1 (task.gain: -1.0, time.dt: 0.1): task.gain:" in err
    assert "cell 0" not in err
    assert not out.exists()


# -- tether sweep: a one-cell campaign ----------------------------------------------------


def test_sweep_is_checked_like_a_campaign_cell_and_exits_2_naming_the_path(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    doc = paper("uf_formation", 0.5)
    doc["task"]["gain"] = -1.0
    file = tmp_path / "bad.yaml"
    file.write_text(yaml.safe_dump(doc))
    assert tether(["sweep", str(file), "--seeds", "2"]) == 2
    captured = capsys.readouterr()
    assert f"{file}: task.gain: " in captured.err and "cell 0" not in captured.err
    assert "seed" not in captured.out  # nothing ran


def test_sweep_rows_are_the_campaign_runners_rows() -> None:
    from tether_campaign.sweep import sweep

    doc = paper("uf_formation", 0.5)
    rows = list(sweep(doc, range(3, 5)))
    assert [r["seed"] for r in rows] == [3, 4]
    for r in rows:
        run = run_one(RunSpec(cell=0, seed=r["seed"]), doc)
        assert r["success"] == run["success"]
        for key in ("fiedler_min", "final_error", "min_pair_distance", "connected_throughout"):
            assert r[key] == run["metrics"][key]  # bit for bit


def test_a_sweep_run_that_raises_is_reported_and_the_sweep_goes_on(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from tether_campaign import runner
    from tether_campaign.sweep import _line, sweep

    real = runner._run_inprocess

    def flaky(spec: RunSpec, doc: dict[str, Any]) -> dict[str, Any]:
        if spec.seed == 1:
            raise RuntimeError("boom")
        return real(spec, doc)

    monkeypatch.setattr(runner, "_run_inprocess", flaky)
    rows = list(sweep(paper("uf_formation", 0.3), range(3)))
    assert [r["seed"] for r in rows] == [0, 1, 2]
    assert "boom" in rows[1]["error"] and not rows[1]["success"]
    assert "ERROR RuntimeError: boom" in _line(rows[1]) and "error" not in rows[2]


@pytest.mark.e2e
@pytest.mark.slow
def test_sweep_on_two_dask_workers_prints_what_one_process_prints(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    file = tmp_path / "s.yaml"
    file.write_text(yaml.safe_dump(paper("unicycle_rendezvous", 5.0)))
    outputs = []
    for workers in ("1", "2"):
        out = tmp_path / f"w{workers}.json"
        assert tether(["sweep", str(file), "--seeds", "4", "--workers", workers,
                       "--json", str(out)]) == 0
        outputs.append((capsys.readouterr().out, out.read_text()))
    assert outputs[0] == outputs[1]
    assert "success: " in outputs[0][0]
    assert "final_heading_errors" in outputs[0][1]  # a list: kept for the sweep's JSON


# -- on Dask ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The campaign run once on a LocalCluster of 2 workers: (campaign file, out)."""
    tmp = tmp_path_factory.mktemp("reference")
    file = write_campaign(tmp, duration=2.0, seeds=4)
    out = tmp / "out"
    assert tether(["campaign", str(file), "--out", str(out), "--workers", "2", "-q"]) == 0
    return file, out


@pytest.mark.e2e
@pytest.mark.slow
def test_local_cluster_campaign_writes_table_summary_and_figures(
        reference: tuple[Path, Path]) -> None:
    _, out = reference
    rows = table(out)
    assert len(rows) == 16
    assert sorted((r["cell"], r["seed"]) for r in rows) == [(c, s) for c in range(4)
                                                          for s in range(4)]
    first = rows[0]
    assert list(first)[:4] == ["cell", "seed", "task.gain", "time.dt"]
    for key in ("fiedler_min", "final_error", "connected_throughout", "success", "status",
                "error"):
        assert key in first
    assert {r["status"] for r in rows} == {"completed"}
    assert all(r["ticks"] == round(2.0 / r["time.dt"]) for r in rows)  # each cell its own
    assert {(r["task.gain"], r["time.dt"]) for r in rows} == {(g, d) for g in (0.5, 1.0)
                                                             for d in (0.05, 0.1)}
    assert "Wilson" in (out / "summary.md").read_text()
    assert (out / "figures" / "success_heatmap.png").stat().st_size > 0
    # report remakes them from the table
    (out / "summary.md").unlink()
    assert tether(["campaign", "report", str(out), "-q"]) == 0
    assert (out / "summary.md").exists()


@pytest.mark.e2e
@pytest.mark.slow
def test_one_worker_gives_the_same_table_and_a_rerun_runs_nothing(
        reference: tuple[Path, Path], tmp_path: Path) -> None:
    file, ref = reference
    out = tmp_path / "one"
    assert tether(["campaign", str(file), "--out", str(out), "--workers", "1", "-q"]) == 0
    assert results(out) == results(ref)
    journal = (out / "runs.jsonl").read_text()
    assert tether(["campaign", str(file), "--out", str(out), "--workers", "1", "-q"]) == 0
    assert (out / "runs.jsonl").read_text() == journal  # nothing ran again


@contextlib.contextmanager
def process_group(cmd: list[str], **kw: Any) -> Iterator[subprocess.Popen[bytes]]:
    """A process in its own session, with everything it starts killed at the end."""
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, **kw)
    try:
        yield proc
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)


@pytest.mark.e2e
@pytest.mark.slow
def test_a_scheduler_and_workers_as_separate_processes_give_the_same_table(
        reference: tuple[Path, Path], tmp_path: Path) -> None:
    from distributed import Client

    from tether_orchestrator.starters import free_port

    file, ref = reference
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = str(Path(sys.executable).with_name("dask"))
    with process_group([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                        "--no-dashboard"]), \
            process_group([dask, "worker", address, "--nworkers", "2", "--nthreads", "1",
                           "--no-dashboard", "--host", "127.0.0.1"]):
        def two_workers() -> bool:
            try:
                with Client(address, timeout=2) as c:
                    return len(c.scheduler_info(n_workers=-1)["workers"]) == 2
            except OSError:
                return False

        wait_until(two_workers, 40.0, "the scheduler and 2 workers")
        out = tmp_path / "cluster"
        assert tether(["campaign", str(file), "--out", str(out), "--scheduler", address,
                       "-q"]) == 0
    assert results(out) == results(ref)


@pytest.mark.e2e
@pytest.mark.slow
def test_resume_after_kill_9_runs_only_what_is_missing(tmp_path: Path) -> None:
    file = write_campaign(tmp_path, duration=8.0, seeds=6, name="resume")
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "tether_cli.main", "campaign", str(file), "--out", str(out),
           "--workers", "1", "-q"]
    journal = out / "runs.jsonl"

    def lines() -> int:
        return len(journal.read_bytes().splitlines()) if journal.exists() else 0

    with process_group(cmd) as proc:
        wait_until(lambda: lines() >= 3, 60.0, "a few finished runs")
        os.kill(proc.pid, signal.SIGKILL)  # the campaign process alone; its group after
        proc.wait(10)
    kept = lines()
    assert 3 <= kept < 24, "the kill came too late to test a resume"
    assert tether(["campaign", str(file), "--out", str(out), "--workers", "2", "-q"]) == 0
    rows = [json.loads(x) for x in journal.read_text().splitlines()]
    keys = [(r["cell"], r["seed"]) for r in rows]
    assert len(keys) == len(set(keys)) == 24  # each run once: the kept ones not again
    clean = tmp_path / "clean"
    assert tether(["campaign", str(file), "--out", str(clean), "--workers", "2", "-q"]) == 0
    assert results(out) == results(clean)


@pytest.mark.e2e
@pytest.mark.slow
def test_distributed_mode_runs_real_tether_runs_with_the_same_results(
        tmp_path: Path, no_orphans: None) -> None:
    (tmp_path / "scenario.yaml").write_text(
        yaml.safe_dump(paper("unicycle_rendezvous", 0.3, agents=3)))
    tables = {}
    for mode in ("distributed", "inprocess"):
        doc = {"name": mode, "scenario": "scenario.yaml", "mode": mode,
               "seeds": {"first": 0, "count": 1}, "grid": {"task.gain_linear": [1.0]}}
        (tmp_path / f"{mode}.yaml").write_text(yaml.safe_dump(doc))
        out = tmp_path / mode
        assert tether(["campaign", str(tmp_path / f"{mode}.yaml"), "--out", str(out),
                       "--workers", "1", "--keep-runs", "--no-figures", "-q"]) == 0
        tables[mode] = results(out)
        assert (out / "runs" / "cell0000-seed000000" / "metrics.json").exists()
    (dist,), (local,) = tables["distributed"], tables["inprocess"]
    assert dist["mode"] == "distributed" and dist["processes_started"] > 1
    how = {"mode", "agent_processes", "processes_started", "wire"}
    assert {k: v for k, v in dist.items() if k not in how and k in local} == {
        k: v for k, v in local.items() if k not in how}
