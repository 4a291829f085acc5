"""Shared test settings."""
import os

import pytest

from sd.runtime import configure_process

# What the entry points apply (sd/runtime.py), before any test module imports torch: the
# tests run the suite's code as `sd train` runs it (OMP_WAIT_POLICY=PASSIVE matters on a
# shared 2-core machine: spinning OpenMP threads make small ops wait for time slices).
configure_process()

LONG_TIMEOUT_ENV = "SD_TEST_LONG_TIMEOUT"


def pytest_collection_modifyitems(config, items):
    """Tests marked `runs_first` go to the front. `make test` runs the suite on two
    pytest-xdist workers (worksteal): the longest test (the smoke pipeline, ~40% of the
    suite's CPU time) then starts at once, beside the others, instead of being the tail."""
    items.sort(key=lambda item: item.get_closest_marker("runs_first") is None)  # stable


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
