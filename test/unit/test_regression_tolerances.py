"""The golden comparison's numbers: printed values compared numerically, with the rounding
of their printing, and a float32 policy's bound derived from its weights (checked against
an independent float64 evaluation of the same network)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from chem_apc.bags.regression import (
    DEFAULT_TOLERANCE,
    RegressionResult,
    Tolerance,
    compare_printed,
    compare_status,
    printed_rounding,
    text_numbers,
)
from chem_apc.learning.float_error import gamma, mlp_output_bound, policy_disagreement
from chem_apc.learning.policy import SHIPPED, LearnedPolicy


def test_numbers_are_found_in_any_printing():
    assert text_numbers("[-1.0, -0.057308]") == ("[#, #]", ["-1.0", "-0.057308"])
    assert text_numbers("T=380,F=3.81") == ("T=#,F=#", ["380", "3.81"])
    assert text_numbers("nan,inf,-1e-07") == ("#,#,#", ["nan", "inf", "-1e-07"])


@pytest.mark.parametrize(
    ("token", "bound"),
    [
        ("-0.057308", 5e-7),  # round(x, 6): half a unit of the 6th decimal
        ("0.5", 5e-7),  # '0.5' may stand for 0.4999996: the printing's rounding, not 0.05
        ("4136.31", 5e-3),  # 6 significant digits
        ("355", 5e-4),
        ("0.30000000000000004", 5e-18),  # printed in full: its own last digit
        ("nan", 0.0),
    ],
)
def test_printed_rounding_follows_the_printing(token, bound):
    assert printed_rounding(token) == pytest.approx(bound, rel=1e-9)


def test_the_cross_cpu_action_difference_passes_and_a_real_change_fails():
    tol = Tolerance(0.0, (1e-6, 1e-6))
    # the failing pair of the issue: 1e-6 apart, both rounded to 6 decimals
    assert compare_printed("[-1.0, -0.057307]", "[-1.0, -0.057308]", tol) is None
    problem = compare_printed("[-1.0, -0.057307]", "[-1.0, -0.057407]", tol)
    assert problem and "differs by 0.0001" in problem
    assert compare_printed("[-1.0, -0.057307]", "[-1.0]", tol)  # another shape
    assert compare_printed("T:rate", "T:upper", DEFAULT_TOLERANCE)  # text exactly
    assert compare_printed("nan,1", "nan,1", DEFAULT_TOLERANCE) is None


def test_counts_and_integers_stay_exact():
    """A count printed without decimals must not pass as 'within half a unit'."""
    assert compare_printed("holding (x120)", "holding (x121)", DEFAULT_TOLERANCE)
    assert compare_printed("2", "1", DEFAULT_TOLERANCE)  # a DQN's discrete action


def test_a_status_value_uses_its_own_tolerance():
    class Status:
        def __init__(self, action):
            self.level, self.message, self.name = 0, "ok", "/cstr/rl_policy_node: policy"
            self.values = {"action": action, "solve_time_ms": "3.1"}

    out = RegressionResult()
    wide = {"action": Tolerance(0.0, (1e-3, 1e-3))}
    compare_status("here", Status("[0.1, 0.2]"), Status("[0.1005, 0.2]"), out, wide)
    assert out.passed
    compare_status("here", Status("[0.1, 0.2]"), Status("[0.1005, 0.2]"), out)
    assert not out.passed and "action" in out.problems[0]


def test_gamma_and_the_bound_of_one_dot_product():
    assert gamma(3) == pytest.approx(3 * 2.0**-24, rel=1e-6)
    w, b = np.array([[1.0, -2.0]]), np.array([0.5])
    # |W| |x| + |b| with |x| <= 1: 3.5, times gamma(3)
    assert mlp_output_bound([w], [b], "tanh", 1.0) == pytest.approx(3.5 * gamma(3))


def _float64_network(policy):
    net = policy.network
    copy = type(net)(*[m for m in net]).double()
    copy.load_state_dict({k: v.double() for k, v in net.state_dict().items()})
    return copy


@pytest.mark.parametrize("name", SHIPPED)
def test_the_policy_bound_holds_against_a_float64_evaluation(name):
    """Independent check: the float32 outputs at 2000 observations in the clip box stay
    within the bound of the float64 evaluation of the same weights, and the bound is not
    vacuous (below 1 % of the action range)."""
    policy = LearnedPolicy.load(name)
    bound = policy_disagreement(policy)["action"] / 2.0  # one path against the exact value
    clip = policy.scaling.clip
    rng = np.random.default_rng(7)
    x = rng.uniform(-clip, clip, size=(2000, len(policy.scaling.names)))
    x[:10] = np.sign(x[:10]) * clip  # corners of the box
    x32 = torch.as_tensor(x, dtype=torch.float32)
    with torch.inference_mode():
        low = policy.network(x32).numpy().astype(float)
        exact = _float64_network(policy)(x32.double()).numpy()
    worst = np.abs(low - exact).max(axis=0)
    assert np.all(worst <= bound), (worst, bound)
    assert np.all(bound < 1e-2)
    assert np.all(worst > 0)  # the float32 evaluation does round: the check is not empty


def test_the_bounds_quoted_in_docs_bags_are_the_shipped_policies():
    from pathlib import Path

    text = (Path(__file__).parents[2] / "docs" / "bags.md").read_text()
    ppo = policy_disagreement(LearnedPolicy.load("cstr_ppo"))
    dqn = policy_disagreement(LearnedPolicy.load("batch_dqn"))

    def sci(x: float) -> str:  # 8.7e-4, as the docs write it
        mantissa, exponent = f"{x:.1e}".split("e")
        return f"{mantissa}e{int(exponent)}"

    quoted = (
        f"cstr_ppo action {sci(ppo['action'][0])} and {sci(ppo['action'][1])} "
        f"(F {sci(ppo['u'][0])} m3/min, T {sci(ppo['u'][1])} K); "
        f"batch_dqn Q-values {sci(dqn['action'].min())}"
    )
    assert quoted in text, quoted
