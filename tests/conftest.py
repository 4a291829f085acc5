"""Shared test settings."""
import os

import pytest

LONG_TIMEOUT_ENV = "SD_TEST_LONG_TIMEOUT"


@pytest.fixture
def long_timeout() -> float:
    """Seconds a step that really trains (a subprocess run, the smoke pipeline) may take
    before the test gives up on it. It only guards against hangs: the default is generous
    for a shared 2-core machine, and SD_TEST_LONG_TIMEOUT sets another (e.g. slower CI)."""
    value = os.environ.get(LONG_TIMEOUT_ENV, "3600")
    try:
        seconds = float(value)
    except ValueError:
        raise pytest.UsageError(f"{LONG_TIMEOUT_ENV}={value!r}: expected seconds") from None
    if seconds <= 0:
        raise pytest.UsageError(f"{LONG_TIMEOUT_ENV}={value!r}: expected seconds > 0")
    return seconds
