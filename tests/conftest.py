"""Shared fixtures and hypothesis settings for the test suite."""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

# Deterministic, bounded property tests: CI machines are shared and noisy.
settings.register_profile(
    "ci",
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", max_examples=200, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
