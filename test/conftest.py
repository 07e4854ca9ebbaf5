"""Suite-wide hooks: a skipped test fails (test/skip_guard.py)."""

from skip_guard import pytest_runtest_makereport  # noqa: F401 - registered as a hook
