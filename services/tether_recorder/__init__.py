"""The recorder service: world state and events from the bus, streamed to Rerun.

It is only a subscriber. The run directory's data comes from the world; the
recorder adds ``recording.rrd`` and, on request, a live viewer (docs/viewer.md).
"""
