"""The orchestrator: reads a scenario, runs it (in process, or as services over Zenoh),
and leaves a run directory."""
