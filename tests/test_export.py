"""`tether export`: Parquet read back with pandas and MCAP read back with the mcap reader,
both checked against the run directory they came from (trajectory.npz, metrics.npz,
events.jsonl), on short in-process runs of the paper's two scenarios."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from foxkit import assert_poses, foxglove_schema
from proctools import require_module
from runkit import ROOT, tether
from scenkit import paper
from tether_core.sensing import close_pairs_with_distance
from tether_recorder.scene import (
    AGENT,
    BROKEN,
    ESCAPE,
    FORMATION,
    INFORMED,
    LINK,
    MESSAGE,
    SENSING,
)

# Skipped without them on a laptop; a failure under CI (proctools.require_module).
pd = require_module("pandas")
jsonschema = require_module("jsonschema")
mcap_reader = require_module("mcap.reader")
mcap_protobuf = require_module("mcap_protobuf.decoder")

DURATION = 2.0  # 21 ticks at dt 0.1


@pytest.fixture(scope="module", params=["uf_formation", "unicycle_rendezvous"])
def run_dir(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp(request.param)
    scenario = tmp / "scenario.yaml"
    scenario.write_text(yaml.safe_dump(paper(request.param, DURATION)))
    out = tmp / "run"
    result = tether("run", str(scenario), "--inprocess", "--out", str(out), "-q")
    assert result.returncode == 0, result.stderr
    return out


def _npz(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as f:
        return {k: f[k] for k in f.files}


def _same_bits(got: Any, want: np.ndarray, what: str) -> None:
    got = np.asarray(got, dtype=np.float64)
    assert got.shape == want.shape, what
    assert got.tobytes() == np.ascontiguousarray(want, dtype=np.float64).tobytes(), \
        f"{what} differs from the run directory"


# -- Parquet --------------------------------------------------------------------------


def test_parquet_is_the_run_directory_bit_for_bit(run_dir: Path) -> None:
    result = tether("export", str(run_dir), "--format", "parquet")
    assert result.returncode == 0, result.stderr
    traj_file, metrics_file = run_dir / "trajectory.parquet", run_dir / "trajectory.metrics.parquet"
    assert str(traj_file) in result.stdout and str(metrics_file) in result.stdout

    traj, series = _npz(run_dir / "trajectory.npz"), _npz(run_dir / "metrics.npz")
    ids = [str(a) for a in traj["agent_ids"]]
    steps, n = traj["pose"].shape[:2]
    df = pd.read_parquet(traj_file)
    assert list(df.columns) == ["tick", "t", "agent", "x", "y", "theta", "control_0",
                                "control_1", "phi"]
    assert len(df) == steps * n
    assert df["tick"].dtype == np.int64
    assert df["tick"].tolist() == np.repeat(np.arange(steps), n).tolist()
    assert df["agent"].astype(str).tolist() == ids * steps
    _same_bits(df["t"], np.repeat(traj["t"], n), "t")
    for c, name in enumerate(("x", "y", "theta")):
        _same_bits(df[name], traj["pose"][:, :, c].reshape(-1), name)

    last = df["tick"] == steps - 1
    for name in ("control_0", "control_1", "phi"):
        assert df.loc[last, name].isna().all(), f"the last tick has a {name}"
    moved = df.loc[~last]
    _same_bits(moved["control_0"], traj["control"][:, :, 0].reshape(-1), "control_0")
    _same_bits(moved["control_1"], traj["control"][:, :, 1].reshape(-1), "control_1")
    _same_bits(moved["phi"], traj["phi"].reshape(-1), "phi")

    metrics = pd.read_parquet(metrics_file)
    assert list(metrics.columns) == ["tick", "t", *[k for k in series if k != "t"]]
    assert metrics["tick"].tolist() == list(range(steps))
    for key, values in series.items():
        _same_bits(metrics[key], values, f"metrics {key}")

    import pyarrow.parquet as pq

    meta = pq.read_schema(traj_file).metadata
    scenario = json.loads(meta[b"tether.scenario"])
    assert scenario == json.loads((run_dir / "scenario.json").read_text())


def test_parquet_out_names_the_metrics_file_beside_it(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "deep" / "uf.parquet"
    result = tether("export", str(run_dir), "-f", "parquet", "--out", str(out), "-q")
    assert result.returncode == 0, result.stderr
    assert result.stdout == ""
    assert out.exists() and (tmp_path / "deep" / "uf.metrics.parquet").exists()
    assert not (run_dir / "uf.parquet").exists()


def test_export_refuses_what_is_not_a_finished_run(tmp_path: Path) -> None:
    for fmt in ("parquet", "mcap"):
        result = tether("export", str(tmp_path), "--format", fmt)
        assert result.returncode == 2, result.stderr
        assert "not a finished run directory" in result.stderr
        assert "no scenario.json" in result.stderr and "Traceback" not in result.stderr
    result = tether("export", str(tmp_path / "nowhere"), "--format", "mcap")
    assert result.returncode == 2 and "no such run directory" in result.stderr
    assert not list(tmp_path.iterdir())


# -- MCAP -----------------------------------------------------------------------------


def _read_mcap(path: Path) -> tuple[Any, list[tuple[str, int, Any, Any]]]:
    """The summary and every message: (topic, log time, its schema, decoded). Protobuf
    with mcap-protobuf-support from the schemas in the file, JSON as JSON."""
    decoders = mcap_protobuf.DecoderFactory()
    with path.open("rb") as f:
        reader = mcap_reader.make_reader(f)
        summary = reader.get_summary()
        out = []
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            assert message.log_time == message.publish_time
            if channel.message_encoding == "json":
                assert schema is not None and schema.encoding == "jsonschema", channel.topic
                decoded = json.loads(message.data.decode("utf-8"))
            else:
                assert channel.message_encoding == schema.encoding == "protobuf", channel.topic
                decoded = decoders.decoder_for("protobuf", schema)(message.data)
            out.append((channel.topic, message.log_time, schema, decoded))
    return summary, out


def _rgba(rgb: tuple[int, ...], alpha: int | None = None) -> tuple[float, ...]:
    a = alpha if alpha is not None else (rgb[3] if len(rgb) > 3 else 255)
    return rgb[0] / 255, rgb[1] / 255, rgb[2] / 255, a / 255


def _color(c: Any) -> tuple[float, ...]:
    return c.r, c.g, c.b, c.a


def _entities(msg: Any) -> dict[str, Any]:
    return {e.id: e for e in msg.entities}


def test_mcap_reads_back_with_foxglove_schemas_and_is_the_run(
        run_dir: Path, tmp_path: Path) -> None:
    from tether_recorder.foxglove.messages import METRICS_SCHEMA

    out = tmp_path / "run.mcap"
    result = tether("export", str(run_dir), "--format", "mcap", "--out", str(out))
    assert result.returncode == 0, result.stderr
    summary, messages = _read_mcap(out)

    traj, series = _npz(run_dir / "trajectory.npz"), _npz(run_dir / "metrics.npz")
    scenario = json.loads((run_dir / "scenario.json").read_text())
    ids = [str(a) for a in traj["agent_ids"]]
    n = traj["pose"].shape[1]
    ns = [round(float(t) * 1e9) for t in traj["t"]]  # log times are simulated time

    # Written by the SDK, with Foxglove's schemas as the SDK publishes them (protobuf
    # FileDescriptorSets); the metrics are ours, JSON against their JSON Schema.
    with out.open("rb") as f:
        assert mcap_reader.make_reader(f).get_header().library.startswith("foxglove-sdk-python/")
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {"foxglove.SceneUpdate", "foxglove.PosesInFrame", "foxglove.Log",
                            "tether.Metrics"}
    for name, schema in schemas.items():
        if name != "tether.Metrics":
            assert schema.encoding == "protobuf" and schema.data == foxglove_schema(name), name
    assert json.loads(schemas["tether.Metrics"].data) == METRICS_SCHEMA
    topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert topics == {"/world/map/static": "foxglove.SceneUpdate",
                      "/world/map": "foxglove.SceneUpdate",
                      "/world/map/trails": "foxglove.SceneUpdate",
                      "/world/agents/poses": "foxglove.PosesInFrame",
                      "/metrics": "tether.Metrics", "/events": "foxglove.Log"}
    assert summary.statistics.message_count == len(messages)

    # Every metrics message validates against the schema it was written with.
    validator = jsonschema.validators.validator_for(METRICS_SCHEMA)(METRICS_SCHEMA)
    by_topic: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    for topic, t, _, msg in messages:
        by_topic[topic].append((t, msg))
        if topic == "/metrics":
            errors = list(validator.iter_errors(msg))
            assert not errors, f"{errors[0].message} at {list(errors[0].absolute_path)}"

    # Every tick on the scene, poses and metrics channels, at its simulated time.
    for topic in ("/world/map", "/world/agents/poses", "/metrics"):
        assert [t for t, _ in by_topic[topic]] == ns, topic
    assert [t for t, _ in by_topic["/world/map/static"]] == [0]
    assert by_topic["/world/map/trails"][-1][0] == ns[-1]

    for k, (_, msg) in enumerate(by_topic["/metrics"]):
        assert msg["tick"] == k and msg["t"] == float(traj["t"][k])
        for key, values in series.items():
            if key == "t":
                continue
            v = float(values[k])
            assert msg[key] == (v if math.isfinite(v) else None), (k, key)
        want_phi = {} if k == 0 else dict(zip(ids, traj["phi"][k - 1].tolist(), strict=True))
        assert msg["phi"] == {a: (v if math.isfinite(v) else None) for a, v in want_phi.items()}

    # Poses: x, y bit for bit (doubles), the heading as the rotation about z.
    for k, (t, msg) in enumerate(by_topic["/world/agents/poses"]):
        assert msg.frame_id == "world" and msg.timestamp.ToNanoseconds() == t
        assert_poses(msg, traj["pose"][k], f"poses at tick {k}")
    poses_channel = next(c for c in summary.channels.values() if c.topic == "/world/agents/poses")
    assert poses_channel.metadata["agent_ids"] == ",".join(ids)

    # The scene mirrors the Rerun view: entity ids, colours, every proximity pair drawn once.
    radius = scenario["world"]["sensing_radius"]
    informed = set(scenario["task"].get("informed") or [])
    for k, (_, msg) in enumerate(by_topic["/world/map"]):
        ent = _entities(msg)
        agents = ent["world/map/agents"].spheres
        assert [(s.pose.position.x, s.pose.position.y) for s in agents] == \
            [tuple(p) for p in traj["pose"][k, :, :2].tolist()]
        assert [_color(s.color) for s in agents] == \
            [_rgba(INFORMED if a in informed else AGENT) for a in ids]
        disks = ent["world/map/sensing"].cylinders
        assert len(disks) == n and all(d.size.x == 2 * radius for d in disks)
        assert all(_color(d.color) == _rgba(SENSING) for d in disks)
        colours = {"links": LINK, "escape": ESCAPE, "formation": FORMATION, "broken": BROKEN}
        drawn: list[tuple[int, ...]] = []
        for name, colour in colours.items():
            graph = ent.get(f"world/map/graph/{name}")
            if graph is None:
                assert name in ("formation", "broken") and scenario["task"]["kind"] != \
                    "formation"
                continue
            (line,) = graph.lines
            assert line.type == 2 and _color(line.color) == _rgba(colour)  # LINE_LIST
            if line.indices:  # into the agents' points
                assert [(p.x, p.y) for p in line.points] == \
                    [tuple(p) for p in traj["pose"][k, :, :2].tolist()]
            if name != "broken":
                drawn += [tuple(sorted(line.indices[q:q + 2]))
                          for q in range(0, len(line.indices), 2)]
        i, j, _ = close_pairs_with_distance(traj["pose"][k, :, :2], radius)
        assert sorted(drawn) == sorted(zip(i.tolist(), j.tolist(), strict=True)), \
            f"tick {k}: every pair within R drawn once"
        assert ("world/map/agents/heading" in ent) == (scenario["task"]["kind"] == "rendezvous")
        assert "world/map/messages" not in ent  # no agent sent a message
    static = _entities(by_topic["/world/map/static"][0][1])
    assert "world/map/boundary" in static
    assert ("world/map/obstacles" in static) == bool(scenario["world"]["obstacles"])
    assert ("world/map/goal" in static) == (scenario["task"]["kind"] == "rendezvous")

    # Events: one foxglove.Log per line of events.jsonl, at its simulated time.
    lines = [json.loads(x) for x in (run_dir / "events.jsonl").read_text().splitlines() if x]
    logs = [msg for _, msg in by_topic["/events"]]
    assert Counter(m.message.split(" ")[0].rstrip(":") for m in logs) == \
        Counter(e["kind"] for e in lines)
    assert {m.level for m in logs} <= {2, 3}  # INFO, WARNING
    assert logs[-1].message.startswith("run_stop")
    stop = next(e for e in lines if e["kind"] == "run_stop")
    assert by_topic["/events"][-1][0] == round(stop["t"] * 1e9)

    with out.open("rb") as f:
        reader = mcap_reader.make_reader(f)
        (attachment,) = list(reader.iter_attachments())
        assert attachment.name == "scenario.json"
        assert json.loads(attachment.data) == scenario
        (meta,) = list(reader.iter_metadata())
        assert meta.name == "tether" and json.loads(meta.metadata["agent_ids"]) == ids


def test_mcap_draws_the_links_of_the_messages_delivered(tmp_path: Path) -> None:
    """flood_chain: each agent hears its neighbours' messages; state k's links are the
    deliveries into its readings (StateMsg.links, from messages.log), sender to recipient,
    drawn while there are some (a state without clears the last ones)."""
    from tether_world.messagelog import read_messages

    out = tmp_path / "run"
    result = tether("run", str(ROOT / "scenarios" / "flood_chain.yaml"), "--inprocess",
                    "--out", str(out), "-q", "--no-recorder")
    assert result.returncode == 0, result.stderr
    assert tether("export", str(out), "--format", "mcap", "-q").returncode == 0
    _, messages = _read_mcap(out / "recording.mcap")
    pose = _npz(out / "trajectory.npz")["pose"]
    deliveries = read_messages(out).deliveries
    scenes = [msg for topic, _, _, msg in messages if topic == "/world/map"]
    assert len(scenes) == len(pose) and deliveries
    drawn = False
    for k, msg in enumerate(scenes):
        recipients, senders, _ = deliveries.get(k, ([], [], []))
        entity = _entities(msg).get("world/map/messages")
        assert (entity is not None) == bool(senders or drawn), f"tick {k}"
        drawn = bool(senders)
        if entity is None:
            continue
        (line,) = entity.lines
        assert _color(line.color) == _rgba(MESSAGE, 160)
        got = [(line.points[i].x, line.points[i].y) for i in line.indices]
        want = [tuple(pose[k, a, :2].tolist()) for s, r in zip(senders, recipients, strict=True)
                for a in (s, r)]
        assert got == want, f"tick {k}"


# -- a missing dependency -------------------------------------------------------------


def test_require_module_skips_without_ci_and_fails_under_it(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CI", "")
    with pytest.raises(pytest.skip.Exception, match="tether_no_such_module cannot be imported"):
        require_module("tether_no_such_module")
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="CI must have tether_no_such_module"):
        require_module("tether_no_such_module")


@pytest.mark.slow
def test_under_ci_this_module_fails_to_collect_without_a_dependency(tmp_path: Path) -> None:
    shadow = tmp_path / "jsonschema"  # first on the path: jsonschema is not installed
    shadow.mkdir()
    (shadow / "__init__.py").write_text(
        'raise ModuleNotFoundError("hidden by the test", name="jsonschema")\n')
    path = os.pathsep.join(p for p in (str(tmp_path), os.environ.get("PYTHONPATH")) if p)
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "tests/test_export.py", "--collect-only", "-q",
         "-p", "no:cacheprovider"], cwd=ROOT,
        env=os.environ | {"CI": "true", "PYTHONPATH": path},
        capture_output=True, text=True, timeout=300)
    assert done.returncode == pytest.ExitCode.INTERRUPTED, done.stdout  # a collection error
    assert "CI must have jsonschema: jsonschema cannot be imported (hidden by the test)" \
        in done.stdout and "skipped" not in done.stdout
