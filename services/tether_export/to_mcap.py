"""MCAP for Foxglove (and the ROS 2 world's tools), written by Foxglove's SDK: its
``open_mcap`` writer and its message classes, on the topics of the live server
(tether_recorder.foxglove.publisher), so that a file and a live view look the same.

The SDK encodes Foxglove's schemas as protobuf (schema encoding ``protobuf``, the
FileDescriptorSets the SDK publishes); the per-tick metrics and phi_i, which no Foxglove
schema holds, are JSON against the JSON Schema ``tether.Metrics``. Log and publish times,
and every message's ``timestamp``, are simulated time: tick k at t_k seconds after the
epoch, so the file starts at 1970-01-01 00:00:00 and lasts the run's simulated duration.

The resolved scenario is attached (``scenario.json``) and the run id, scenario name and
agent ids are in the ``tether`` metadata record.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from tether_export.rundata import RunData
from tether_recorder.foxglove import require_sdk


def write_mcap(run: RunData, out: Path) -> tuple[Path, int]:
    """Write ``out`` (atomically: a temporary name, then renamed); returns it and the
    number of messages. ViewerUnavailable (exit 1) without the SDK."""
    require_sdk()
    import foxglove
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions

    from tether_recorder.foxglove.publisher import Publisher
    from tether_recorder.foxglove.stored import StoredTimeline

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    context = foxglove.Context()  # its own: the file is its only sink
    publisher = Publisher(run.scene, context)
    timeline = StoredTimeline(run.stored)
    try:
        with foxglove.open_mcap(tmp, allow_overwrite=True, context=context,
                                writer_options=MCAPWriteOptions(
                                    compression=MCAPCompression.Zstd)) as writer:
            writer.write_metadata("tether", {"run_id": run.run_id, "scenario": run.scene.name,
                                             "agent_ids": json.dumps(list(run.agent_ids))})
            writer.attach(log_time=0, create_time=0, name="scenario.json",
                          media_type="application/json", data=run.scenario_json.encode())
            publisher.log_static()
            for k in range(timeline.ticks):
                publisher.log_state(timeline.state(k))
                for event in timeline.events_at(k):
                    publisher.log_event(event)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out, publisher.count
