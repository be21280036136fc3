"""Hypothesis profiles for the fuzz suites (tests/test_fuzz_*.py).

``HYPOTHESIS_PROFILE=slow`` runs many more cases than the default profile, which keeps
the default test suite fast. No deadline: a case's time depends on the shared machine."""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

_COMMON = {
    "deadline": None,
    "derandomize": False,
    "suppress_health_check": [HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
}
settings.register_profile("default", max_examples=40, **_COMMON)  # type: ignore[arg-type]
settings.register_profile("slow", max_examples=1000, **_COMMON)  # type: ignore[arg-type]
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "default")
settings.load_profile(PROFILE)


def examples(default: int) -> int:
    """Cases for one test: ``default`` in the default profile, 25x that in the slow one."""
    return default * 25 if PROFILE == "slow" else default
