"""The tests' independent QP solver: Clarabel (an interior point method the controllers
never use), on ``min 0.5 w'Hw + q'w  s.t.  G w <= h`` with rows of infinite ``h`` left out."""

from __future__ import annotations

import clarabel
import numpy as np
import scipy.sparse as sp


def solve_with_clarabel(
    hess: np.ndarray,
    grad: np.ndarray,
    g: np.ndarray,
    h: np.ndarray,
    tol: float,
    max_iter: int | None = None,
):
    """Clarabel's solution (gap and feasibility tolerances ``tol``); fails the test unless
    the status is Solved."""
    keep = np.isfinite(h)
    opts = clarabel.DefaultSettings()
    opts.verbose = False
    opts.tol_gap_abs = opts.tol_gap_rel = opts.tol_feas = tol
    if max_iter is not None:
        opts.max_iter = max_iter
    sol = clarabel.DefaultSolver(
        sp.csc_matrix(np.triu(hess)),
        grad,
        sp.csc_matrix(g[keep]),
        h[keep],
        [clarabel.NonnegativeConeT(int(keep.sum()))],
        opts,
    ).solve()
    assert str(sol.status) == "Solved", sol.status
    return sol
