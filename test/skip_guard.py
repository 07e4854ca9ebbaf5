"""A pytest plugin: a skipped test fails instead (CI must fail, not skip, when the ROS
stack or a solver is missing). Loaded for the whole suite by ``test/conftest.py``; an
expected failure (xfail) is left as it is."""

from __future__ import annotations

import pytest


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.outcome = "failed"
        report.longrepr = (
            f"{item.nodeid} skipped ({reason}): tests must not skip; install what it needs "
            "(scripts/setup.sh) so that it runs"
        )
