"""The world service: true state, sensing, integration, clock, and the run directory."""
