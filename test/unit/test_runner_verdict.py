"""The runner's verdict without ROS: every exit code and the run status it writes into the
bag (issue 22, deliverable 2), and the control judge's counting rules (issue 18)."""

from __future__ import annotations

import signal
from types import SimpleNamespace

import pytest

from chem_apc.bags.writer import RUN_STATUS_KINDS, run_status_kind
from chem_apc.ros.runner_verdict import (
    EXIT_CODES,
    EXIT_CONTROL_FAILED,
    EXIT_FOREIGN_PUBLISHER,
    EXIT_NODE_FAILED,
    EXIT_OK,
    EXIT_RECORDING_INCOMPLETE,
    EXIT_SIGNAL_BASE,
    EXIT_TIMEOUT,
    ControlJudge,
    CvBounds,
    Outcome,
)

NO_SIGNAL = SimpleNamespace(signum=None)


@pytest.mark.parametrize(
    ("fields", "timed_out", "signum", "code", "kind"),
    [
        ({}, False, None, EXIT_OK, "complete"),
        ({"failures": ["a exited early"]}, False, None, EXIT_NODE_FAILED, "failed"),
        (
            {"foreign": ["foreign node /x"]},
            False,
            None,
            EXIT_FOREIGN_PUBLISHER,
            "foreign publisher",
        ),
        ({"recording": ["/t: 3 received but 2 written"]}, False, None, 3, "lost messages"),
        ({"control": ["/u/mpc_node: 9 of 10"]}, False, None, EXIT_CONTROL_FAILED, "control failed"),
        ({"cut_short": "cut short: no end"}, True, None, EXIT_TIMEOUT, "cut short"),
        (
            {"cut_short": "cut short by SIGTERM"},
            False,
            signal.SIGTERM,
            EXIT_SIGNAL_BASE + signal.SIGTERM,
            "cut short",
        ),
    ],
)
def test_each_exit_code_has_its_run_status(fields, timed_out, signum, code, kind):
    outcome = Outcome(**fields)
    outcome.decide(SimpleNamespace(signum=signum), timed_out)
    assert outcome.code == code and code in EXIT_CODES
    assert run_status_kind(outcome.run_status) == kind
    if kind != "complete":
        assert outcome.run_status != "complete"


def test_a_later_reason_does_not_hide_a_control_failure():
    outcome = Outcome(recording=["/t: lost"], control=["/u/mpc_node: 9 of 10"])
    outcome.decide(NO_SIGNAL, False)
    assert outcome.code == EXIT_RECORDING_INCOMPLETE
    assert outcome.run_status == "lost messages: /t: lost; control failed: /u/mpc_node: 9 of 10"
    assert set(RUN_STATUS_KINDS) >= {"complete", "failed", "control failed", "cut short"}


def _status(judge, status, message="ok", **values):
    judge.add_status("/u/mpc_node: mpc", message, {"status": status, **values})


def test_startup_holds_off_and_the_watchdog_are_not_steps():
    judge = ControlJudge(["/u/mpc_node"], max_bad_step_share=0.1)
    for _ in range(5):
        _status(judge, "not_solved", "waiting for the first message on 'setpoints'")
    _status(judge, "not_solved", "off")
    for _ in range(9):
        _status(judge, "optimal")
    _status(judge, "not_solved", "plant silent: no measurement for 9 s", plant_silent_s="9")
    _status(judge, "fallback_shifted", "solver failed")  # 1 of 10 steps: at the limit, passes
    assert judge.failures() == []
    _status(judge, "not_solved", "waiting for the first message on 'setpoints'")  # counts now
    assert judge.failures() == [
        "/u/mpc_node: 2 of 11 steps held, fell back or raised (more than max_bad_step_share "
        "0.1); first: solver failed"
    ]


def test_a_cv_beyond_its_bound_and_the_noise_allowance_fails():
    bounds = CvBounds("/u/mpc_node", "/u/measurements", {"h": (0.0, 3.0, 0.03)}, {"h": "m"})
    judge = ControlJudge(["/u/mpc_node"], [bounds])
    judge.add_measurement("/u/measurements", ["h", "T"], [3.03, 999.0])  # within the allowance
    judge.add_measurement("/u/measurements", ["h", "T"], [float("nan"), 999.0])
    assert judge.failures() == []
    judge.add_measurement("/u/measurements", ["h", "T"], [3.031, 999.0])
    assert judge.failures() == [
        "/u/mpc_node: CV h outside the model's bounds [0, 3] by more than 0.03 "
        "(cv_bound_noise_factor x measurement noise) in 1 of 3 measurements on "
        "/u/measurements; first: h = 3.031 m at measurement 2"
    ]
