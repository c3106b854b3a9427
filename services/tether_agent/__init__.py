"""Agent processes: one agent per process, or an agent host with many, each on its own keys."""
