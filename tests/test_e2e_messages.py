"""Neighbour messages over the bus: one agent per process, agent hosts on both wires, and
--secure give the in-process run bit for bit, messages included (what was sent, what
reached whom, the counts), with loss and delay faults on the neighbour channel."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from runkit import ROOT, assert_same_trajectory, run_document
from scenkit import paper
from tether_orchestrator.inprocess import run_inprocess
from tether_schemas.loading import parse_scenario
from tether_world.messagelog import read_messages
from tether_world.rundir import RunDirectory

pytestmark = [pytest.mark.e2e, pytest.mark.usefixtures("no_orphans")]


@pytest.fixture(autouse=True)
def _kit_importable(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(ROOT / "tests"))
    monkeypatch.setenv("PYTHONPATH", str(ROOT / "tests"))


def talkative() -> dict[str, Any]:
    doc = paper("uf_formation", 2.0)
    doc["task"] = {"kind": "free", "controller": {"use": "controllerkit:Chatter",
                                                  "params": {"size": 40}}}
    doc["network"] = {"comm_radius": 2.5, "max_message_bytes": 128}
    doc["faults"] = [
        {"kind": "drop_messages", "channel": "neighbour", "probability": 0.2,
         "from": 0.5, "to": 1.5},
        {"kind": "delay", "channel": "neighbour", "agent": "u4", "ticks": 2,
         "from": 0.3, "to": 1.0}]
    return doc


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("reference")
    run_inprocess(parse_scenario(talkative()), RunDirectory.create(out))
    return out


def same_messages(a: Path, b: Path) -> None:
    ra, rb = read_messages(a), read_messages(b)
    assert ra.sent == rb.sent and ra.sent
    assert ra.deliveries == rb.deliveries
    ma, mb = (json.loads((p / "metrics.json").read_text()) for p in (a, b))
    assert ma["messages"] == mb["messages"] and ma["messages"]["dropped"]["lost"] > 0


@pytest.mark.parametrize("flags", [
    ("--no-recorder",),
    ("--no-recorder", "--agents-per-process", "5"),
    ("--no-recorder", "--agents-per-process", "5", "--wire", "per-host"),
    ("--no-recorder", "--secure"),
], ids=["per-agent", "hosts", "per-host-wire", "secure"])
def test_distributed_messages_equal_the_inprocess_run(
        tmp_path: Path, reference: Path, flags: tuple[str, ...]) -> None:
    doc = talkative()
    out = run_document(doc, tmp_path, *flags)
    assert_same_trajectory(out, doc)
    same_messages(out, reference)


@pytest.mark.parametrize("flags", [(), ("--inprocess",)], ids=["live", "offline"])
def test_the_recording_draws_the_links_and_plots_the_counts(
        tmp_path: Path, flags: tuple[str, ...]) -> None:
    from rrdkit import ticks_by_entity

    doc = talkative()
    doc["time"]["duration"] = 1.0
    out = run_document(doc, tmp_path, *flags)
    ticks = ticks_by_entity(out / "recording.rrd")
    delivered = set(read_messages(out).deliveries)
    assert ticks["/world/map/messages"] >= delivered and delivered  # each tick with links
    for series in ("sent", "delivered", "dropped"):
        assert len(ticks[f"/metrics/messages/{series}"]) == 11
