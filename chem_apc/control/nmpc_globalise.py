"""Globalisation of the nonlinear MPC's real-time iteration.

A real-time iteration (``rti``, ``rti_condensed``, ``sqp_rti``) takes one undamped
Newton-type step per sample from the shifted previous solution. That is right where the
previous solution is near this sample's optimum and wrong where it is not: from a cold
start, after a failed solve, right after the operator moved a target, or where the plant
is so curved that full Gauss-Newton steps cycle instead of shrinking. In those steps the
NLP is solved here by a globalised method instead: IPOPT (a filter line-search interior
point method) on the same NLP, warm-started from the best guess at hand, to convergence
(at most :data:`MAX_ITERATIONS` iterations). The real-time iterations go on from its
solution.

The triggers, each a :class:`Globaliser` ``reason``:

``cold start``
    no previous solution (the first step, or after :meth:`reset`);
``restart``
    the previous step failed, or this step's real-time iteration failed;
``targets moved``
    a setpoint, MV target or measured disturbance moved by more than
    ``target_tolerance`` times its scale since the previous step, or the settings (MV
    limits, rates, CV limits, weights) changed;
``residual``
    the KKT residual after the real-time iteration exceeds ``rti_residual_tolerance``.
    The QP's step meets the KKT conditions of the NLP's linearisation exactly; what is
    left at the new iterate is the linearisation's error. Its primal part is measured
    where it shows first: the shooting gaps (the dynamics' equality rows, scaled states)
    at the new iterate, ``max |x_k+1 - F(x_k, u_k)|``. Zero for a linear plant whatever
    the size of the step (the feedback of a large disturbance is exact there), large
    where the model's curvature made the step wrong, as in Gauss-Newton steps that
    cycle. ``rti_residual: newton`` measures the whole residual instead, as the size of
    the next Newton-type step from the new iterate (the Newton distance to the KKT
    point): one more QP a step, and on a noisy plant most steps then globalised (the
    chapter CSTR: a median step of 5-6 ms against under 1.5 ms);
``dual residual``
    (``rti_residual: dual``, the default; ``rti_condensed`` only) the gaps are within
    their tolerance, but the dual part of the KKT residual exceeds
    ``rti_dual_tolerance``: the reduced gradient of the Lagrangian at the new iterate,
    with the QP's multipliers of the bounds and inequality rows and the equalities' from
    its stationarity along the dynamics linearised at the new iterate, per move divided
    by the QP's Gauss-Newton curvature in it (the step it asks for, scaled units). The
    gaps see the linearisation's error only along the step taken: a move held at its
    bound takes no step, so where the plant's sensitivity to it changed (near washout,
    the MV's lower bound kept two steps longer than IPOPT, gaps below 4e-4) only the
    dual part shows it. Measured where the QP holds the first move (the one applied) at
    an MV or rate limit, elsewhere the gaps alone (a limit held later in the plan is
    checked when it becomes the first move); one CasADi call that returns the gaps too
    (:meth:`~chem_apc.control.rti_condensed.CondensedRTIBackend.kkt_residual`: reverse
    sweeps over the stages, no extra QP).

With ``rti_globalisation: none`` nothing of this runs (the real-time iteration alone, a
cold start iterated as before).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from chem_apc.casadi_buffer import BufferedFunction, largest_magnitude
from chem_apc.control.nlp_backends import NLPBackendSettings, NLPSolution, build_nlp_backend

RTI_BACKENDS = ("rti", "rti_condensed", "sqp_rti")
"""The backends that take one step per sample and are globalised."""
MAX_ITERATIONS = 200
"""IPOPT iterations of one globalised solve (a failing step's time is bounded by them;
the user plants of the tests converge in 8 to 40)."""
CSE = {"cse": True}
INACTIVE_MULTIPLIER = 1e-7
"""IPOPT's multipliers below this fraction of the largest are set to zero: an interior
point's never are exactly, and the active-set QP of the next real-time iteration reads
a non-zero multiplier as an active constraint."""


class Globaliser:
    """Decides when a step is globalised and solves it (see the module docstring).

    Args:
        nlp: the NLP (an ``nlpsol`` dict) of the real-time iteration.
        equality: which rows of ``nlp["g"]`` are the dynamics' equalities (``= 0``).
        backend: the settings' backend name; only :data:`RTI_BACKENDS` are globalised.
        mode: ``ipopt`` or ``none``.
        residual_tolerance: largest RTI step (scaled inf-norm) accepted as it is.
        tolerance: ``target_tolerance`` (fraction of the scale).
        key_scale: the scales of the monitored inputs (setpoints, MV targets, measured
            disturbances), in the order of :meth:`reason`'s ``key``.
        max_iterations: the settings' solver iteration limit (IPOPT gets the lower of
            it and :data:`MAX_ITERATIONS`).
        measure: ``gaps`` (the shooting gaps), ``dual`` (the gaps and the dual residual,
            ``rti_condensed`` only: elsewhere the gaps) or ``newton`` (also the next QP
            step's size): ``rti_residual``.
        dual_tolerance: largest dual residual accepted as it is (``rti_dual_tolerance``).
        solver: the backend (``dual`` builds its KKT-residual function here).
        first_move: the NLP variables whose bounds are the first move's limits (its MV
            limits and rate limits): the dual residual is measured only where the real-time
            iteration holds the first move at one of them (a non-zero multiplier); None:
            at every step.
    """

    def __init__(
        self,
        nlp: dict,
        equality: np.ndarray,
        backend: str,
        mode: str,
        residual_tolerance: float,
        tolerance: float,
        key_scale: np.ndarray,
        max_iterations: int = MAX_ITERATIONS,
        measure: str = "gaps",
        dual_tolerance: float = 1e-2,
        solver=None,
        first_move: np.ndarray | None = None,
    ) -> None:
        self.enabled = backend in RTI_BACKENDS and mode == "ipopt"
        # (sqp_rti has no separate QP step to take: its residual is the gaps alone; the
        # dual residual needs the condensed backend's equality structure)
        usable = {"newton": ("rti", "rti_condensed"), "dual": ("rti_condensed",)}
        self.measure = measure if backend in usable.get(measure, RTI_BACKENDS) else "gaps"
        if self.measure == "dual" and not hasattr(solver, "enable_dual_residual"):
            self.measure = "gaps"  # (no backend given to compute it)
        if self.enabled and self.measure == "dual":
            solver.enable_dual_residual()
        self._nlp = {k: nlp[k] for k in ("x", "p", "f", "g")}
        self._solver = None
        self._max_iterations = min(int(max_iterations), MAX_ITERATIONS)
        rows = np.flatnonzero(np.asarray(equality, bool)).tolist()
        # the largest gap, max |g_eq|, as the function's one output (no NumPy reduction)
        zero = ca.SX.sym("zero")
        largest = largest_magnitude(nlp["g"][rows], zero)
        gaps = ca.Function("shooting_gaps", [nlp["x"], nlp["p"], zero], [largest], CSE)
        self._gaps = BufferedFunction(gaps) if self.enabled else None
        if self.enabled:  # built here, not in the first (cold-start) step
            settings = NLPBackendSettings("ipopt", max_iterations=self._max_iterations)
            self._solver = build_nlp_backend("nmpc_globalised", self._nlp, settings)
        self.last_residual = float("nan")
        """The KKT residual of the last real-time iteration (its shooting gaps; with
        ``newton``, the larger of them and the next step)."""
        self.last_dual = float("nan")
        """With ``dual``: the dual residual of the last real-time iteration (NaN where the
        gaps already exceeded their tolerance)."""
        self.residual_tolerance = float(residual_tolerance)
        self.dual_tolerance = float(dual_tolerance)
        self.first_move = None if first_move is None else np.asarray(first_move, int)
        """The NLP variables whose bounds hold the first move at a limit (the dual residual
        is measured only where one of their multipliers is non-zero); None: every step."""
        self.tolerance = float(tolerance)
        self._key_scale = np.asarray(key_scale, float)
        self._moved_by = self.tolerance * self._key_scale  # a move beyond: targets moved
        self._last_key: np.ndarray | None = None
        self.settings_changed = False
        self.counts: dict[str, int] = {}
        """Globalised solves per reason, since the controller was built."""

    def retune(
        self,
        residual_tolerance: float,
        tolerance: float,
        changed: bool,
        dual_tolerance: float | None = None,
    ) -> None:
        """New tolerances; with ``changed`` (a limit or weight moved) the next step
        counts as moved targets."""
        self.residual_tolerance, self.tolerance = float(residual_tolerance), float(tolerance)
        self._moved_by = self.tolerance * self._key_scale
        if dual_tolerance is not None:
            self.dual_tolerance = float(dual_tolerance)
        self.settings_changed = self.settings_changed or bool(changed)

    def reason(self, cold: bool, failed_before: bool, key: np.ndarray) -> str:
        """Why this step is globalised before any real-time iteration ('' if not);
        ``key`` is this step's setpoints, MV targets and measured disturbances."""
        last, self._last_key = self._last_key, np.array(key, float)
        changed, self.settings_changed = self.settings_changed, False
        if not self.enabled:
            return ""
        if cold:
            return "restart" if failed_before else "cold start"
        if changed:
            return "targets moved"
        if last is not None and last.shape == key.shape:
            # (NaN, a stale value, is not a move; one comparison with the scaled tolerance)
            if (np.abs(key - last) > self._moved_by).any():
                return "targets moved"
        return ""

    def residual_reason(self, sol: NLPSolution, p, bounds, backend) -> str:
        """Why the real-time iteration's result ``sol`` is globalised after all ('' if
        not): ``residual`` where its KKT residual exceeds ``residual_tolerance`` (a
        non-finite one does): the shooting gaps, with ``measure`` ``newton`` the next
        Newton-type step from it as well; with ``dual``, ``dual residual`` where the gaps
        are within it but the dual residual exceeds ``dual_tolerance`` (measured where the
        first move is held at a limit, see ``first_move``)."""
        if not self.enabled:
            return ""
        first = self.first_move
        if self.measure == "dual" and (first is None or np.count_nonzero(sol.lam_x[first])):
            self.last_residual, self.last_dual = backend.kkt_residual(
                sol.x, p, sol.lam_x, sol.lam_g
            )
            if not self.last_residual <= self.residual_tolerance:
                self.last_dual = float("nan")
                return "residual"
            return "" if self.last_dual <= self.dual_tolerance else "dual residual"
        self.last_residual = float(self._gaps(sol.x, p, 0.0)[0][0])
        self.last_dual = float("nan")
        if self.measure == "newton" and self.last_residual <= self.residual_tolerance:
            step = backend._step(sol.x, sol.lam_x, sol.lam_g, p, bounds)
            newton = float(np.max(np.abs(step[2]), initial=0.0)) if step[1] else np.inf
            self.last_residual = max(self.last_residual, newton)
        return "" if self.last_residual <= self.residual_tolerance else "residual"

    def solve(self, reason: str, w0, lam_x, lam_g, p, bounds) -> NLPSolution:
        """The NLP by IPOPT from ``w0`` (and the multipliers given); counted under
        ``reason``. The result's multipliers of inactive constraints are zero."""
        self.counts[reason] = self.counts.get(reason, 0) + 1
        lbx, ubx, lbg, ubg = bounds
        sol = self._solver.solve(np.clip(w0, lbx, ubx), lam_x, lam_g, p, lbx, ubx, lbg, ubg)
        if sol.success:
            for lam in (sol.lam_x, sol.lam_g):
                lam[np.abs(lam) < INACTIVE_MULTIPLIER * np.abs(lam).max(initial=1.0)] = 0.0
        sol.status = f"globalised ({reason}): ipopt {sol.status}"
        return sol
