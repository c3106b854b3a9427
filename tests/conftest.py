"""Shared fixtures and hypothesis settings."""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator

import pytest
from hypothesis import HealthCheck, settings

from proctools import in_ci, kill_all, tether_processes, wait_until

# Two cores are shared with the e2e tests; CI gets a few more examples than a laptop run.
settings.register_profile(
    "default", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile(
    "ci", max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("ci" if in_ci() else "default")

# Marks every process this suite starts (see tests/proctools.py).
os.environ.setdefault("TETHER_TEST_SUITE", uuid.uuid4().hex)


@pytest.fixture
def no_orphans() -> Iterator[None]:
    """The test leaves no Tether process of this suite behind (checked with a deadline)."""
    before = set(tether_processes())
    yield
    try:
        wait_until(lambda: not (set(tether_processes()) - before), 15.0,
                   "every Tether process of the test to exit")
    finally:
        kill_all(sorted(set(tether_processes()) - before))
