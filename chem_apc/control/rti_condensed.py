"""Condensed real-time iteration: one Gauss-Newton SQP step per sample, states condensed out.

The backend ``rti_condensed`` of :mod:`chem_apc.control.nlp_backends`. It takes the same
NLP as ``rti`` (a multiple-shooting NLP whose equality rows each define one variable that
comes later in the vector, ``x_k+1 - F(x_k, u_k) = 0``, as :mod:`chem_apc.control.nmpc_nlp`
builds it) and solves the same Gauss-Newton QP in fewer variables:

1. the linearised equalities ``C_S dS + C_F dF = b - c`` are solved for the variables
   ``S`` they define (``C_S`` is lower triangular with a constant diagonal: forward
   substitution, built once as CasADi expressions, so that only structural non-zeros
   are computed), giving ``dw = t + T dF`` in the other variables ``F`` (moves, slacks,
   and the initial stage, which its bounds fix);
2. one CasADi call, through a zero-copy buffer, returns ``J_r T`` (the condensed
   residual Jacobian), the condensed gradient ``T' (grad f + H t)``, the rows ``T_S`` and
   ``J_g,I T`` of the bounds of ``S`` and of the inequality rows, and their offsets;
3. the dense QP in ``dF`` (Hessian ``2 (J_r T)' (J_r T) + eps I``; variables whose bounds
   are equal held as equalities) is solved by DAQP, a dual active-set solver that ends at
   an exact optimum (exit flag 1) or says why not, warm-started with the active set of
   the shifted previous multipliers;
4. ``dw`` and the QP's multipliers are expanded to the NLP's variables and rows. The
   equalities' multipliers are left at zero: the next iteration's warm start reads only
   the bounds' and the inequalities' (and the Gauss-Newton Hessian none), and computing
   them (``C_S' lam_E = -dL/dS``, a second CasADi call of some 17,000 instructions) was
   a tenth of the step. :meth:`CondensedRTIBackend.equality_multipliers` computes them
   on request.

:meth:`CondensedRTIBackend.kkt_residual` (built by ``enable_dual_residual``, for the
globalisation's ``rti_residual: dual``) returns, at the new iterate, the shooting gaps and
the dual residual: the Lagrangian's reduced gradient in the moves (the equalities'
multipliers by reverse sweeps over the stages, from its stationarity in the variables
they define), over the last QP's curvature in each move; one CasADi call.

The parameter vector ``p`` is passed through as it is: nothing here depends on its layout.
The soft limits stay as the NLP states them (slacks with an exact L1 penalty), so the
condensed QP has the optimum of the sparse one (regularised by ``eps`` in ``F`` instead of
in every variable).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
from scipy.linalg.blas import dsyrk

from chem_apc.casadi_buffer import BufferedFunction, largest_magnitude
from chem_apc.control.nlp_backends import NLPBackendSettings, RTIBackend, register_nlp_backend
from chem_apc.control.rti_condensed_qp import DAQP_SETTINGS, EQUALITY, CondensedQP, sense_of
from chem_apc.errors import ConfigError

CSE = {"cse": True}
"""The per-step functions built with CasADi's common-subexpression elimination: the same
operations on the same inputs, about 12 % fewer instructions to interpret (the condensed
function has some 30,000)."""

COLD_START_STEPS = 50
"""At most this many SQP steps from a cold start (``max_iterations`` above it is the
solvers' limit in the settings, meant for IPOPT: the nonlinear MPC caps ``rti`` alike)."""


def defined_variables(jac_g: ca.SX, equality: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each equality row of ``jac_g`` (rows where ``equality``), the variable it
    defines: the last variable in the row, which must enter with a constant non-zero
    coefficient and be defined by no other row. Returns the equality rows and their
    variables, ordered by variable (``C_S`` is then lower triangular).

    Raises:
        ConfigError: if the equalities are not of that form.
    """
    rows, cols = (np.asarray(v, int) for v in jac_g.sparsity().get_triplet())
    eq_rows = np.flatnonzero(equality)
    last = np.full(jac_g.shape[0], -1)
    np.maximum.at(last, rows, cols)
    pivots = last[eq_rows]
    problem = ""
    if np.any(pivots < 0):
        problem = "an equality row has no variable"
    elif len(np.unique(pivots)) != len(pivots):
        problem = "two equality rows end at the same variable"
    else:
        for i, j in zip(eq_rows, pivots):
            entry = jac_g[int(i), int(j)]
            if not entry.is_constant() or float(entry) == 0.0:
                problem = f"row {i} does not define variable {j} with a constant coefficient"
                break
    if problem:
        raise ConfigError(
            "nlp_solver 'rti_condensed' needs a multiple-shooting NLP in stage order (each "
            f"equality x_k+1 - F(x_k, u_k) = 0 defines its x_k+1): {problem}; use 'rti'"
        )
    order = np.argsort(pivots)
    return eq_rows[order], pivots[order]


def _levels(jac_g: ca.SX, rows: np.ndarray, defined: np.ndarray) -> list[np.ndarray]:
    """The equality ``rows`` (each defining the variable ``defined`` of the same index,
    ordered by it, as :func:`defined_variables` returns them) in levels: a row is in
    level 0 if its variable enters no other equality row, else one level above the
    highest row it enters. A level's variables enter only rows of earlier levels."""
    r, c = (np.asarray(v, int) for v in jac_g.sparsity().get_triplet())
    position = np.full(jac_g.shape[0], -1)
    position[rows] = np.arange(len(rows))
    column = np.full(jac_g.shape[1], -1)
    column[defined] = np.arange(len(defined))
    keep = (position[r] >= 0) & (column[c] >= 0)
    enters = [[] for _ in rows]  # per row (by index): the rows its variable enters
    for i, j in zip(column[c[keep]], position[r[keep]]):
        if i != j:
            enters[i].append(j)
    level = np.zeros(len(rows), int)
    for i in reversed(range(len(rows))):  # (a variable enters only later rows)
        if enters[i]:
            level[i] = 1 + max(level[j] for j in enters[i])
    return [np.flatnonzero(level == k) for k in range(level.max(initial=-1) + 1)]


def _forward(lower: ca.SX, rhs: ca.SX) -> ca.SX:
    """``lower^-1 rhs`` by forward substitution on the structural non-zeros."""
    rows = []
    for i in range(lower.shape[0]):
        acc = rhs[i, :]
        row = lower[i, :]
        for j in row.sparsity().get_col():
            if j < i:
                acc = acc - row[0, j] * rows[j]
        rows.append(acc / lower[i, i])
    return ca.vertcat(*rows)


def _backward(lower: ca.SX, rhs: ca.SX) -> ca.SX:
    """``lower'^-1 rhs`` (``rhs`` a column) by backward substitution."""
    n, upper = lower.shape[0], lower.T
    out: list = [None] * n
    for i in reversed(range(n)):
        acc = rhs[i]
        row = upper[i, :]
        for j in row.sparsity().get_col():
            if j > i:
                acc = acc - row[0, j] * out[j]
        out[i] = acc / upper[i, i]
    return ca.vertcat(*out)


class _Scatter:
    """A sparse CasADi matrix's non-zeros (column-major) written into a dense array kept
    between calls (its structural zeros are never written, so they stay zero); with
    ``transposed`` the array is held as the transpose in C order, i.e. the matrix itself
    in Fortran order, as BLAS wants it. The array is overwritten by the next call."""

    def __init__(self, matrix: ca.SX, transposed: bool = False) -> None:
        rows, cols = (np.asarray(v, np.intp) for v in matrix.sparsity().get_triplet())
        shape = matrix.shape
        if transposed:
            self._dense = np.zeros((shape[1], shape[0]))
            self._index = cols * shape[0] + rows
        else:
            self._dense = np.zeros(shape)
            self._index = rows * shape[1] + cols
        self._flat = self._dense.reshape(-1)  # (a view)
        self._transposed = transposed

    def __call__(self, nonzeros: np.ndarray) -> np.ndarray:
        self._flat[self._index] = nonzeros
        return self._dense.T if self._transposed else self._dense


class CondensedRTIBackend(RTIBackend):
    """Real-time iteration with the states condensed out (see the module docstring).

    The cold start (``cold=True``) repeats the step until it is below ``STEP_TOL`` (at
    most :data:`COLD_START_STEPS` steps), as
    :class:`~chem_apc.control.nlp_backends.RTIBackend` does; ``qp_size`` holds the
    variables and general rows of the last dense QP.
    """

    def __init__(self, label: str, nlp: dict, s: NLPBackendSettings) -> None:
        self._check(nlp, s)
        x, p, f, g, r = nlp["x"], nlp["p"], nlp["f"], nlp["g"], nlp["residual"]
        equality = np.asarray(nlp["equality"], bool)
        jac_g, jac_r = ca.jacobian(g, x), ca.jacobian(r, x)
        E, S = defined_variables(jac_g, equality)
        n, m = int(x.shape[0]), int(g.shape[0])
        F, ineq = np.setdiff1d(np.arange(n), S), np.flatnonzero(~equality)
        self.n, self.m, self._E, self._S, self._I = n, m, E, S, ineq
        self._row_at = np.concatenate([S, n + ineq])  # QP rows in [w, g]
        self.eps = float(s.options.get("hessian_regularization", 1e-6))
        el, sl, fl, il = (v.tolist() for v in (E, S, F, ineq))
        b = ca.SX.sym("b", len(E))  # the equalities' right-hand side
        cs = jac_g[el, sl]
        z = _forward(cs, ca.horzcat(b - g[el], -jac_g[el, fl]))
        t_s, T_s = z[:, 0], z[:, 1:]  # dS = t_s + T_s dF
        # QP variables with a residual first: the Gauss-Newton Hessian is then one dense
        # block and eps I (the others, the soft limits' slacks, enter the cost linearly)
        jrt = jac_r[:, sl] @ T_s + jac_r[:, fl]
        with_residual = np.diff(np.asarray(jrt.sparsity().colind())) > 0
        order = np.concatenate([np.flatnonzero(with_residual), np.flatnonzero(~with_residual)])
        F, fl = F[order], F[order].tolist()
        T_s, jrt = T_s[:, order.tolist()], jrt[:, order[: with_residual.sum()].tolist()]
        self._F, self._nf, self._nl = F, len(F), int(with_residual.sum())
        self._linear = np.arange(len(F)) >= self._nl
        grad = ca.gradient(f, x)
        r_t = jac_r[:, sl] @ t_s
        g_t = grad + 2 * (jac_r.T @ r_t)
        q = T_s.T @ g_t[sl] + g_t[fl]
        jgi = jac_g[il, :]
        a_rows = ca.vertcat(T_s, jgi[:, sl] @ T_s + jgi[:, fl])
        offset = ca.vertcat(t_s, g[il] + jgi[:, sl] @ t_s)
        # structural non-zeros only (half of a dense output is zeros): scattered into
        # dense arrays whose other entries stay zero
        self._jrt = _Scatter(jrt, transposed=True)
        self._rows = _Scatter(a_rows)
        self._cut = np.cumsum([jrt.nnz(), len(F), a_rows.nnz(), a_rows.shape[0]])
        condensed = ca.Function(
            f"{label}_condensed",
            [x, p, b],
            [ca.vertcat(ca.vec(jrt), ca.densify(q), ca.vec(a_rows), ca.densify(offset))],
            CSE,
        )
        self._multiplier_fn = self._multiplier_function(label, (x, p, g, grad, jac_g, jac_r))
        self._kkt_parts = (label, x, p, g, grad, jac_g, s.compile)
        self._kkt = None  # the dual residual's function, built by enable_dual_residual
        self._objective = ca.Function(f"{label}_objective", [x, p], [f])
        if s.compile:
            from chem_apc.control.codegen import compiled

            condensed, self._objective = compiled(condensed), compiled(self._objective)
            self._multiplier_fn = compiled(self._multiplier_fn)
        self._condensed = BufferedFunction(condensed)
        self._mult = BufferedFunction(self._multiplier_fn)
        self._objective_buffer = BufferedFunction(self._objective)
        self.daqp_settings = {
            **DAQP_SETTINGS,
            "iter_limit": int(s.qp_max_iterations),
            **{k: v for k, v in s.options.items() if k != "hessian_regularization"},
        }
        self.max_iterations = min(int(s.max_iterations), COLD_START_STEPS)
        self.name = "rti_condensed/daqp" + ("/compiled" if s.compile else "")
        self.qp_iterations = 0
        self.qp_size = (0, 0)
        self.qp_stage = ""
        self._last_qp: tuple | None = None  # the last QP's fixed variables and Hessian

    @staticmethod
    def _check(nlp: dict, s: NLPBackendSettings) -> None:
        if s.hessian != "gauss-newton":
            raise ConfigError("nlp_solver 'rti_condensed' uses the Gauss-Newton Hessian only")
        if nlp.get("residual") is None or nlp.get("equality") is None:
            raise ConfigError(
                "nlp_solver 'rti_condensed' needs the cost's residual and the NLP's "
                "'equality' vector (a stage-ordered NLP)"
            )
        if s.qp_solver not in ("daqp", "hpipm"):
            raise ConfigError(
                f"qp_solver '{s.qp_solver}' is not used by 'rti_condensed' (its dense QP is "
                "solved by DAQP): leave qp_solver at its default or set 'daqp'"
            )

    def _multiplier_function(self, label: str, parts: tuple) -> ca.Function:
        """``(x, p, dw, lam_x, lam_g without the equalities) -> lam_g of the equalities``
        from the stationarity of the QP's Lagrangian in ``S``."""
        x, p, _, grad, jac_g, jac_r = parts
        n, m = self.n, self.m
        dw, lam_x, lam_g = ca.SX.sym("dw", n), ca.SX.sym("lx", n), ca.SX.sym("lg", m)
        stat = grad + 2 * (jac_r.T @ (jac_r @ dw)) + jac_g.T @ lam_g + lam_x
        sl, el = self._S.tolist(), self._E.tolist()
        lam_e = _backward(jac_g[el, sl], -stat[sl])  # (eps regularises F only)
        return ca.Function(f"{label}_eq_multipliers", [x, p, dw, lam_x, lam_g], [lam_e], CSE)

    def enable_dual_residual(self) -> None:
        """Builds the function of :meth:`kkt_residual` (once; 0.1 s on the chapter CSTR)."""
        if self._kkt is not None:
            return
        label, x, p, g, grad, jac_g, compile_ = self._kkt_parts
        n, m = self.n, self.m
        lam_x, lam_g = ca.SX.sym("lx", n), ca.SX.sym("lg", m)
        el = self._E.tolist()
        fl, il = self._F[: self._nl].tolist(), self._I.tolist()
        # the Lagrangian's gradient without the equalities' multipliers; then theirs from
        # its stationarity in S, by reverse sweeps over the equality rows in levels (a
        # row's variable enters only rows of earlier levels, the stages of the shooting
        # backwards): each level's multipliers from the gradient so far, and their
        # product with the level's rows added to it
        stat = grad + lam_x
        if il:
            stat = stat + ca.jtimes(g[il], x, lam_g[il], True)
        for level in _levels(jac_g, self._E, self._S):
            rows, defined = self._E[level].tolist(), self._S[level].tolist()
            diag = ca.vertcat(*(jac_g[i, j] for i, j in zip(rows, defined)))
            lam = -stat[defined] / diag
            stat = stat + ca.jtimes(g[rows], x, lam, True)
        weight = ca.SX.sym("w", len(fl))  # 1 / the Hessian's diagonal; 0: left out
        zero = ca.SX.sym("zero")  # (0.0 at every call: non-finite entries show)
        primal = largest_magnitude(g[el], zero)
        dual = largest_magnitude(stat[fl] * weight, zero)
        inputs = [x, p, lam_x, lam_g, weight, zero]
        fn = ca.Function(f"{label}_kkt_residual", inputs, [primal, dual], CSE)
        if compile_:
            from chem_apc.control.codegen import compiled

            fn = compiled(fn)
        self._kkt = BufferedFunction(fn)

    @property
    def inverse_curvature(self) -> np.ndarray:
        """1 / the diagonal of the last QP's Hessian in the variables with a residual (the
        first of the QP's variables: the moves)."""
        if self._last_qp is None:
            return np.ones(self._nl)
        return 1.0 / self._last_qp[1].diagonal()[: self._nl]

    def kkt_residual(self, x, p, lam_x, lam_g) -> tuple[float, float]:
        """(primal, dual) part of the KKT residual at ``x`` with the multipliers of the
        bounds and inequality rows ``lam_x``, ``lam_g`` (as :meth:`_step` returns them),
        the dual one over the last QP's moves and curvature:

        - primal: the shooting gaps, the inf-norm of the equality rows at ``x``;
        - dual: the reduced gradient of the Lagrangian at ``x`` (the equalities'
          multipliers from its stationarity in the variables they define, so that the
          gradient is the one along the linearised dynamics at ``x``) in each move whose
          box is not a point, divided by that move's diagonal of the last QP's Hessian:
          the size of the Newton-type step it asks for, in the same scaled units as the
          gaps (``inf``-norm). The slacks (linear cost, no curvature) and the fixed
          variables (the initial stage, the moves after ``Nc``) are left out.

        Needs :meth:`enable_dual_residual` first."""
        if self._last_qp is None:
            weight = np.zeros(self._nl)
        else:  # 1 / the curvature of each free move, 0 for a fixed one
            fixed, hess = self._last_qp
            weight = (~fixed[: self._nl]) / hess.diagonal()[: self._nl]
        out = self._kkt(x, p, lam_x, lam_g, weight, 0.0)
        return float(out[0][0]), float(out[1][0])

    def objective(self, x: np.ndarray, p: np.ndarray) -> float:
        return float(self._objective_buffer(x, p)[0][0])

    # ------------------------------------------------------------------ one step
    def _step(self, x, lam_x, lam_g, p, bounds) -> tuple:
        """(status, ok, dx, lam_x, lam_g) of the condensed QP at ``x``."""
        lbx, ubx, lbg, ubg = (np.asarray(v, float) for v in bounds)
        S, F, E, nf = self._S, self._F, self._E, self._nf
        try:
            out = self._condensed(x, p, lbg[E])[0]
        except RuntimeError as exc:  # evaluation errors inside CasADi
            return (f"exception: {exc}", False)
        if not np.isfinite(out).all():
            return ("non-finite model evaluation", False)
        a, b, c, d = self._cut
        jrt = self._jrt(out[:a])
        q = out[a:b]
        rows = self._rows(out[b:c])
        t_s, base_i = out[c : c + len(S)], out[c + len(S) : d]
        hess = self._hessian(jrt)
        # rows: the bounds of S, then the inequality rows (one gather from [w, g])
        offset = np.concatenate([x[S] + t_s, base_i])
        lo = np.concatenate([lbx, lbg])[self._row_at] - offset
        hi = np.concatenate([ubx, ubg])[self._row_at] - offset
        box = (lbx[F] - x[F], ubx[F] - x[F])
        # every row, those with no finite side too (a copy of the bounded ones cost more)
        qp = CondensedQP(hess, q, box, rows, lo, hi, self._linear, self.daqp_settings)
        self.qp_size = (nf, int(np.count_nonzero(qp.bounded)))
        fixed = box[0] == box[1]
        box_sense, row_sense = self._warm_sense(lam_x, lam_g, fixed)
        res = qp.solve(box_sense, row_sense)
        self.qp_iterations += qp.iterations
        self.qp_stage = res.stage
        if res.status != "optimal":
            return (f"QP ({res.stage}): DAQP {res.status}", False)
        self._last_qp = (fixed, hess)  # (for kkt_residual)
        dy = res.y
        dw = np.empty(self.n)
        dw[F], dw[S] = dy, t_s + rows[: len(S)] @ dy
        new_lx, new_lg = self._multipliers(res.lam_box, res.lam_rows)
        return ("Solve_Succeeded", True, dw, new_lx, new_lg)

    def _hessian(self, jrt: np.ndarray) -> np.ndarray:
        """``2 jrt' jrt + eps I`` in the variables with a residual, ``eps I`` in the others
        (BLAS syrk: half the products of a general product, and single-threaded at this
        size, so that it never waits for a busy core)."""
        nl, nf = self._nl, self._nf
        hess = np.zeros((nf, nf))
        if nl == 0:
            hess.flat[:: nf + 1] = self.eps
            return hess
        upper = dsyrk(2.0, jrt, trans=1)  # the upper triangle; the lower one zero
        top = hess[:nl, :nl]
        np.add(upper, upper.T, out=top)  # (one pass: cheaper than a triangle gather here)
        top.flat[:: nl + 1] *= 0.5  # the diagonal counted twice (exact: x 2 x 0.5)
        hess.flat[:: nf + 1] += self.eps
        return hess

    def _warm_sense(self, lam_x, lam_g, fixed) -> tuple[np.ndarray, np.ndarray]:
        """DAQP's constraint types for the box and the rows: equalities for the fixed
        variables; the constraints whose (shifted) previous multiplier is non-zero marked
        active on that side."""
        lam = np.concatenate([lam_x, lam_g])
        box_sense, row_sense = sense_of(lam[self._F]), sense_of(lam[self._row_at])
        box_sense[fixed] = EQUALITY
        return box_sense, row_sense

    def _multipliers(self, lam_box, lam_rows):
        """The QP's multipliers on the NLP's bounds and inequality rows (CasADi's sign:
        positive at an upper bound); the equality rows' zero (see the module docstring)."""
        lam = np.zeros(self.n + self.m)
        lam[self._F] = lam_box
        lam[self._row_at] = lam_rows
        return lam[: self.n], lam[self.n :]

    def equality_multipliers(self, x, p, dw, lam_x, lam_g) -> np.ndarray:
        """``lam_g`` with the equality rows' multipliers of the QP at ``x`` filled in, from
        its step ``dw`` and the other multipliers (as :meth:`_step` returns them): the
        stationarity of the QP's Lagrangian in the variables the equalities define."""
        full = np.array(lam_g, float)
        full[self._E] = self._mult(x, p, dw, lam_x, full)[0]
        return full


@register_nlp_backend("rti_condensed")
def _rti_condensed(label: str, nlp: dict, s: NLPBackendSettings) -> CondensedRTIBackend:
    return CondensedRTIBackend(label, nlp, s)
