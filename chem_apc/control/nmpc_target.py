"""The nonlinear MPC's steady-state target, solved by SQP from the previous target.

:class:`SQPSteadyStateTarget` is :class:`chem_apc.optimization.SteadyStateTarget` (the same
NLP, arguments, result and statuses) with the NLP solved first by CasADi's ``sqpmethod``
(exact Hessian, CasADi's active-set QP ``qrqp``) warm-started from the previous target:
between control steps the target moves little, and a few Newton-type steps from the last
one cost a fraction of an interior-point solve. Where SQP does not converge to
``tol`` within ``sqp_iterations`` (a cold start far away, an indefinite QP), IPOPT solves
the same NLP as before, so the result is never worse than IPOPT's.

A target that does not meet its setpoint may be a local optimum of a nonconvex steady
state (a washout branch, the unstable branch of a multiplicity): it is solved once more
from the model's nominal point and the better of the two is kept (a second start only
from a cold start whose first did not reach the setpoint: later solves start from the
kept target, on its branch, so the usual step pays nothing).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from chem_apc.optimization.steady_state import SteadyStateResult, SteadyStateTarget


class _SQPThenIPOPT:
    """Called like an ``nlpsol``: SQP first, IPOPT where SQP did not succeed; ``stats()``
    are those of the solver that gave the result (``solved_by`` names it)."""

    def __init__(self, sqp: ca.Function, ipopt: ca.Function) -> None:
        self.sqp, self.ipopt = sqp, ipopt
        self.solved_by, self._stats = "", {}
        self.sqp_solves = self.ipopt_solves = 0

    def __call__(self, **kwargs):
        try:
            sol = self.sqp(**kwargs)
            stats = self.sqp.stats()
            ok = stats.get("return_status") == "Solve_Succeeded" and np.all(
                np.isfinite(np.asarray(sol["x"], float))
            )
        except RuntimeError:
            ok = False
        if ok:
            self.solved_by, self._stats = "sqp", stats
            self.sqp_solves += 1
            return sol
        sol = self.ipopt(**kwargs)
        self.solved_by, self._stats = "ipopt", self.ipopt.stats()
        self.ipopt_solves += 1
        return sol

    def stats(self) -> dict:
        return self._stats


class SQPSteadyStateTarget(SteadyStateTarget):
    """See the module docstring; the arguments of ``SteadyStateTarget`` plus

    Args:
        sqp_iterations: SQP iteration limit before IPOPT takes over.
        tol: SQP's primal and dual infeasibility tolerance (IPOPT's is 1e-10).
    """

    def __init__(self, *args, sqp_iterations: int = 15, tol: float = 1e-10, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        oracle = self.solver.oracle()
        x = ca.SX.sym("x", oracle.size1_in(0))
        p = ca.SX.sym("p", oracle.size1_in(1))
        f, g = oracle(x, p)
        opts = {
            "qpsol": "qrqp",
            "qpsol_options": {
                "print_iter": False,
                "print_header": False,
                "print_info": False,
                "error_on_fail": False,
            },
            "hessian_approximation": "exact",
            "max_iter": int(sqp_iterations),
            "tol_pr": float(tol),
            "tol_du": float(tol),
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "print_time": False,
            "error_on_fail": False,
        }
        sqp = ca.nlpsol(
            "steady_state_target_sqp", "sqpmethod", {"x": x, "p": p, "f": f, "g": g}, opts
        )
        self.solver = _SQPThenIPOPT(sqp, self.solver)

    def solve(self, *args, x_guess=None, u_guess=None, **kwargs):
        """:meth:`SteadyStateTarget.solve`; from a cold start whose result does not reach
        the setpoint, solved again from the nominal point and the lower cost kept."""
        cold = not self.has_guess
        first = super().solve(*args, x_guess=x_guess, u_guess=u_guess, **kwargs)
        if first.reachable or not cold:
            return first
        kept = None if self._guess is None else self._guess.copy()
        second = super().solve(*args, x_guess=self.x_nom, u_guess=self.u_nom, **kwargs)
        better = second.success and (
            not first.success or second.objective < first.objective - 1e-9 * abs(first.objective)
        )
        if better:
            return second
        self._guess = kept  # the first start's solution stays the next guess
        return first


class TargetCache:
    """Steady-state targets kept while their inputs stay within ``tolerance`` (a fraction
    of each input's scale); the inputs that must match exactly (the settings) in a tuple."""

    def __init__(self, tolerance: float, size: int = 32) -> None:
        self.tolerance, self.size = float(tolerance), int(size)
        self._entries: list[tuple[np.ndarray, tuple, SteadyStateResult]] = []
        self._keys: np.ndarray | None = None  # the entries' keys stacked, newest first
        self.solves = self.hits = 0

    def lookup(self, scaled: np.ndarray, exact: tuple) -> SteadyStateResult | None:
        """The newest kept target whose exact inputs equal ``exact`` and whose scaled
        inputs are all within the tolerance of ``scaled`` (one array operation over
        every entry), else None."""
        if not self._entries:
            return None
        near = np.abs(self._keys - scaled).max(axis=1, initial=0.0) <= self.tolerance
        for i in np.flatnonzero(near):
            _, other, result = self._entries[i]
            if other == exact:
                self.hits += 1
                return result
        return None

    def store(self, scaled: np.ndarray, exact: tuple, result: SteadyStateResult) -> None:
        """Count a solve; keep its result if it succeeded (a failed one is tried again)."""
        self.solves += 1
        if result.success:
            self._entries.insert(0, (scaled.copy(), exact, result))
            del self._entries[self.size :]
            self._keys = np.array([key for key, _, _ in self._entries])

    def clear(self) -> None:
        self._entries.clear()
        self._keys = None
