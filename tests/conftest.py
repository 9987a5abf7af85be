"""Shared test configuration."""

from __future__ import annotations

import faulthandler
import os
from collections.abc import Iterator

import pytest
from hypothesis import HealthCheck, settings

from tests.databases import database_url  # noqa: F401 - fixture

# CI runs the same properties with more examples; the default profile keeps local runs quick.
settings.register_profile(
    "ci", max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("dev", max_examples=150, deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


#: a test still running after this long (s) is hung: its process's threads are dumped (at the C
#: level: this works with the GIL held, as in a deadlock of native code) and it exits, so the
#: suite reports it and goes on instead of running into CI's limit. The longest test (the soak)
#: takes 3 minutes.
TEST_HANG_S = 900


@pytest.fixture(autouse=True)
def _a_hung_test_fails() -> Iterator[None]:
    faulthandler.dump_traceback_later(TEST_HANG_S, exit=True)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()
