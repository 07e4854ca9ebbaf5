"""Steady-state target calculation for offset-free linear MPC.

Given the disturbance estimate ``p`` (followed by the measured disturbances, known
inputs of the model: ``aug.Bm``, ``aug.Dm``), find the steady state ``(x_s, u_s)`` of the
augmented deviation model whose CVs equal the setpoints, with ``u_s`` inside the hard MV
limits and the CVs inside their soft limits. When no such point exists the closest
reachable one is taken: weighted least squares of ``(y_s - r) / scale`` with the CV
weights, MV limits hard, soft CV limits with an exact (L1) penalty.

Two paths, both built once:

* exact: the equality system ``[I - A, -B; C_cv, D_cv] [x_s; u_s] = rhs`` solved by a
  pre-computed weighted pseudo-inverse (closest, in scaled units, to the stated
  reference: the nominal state and ``u_ref``, the MV targets or the nominal input);
  taken when the system has full row rank and the solution is within every limit;
* otherwise a small QP over scaled ``[x_s, u_s, e, s]`` (``e``: scaled CV error,
  ``s``: scaled soft-limit violation), updated in place each call, solved by
  :class:`~chem_apc.control.exact_qp.QPInstance`: OSQP (polished, warm-started), its
  solution accepted only with a KKT certificate to 1e-8, else DAQP (dual active set,
  exact) on the same QP.

The exact path makes a reachable target exact to rounding, which offset-free tracking
to 1e-6 needs; the QP path is certified to the same order.

A target is computed again only when its inputs change: the last few results are kept
with their inputs (disturbance estimate, setpoints, reference, active CVs) and reused
while every input is within :data:`CACHE_TOL` of the cached one, in scaled units; a
change of limits or weights (:meth:`SteadyStateTarget.update_limits`) empties the cache.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chem_apc.control.exact_qp import INF, QPInstance
from chem_apc.estimation.kalman import AugmentedModel

REGULARISATION = 1e-6
"""Weight of the scaled distance to the reference (makes the QP strictly convex)."""
STATE_REFERENCE_WEIGHT = 1e-6
"""Weight of the states' scaled distance to nominal relative to the inputs' distance to
``u_ref``: among equally good targets the inputs pick (MV targets win), the states follow."""
SOFT_QUADRATIC = 0.1
"""Quadratic soft-limit weight, as a fraction of the L1 weight (scaled violation)."""
REACHED_TOL = 1e-6
"""Largest scaled CV error still counted as 'setpoint reached'."""
TARGET_ADMM_ITERATIONS = 500
"""OSQP's budget on the target QP before DAQP takes over (it finds the active set in
tens of iterations when it finds it at all)."""
CACHE_TOL = 1e-10
"""Largest change of an input (scaled: setpoints by the CV scale, the reference by the
MV scale, each disturbance by its largest effect on a scaled steady-state equation)
that reuses a cached target."""
CACHE_SIZE = 4
"""Targets kept (a previewed setpoint trajectory needs one per distinct row)."""


@dataclass
class TargetResult:
    """A steady-state target in deviation variables (``ok`` False: QP failed)."""

    x: np.ndarray
    u: np.ndarray
    y: np.ndarray
    reachable: bool
    ok: bool = True
    message: str = ""


@dataclass
class TargetLimits:
    """Tunable data of the target problem, in deviation units.

    Attributes:
        u_lower, u_upper: hard MV limits (nu).
        y_lower, y_upper: soft CV limits (ncv, may be infinite).
        cv_weights: weight per CV on its scaled error.
        soft_weight: L1 weight on the scaled soft-limit violation.
    """

    u_lower: np.ndarray
    u_upper: np.ndarray
    y_lower: np.ndarray
    y_upper: np.ndarray
    cv_weights: np.ndarray
    soft_weight: float


class SteadyStateTarget:
    """Target calculator for the augmented model ``aug`` and the CVs ``cv_index``.

    Args:
        aug: augmented deviation model.
        cv_index: output rows that are controlled.
        x_scale, u_scale, y_scale: characteristic magnitudes (model units).
        limits: the tunable data.
        max_iterations: iteration limit of each QP solver (OSQP's at most
            :data:`TARGET_ADMM_ITERATIONS`).
    """

    def __init__(
        self,
        aug: AugmentedModel,
        cv_index: np.ndarray,
        x_scale: np.ndarray,
        u_scale: np.ndarray,
        y_scale: np.ndarray,
        limits: TargetLimits,
        max_iterations: int,
    ) -> None:
        self.aug = aug
        nx, nu = aug.nx, aug.nu
        self.ncv = len(cv_index)
        self.sx, self.su, self.sy = x_scale, u_scale, y_scale
        self.a_xx = aug.A[:nx, :nx]
        # the estimated disturbances and the measured ones enter the steady state alike
        self.a_xp = np.hstack([aug.A[:nx, nx:], aug.Bm[:nx]])
        self.b_x = aug.B[:nx]
        self.c_x = aug.C[cv_index, :nx]
        self.c_p = np.hstack([aug.C[cv_index, nx:], aug.Dm[cv_index]])
        self.n_known = self.a_xp.shape[1]
        """Entries of ``p`` in :meth:`compute`: ``aug.nd`` estimated, ``aug.nm`` measured."""
        self.d_cv = aug.D[cv_index]
        self.c_off = aug.offset[:nx]
        self._scale = np.concatenate([x_scale, u_scale])
        self._ref_stretch = np.concatenate(
            [np.full(len(x_scale), STATE_REFERENCE_WEIGHT**-0.5), np.ones(len(u_scale))]
        )
        self._maps: dict[tuple[bool, ...], tuple | None] = {}
        self._all_active = np.ones(self.ncv, bool)
        self._all_maps = self._maps_for(self._all_active)
        self.full_rank = self._all_maps is not None
        self.limits = limits
        self._limit_vectors()
        self._build_qp(max_iterations)
        self.last = TargetResult(np.zeros(nx), np.zeros(nu), np.zeros(self.ncv), True)
        effect = np.vstack([self.a_xp / x_scale[:, None], self.c_p / y_scale[:, None]])
        self._input_scale = np.concatenate(
            [np.abs(effect).max(axis=0, initial=0.0), 1.0 / y_scale, 1.0 / u_scale]
        )
        self._cache: list[tuple[tuple[bool, ...], np.ndarray, TargetResult]] = []
        self._cached_inputs = np.zeros((0, len(self._input_scale)))  # the cache's, stacked
        self.solves = 0
        """Targets computed (not taken from the cache) since construction."""

    # ------------------------------------------------------------------ QP
    def _maps_for(self, active: np.ndarray) -> tuple | None:
        """``[x; u; y] = W_ref ref + W_r r_a + W_p p + w_0`` of the exact path for the CVs
        in the objective (``active``), or None when that system is not of full row rank.

        The exact target is ``z = S (zeta_ref + M_s^+ (b - M_s zeta_ref))`` with
        ``zeta_ref = S^-1 ref`` and ``b = [A_xp p + c; r_a - C_p,a p]``: linear in
        ``ref``, ``r`` and ``p``. ``y`` is every CV (those out of the objective as
        predicted at the target). Computed once per set of active CVs.
        """
        key = tuple(np.asarray(active, bool).tolist())
        if key not in self._maps:
            self._maps[key] = self._exact_maps(np.asarray(active, bool))
        return self._maps[key]

    def _exact_maps(self, act: np.ndarray) -> tuple | None:
        nx, nu, _ = self._sizes()
        nact = int(act.sum())
        m = np.block([[np.eye(nx) - self.a_xx, -self.b_x], [self.c_x[act], self.d_cv[act]]])
        # min-norm in these units: the states' distance counts STATE_REFERENCE_WEIGHT
        scale = self._scale * self._ref_stretch
        ms = m * scale
        if np.linalg.matrix_rank(ms) != nx + nact:
            return None
        k = scale[:, None] * np.linalg.pinv(ms)
        n_ref = np.eye(nx + nu) - k @ (ms / scale)
        out = np.vstack([np.eye(nx + nu), np.hstack([self.c_x, self.d_cv])])
        nd = self.n_known
        b_p = np.vstack([self.a_xp, -self.c_p[act]]) if nd else np.zeros((nx + nact, 0))
        y_p = np.vstack([np.zeros((nx + nu, nd)), self.c_p])
        return (out @ n_ref, out @ k[:, nx:], out @ k @ b_p + y_p, out @ k[:, :nx] @ self.c_off)

    def _limit_vectors(self) -> None:
        lim, free = self.limits, np.full(self.aug.nx, np.inf)
        self._lo = np.concatenate([lim.u_lower - 1e-12 * self.su, lim.y_lower])
        self._hi = np.concatenate([lim.u_upper + 1e-12 * self.su, lim.y_upper])
        self._lo_all = np.concatenate([-free, self._lo])  # (the states: free)
        self._hi_all = np.concatenate([free, self._hi])

    def _sizes(self) -> tuple[int, int, int]:
        return self.aug.nx, self.aug.nu, self.ncv

    def _hessian(self) -> np.ndarray:
        nx, nu, ncv = self._sizes()
        w = self.limits.cv_weights
        diag = np.concatenate(
            [
                np.full(nx, REGULARISATION * STATE_REFERENCE_WEIGHT),
                np.full(nu, REGULARISATION),
                w,
                np.full(ncv, SOFT_QUADRATIC * self.limits.soft_weight),
            ]
        )
        return np.diag(2.0 * np.maximum(diag, 1e-12))

    def _build_qp(self, max_iterations: int) -> None:
        nx, nu, ncv = self._sizes()
        sx, su, sy = self.sx, self.su, self.sy
        zero = np.zeros
        steady = np.hstack([(np.eye(nx) - self.a_xx) * sx, -self.b_x * su, zero((nx, 2 * ncv))])
        ycv = np.hstack([self.c_x * sx / sy[:, None], self.d_cv * su / sy[:, None]])
        err = np.hstack([ycv, -np.eye(ncv), zero((ncv, ncv))])
        soft_lo = np.hstack([ycv, zero((ncv, ncv)), np.eye(ncv)])
        soft_hi = np.hstack([ycv, zero((ncv, ncv)), -np.eye(ncv)])
        # (the bounds on u_s and s are the identity rows of the QPInstance)
        general = np.vstack([steady, err, soft_lo, soft_hi])
        self._n = nx + nu + 2 * ncv
        self._qp = QPInstance(
            self._hessian(),
            general,
            max_iterations,
            admm_iter=min(int(max_iterations), TARGET_ADMM_ITERATIONS),
        )

    def _load(self, p: np.ndarray, r: np.ndarray, ref: np.ndarray) -> None:
        """Write the QP's data for ``p``, ``r`` and the scaled reference ``ref`` into the
        :class:`QPInstance` (variables, then its extra variable, then the general rows:
        steady state, CV error, soft lower, soft upper)."""
        lim, sy, su, qp = self.limits, self.sy, self.su, self._qp
        nx, nu, ncv = self._sizes()
        rhs_ss = (self.a_xp @ p + self.c_off) if p.size else self.c_off
        y_p = self.c_p @ p if p.size else np.zeros(ncv)
        n, g = self._n, self._n + 1
        qp.q[: nx + nu] = -2.0 * REGULARISATION * ref
        qp.q[nx + nu : n] = np.concatenate([np.zeros(ncv), np.full(ncv, lim.soft_weight)])
        lo = np.concatenate(
            [np.full(nx, -INF), lim.u_lower / su, np.full(ncv, -INF), np.zeros(ncv)]
        )
        hi = np.concatenate([np.full(nx, INF), lim.u_upper / su, np.full(2 * ncv, INF)])
        err = (r - y_p) / sy
        soft_lo = np.maximum((lim.y_lower - y_p) / sy, -INF)
        soft_hi = np.minimum((lim.y_upper - y_p) / sy, INF)
        qp.l[:n], qp.u[:n] = lo, hi
        qp.l[g:] = np.concatenate([rhs_ss, err, soft_lo, np.full(ncv, -INF)])
        qp.u[g:] = np.concatenate([rhs_ss, err, np.full(ncv, INF), soft_hi])

    # ------------------------------------------------------------------ public
    def update_limits(self, limits: TargetLimits) -> None:
        """New tunable data; the QP's Hessian is updated in place (same pattern)."""
        self.limits = limits
        self._limit_vectors()
        self._qp.set_hessian(self._hessian())
        self._cache.clear()
        self._cached_inputs = self._cached_inputs[:0]

    def compute(
        self,
        p: np.ndarray,
        r: np.ndarray,
        u_ref: np.ndarray,
        active: np.ndarray | None = None,
    ) -> TargetResult:
        """Target for disturbance estimate ``p`` and CV setpoints ``r`` (deviations).

        ``p``: the estimated disturbance states, then the measured disturbances
        (``aug.nd + aug.nm`` entries, deviations from the operating point).

        ``u_ref`` (deviation) picks among equally good targets: the one nearest to it
        (and to the nominal state), in scaled units.
        ``active`` (bool per CV, default all) marks the CVs in the objective; the others
        are left free (give them weight 0 and no soft limits in ``limits`` too).
        """
        act = np.ones(self.ncv, bool) if active is None else np.asarray(active, bool)
        key, inputs = tuple(act.tolist()), np.concatenate([p, r, u_ref]) * self._input_scale
        kept = self._kept(key, inputs)
        if kept is not None:
            return kept
        res = self._computed(p, r, u_ref, act)
        if res.ok:
            self.last = res
            self._cache = [(key, inputs, res), *self._cache[: CACHE_SIZE - 1]]
            self._cached_inputs = np.array([entry[1] for entry in self._cache])
        return res

    def _kept(self, key: tuple[bool, ...], inputs: np.ndarray) -> TargetResult | None:
        """The kept target of these active CVs and scaled inputs (it becomes :attr:`last`)."""
        if not self._cache:
            return None
        exact = inputs.tobytes()
        for cached_key, cached_inputs, cached in self._cache:
            if cached_key == key and cached_inputs.tobytes() == exact:
                self.last = cached  # (the same inputs bit for bit: no arithmetic)
                return cached
        near = (np.abs(self._cached_inputs - inputs).max(axis=1) <= CACHE_TOL).tolist()
        for (cached_key, _, cached), close in zip(self._cache, near):
            if close and cached_key == key:
                self.last = cached
                return cached
        return None

    def _computed(
        self, p: np.ndarray, r: np.ndarray, u_ref: np.ndarray, act: np.ndarray
    ) -> TargetResult:
        self.solves += 1
        ref = np.concatenate([np.zeros(self.aug.nx), u_ref])
        exact = self._exact(p, r, ref, act)
        return exact if exact is not None else self._solve_qp(p, r, ref)

    def _cv(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        y = self.c_x @ x + self.d_cv @ u
        return y + self.c_p @ p if p.size else y

    def _exact(
        self, p: np.ndarray, r: np.ndarray, ref: np.ndarray, act: np.ndarray
    ) -> TargetResult | None:
        maps = self._maps_for(act)
        if maps is None:
            return None
        w_ref, w_r, w_p, w_0 = maps
        w = w_ref @ ref + w_r @ r[act] + w_0
        if p.size:
            w += w_p @ p
        nx = self.aug.nx
        uy = w[nx:]
        if not ((uy >= self._lo).all() and (uy <= self._hi).all()):
            return None
        nu = self.aug.nu
        u = np.clip(w[nx : nx + nu], self.limits.u_lower, self.limits.u_upper)
        return TargetResult(w[:nx], u, w[nx + nu :], True)

    def exact_rows(
        self, p: np.ndarray, rows: np.ndarray, u_ref: np.ndarray, active: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The exact-path targets of many setpoints at once: ``(X, U, Y)``, one row per row
        of ``rows`` (``n x ncv`` setpoints, deviations; ``n x nx``, ``n x nu``, ``n x ncv``).

        The same formula as :meth:`compute`'s exact path (:meth:`_maps_for`), evaluated
        for every row in one product: every such target is reachable. None when that path
        does not give every row's target (the system is not of full row rank, or a row's
        target is outside a limit), for the caller to use :meth:`compute`. Nothing is
        cached and :attr:`solves` is not counted (there is nothing to solve). ``active``:
        as in :meth:`compute` (None: every CV).
        """
        maps = self._all_maps if active is None else self._maps_for(active)
        if maps is None:
            return None
        w_ref, w_r, w_p, w_0 = maps
        offset = w_ref[:, self.aug.nx :].dot(u_ref)  # (the state reference is 0)
        offset += w_0
        if p.size:
            offset += w_p.dot(p)
        w = (rows if active is None else rows[:, active]).dot(w_r.T)
        w += offset
        nx, nu = self.aug.nx, self.aug.nu
        if not np.maximum(self._lo_all - w, w - self._hi_all).max() <= 0.0:  # (NaN: not)
            return None
        u = np.minimum(np.maximum(w[:, nx : nx + nu], self.limits.u_lower), self.limits.u_upper)
        return w[:, :nx], u, w[:, nx + nu :]

    def _solve_qp(self, p: np.ndarray, r: np.ndarray, ref: np.ndarray) -> TargetResult:
        nx, nu, ncv = self._sizes()
        self._load(p, r, ref / self._scale)
        sol = self._qp.solve()
        w = np.asarray(sol.x, float)
        if not sol.ok or not np.all(np.isfinite(w)):
            return TargetResult(
                self.last.x,
                self.last.u,
                self.last.y,
                False,
                ok=False,
                message=f"target QP: {sol.note}",
            )
        x, u = w[:nx] * self.sx, w[nx : nx + nu] * self.su
        u = np.clip(u, self.limits.u_lower, self.limits.u_upper)
        y = self._cv(x, u, p)
        weighted = self.limits.cv_weights > 0
        reached = np.all(np.abs((y - r) / self.sy)[weighted] <= REACHED_TOL)
        return TargetResult(x, u, y, bool(reached), message=sol.note)


ROW_TARGETS_KEPT = 32
"""Setpoint rows whose targets :class:`StepTargets` keeps (then it starts again)."""


class StepTargets:
    """The targets of one control step of a linear MPC: the current setpoint's, and one
    per prediction step (a previewed trajectory, ``Np x ncv``; without one, the current
    target holds for the whole horizon), from a :class:`SteadyStateTarget`.

    Reuse, cheapest first: the last step's targets when every input is the same bit for
    bit; while the disturbance estimate and the reference stay, the targets kept per
    setpoint row (one dictionary look-up per run of equal rows); else every row's exact
    target in one product (:meth:`SteadyStateTarget.exact_rows`); and the target's
    :meth:`~SteadyStateTarget.compute` (its own cache, its QP) per run only when a row is
    not reachable exactly.

    Args:
        target: the steady-state target calculator.
        y_offset: the CVs at the operating point (setpoints are in model units).
        n_p: prediction horizon.
    """

    def __init__(self, target: SteadyStateTarget, y_offset: np.ndarray, n_p: int) -> None:
        self.target, self.y_offset, self.n_p = target, np.asarray(y_offset, float), n_p
        self.reset(np.ones(target.ncv, bool))

    def reset(self, active: np.ndarray) -> None:
        """New settings (``active``: the CVs in the objective): nothing kept is reused."""
        self._active = np.asarray(active, bool)
        self._subset = None if self._active.all() else self._active  # (None: every CV)
        self._last: tuple = (None, None)  # (inputs, targets) of the last step
        self._kept: dict[bytes, tuple] = {}  # setpoint row -> (target, its y and u listed)
        self._segments = (b"", np.zeros(1, int), np.array([self.n_p]))

    def get(
        self, r: np.ndarray, rows: np.ndarray | None, p: np.ndarray, u_ref: np.ndarray, ref: bytes
    ) -> tuple | None:
        """``(current, y_rows, u_rows, failed)`` for setpoints ``r`` and the trajectory
        ``rows`` (model units), disturbance estimate ``p`` and reference ``u_ref``
        (deviations; ``ref`` its bytes, or ``b""`` for the nominal one): the current
        target, the CV and MV targets per prediction step (deviations, ``Np x ncv`` and
        ``Np x nu``, or one row each for the whole horizon) and the target that failed
        (else None). None: a non-finite trajectory. The arrays must not be changed (they
        are reused while the inputs stay)."""
        key = (r.tobytes(), b"" if rows is None else rows.tobytes(), p.tobytes(), ref)
        last = self._last[0]
        if key == last:
            return self._last[1]
        if rows is not None and not np.isfinite(rows).all():
            return None
        same = last is not None and last[2:] == key[2:]  # (the same estimate and reference)
        out = self._from_kept(r, rows) if same else None
        if not same:
            self._kept.clear()
        if out is None:
            out = self._computed(r, rows, p, u_ref, keep=same)
        if out[3] is None:
            self._last = (key, out)
        return out

    def _from_kept(self, r: np.ndarray, rows: np.ndarray | None) -> tuple | None:
        kept = self._kept
        current = kept.get(r.tobytes())
        if current is None:
            return None
        if rows is None:
            t = current[0]
            return t, t.y[None, :], t.u[None, :], None
        starts, runs = self._runs(rows)
        found = [kept.get(rows[i].tobytes()) for i in starts.tolist()]
        if None in found:
            return None
        return self._assembled(current[0], found, runs)

    def _computed(self, r: np.ndarray, rows: np.ndarray | None, p: np.ndarray, u_ref, keep: bool):
        """The targets when the kept ones do not answer; the exact ones are kept only when
        ``keep`` (the estimate and reference stayed: they will likely be asked again)."""
        target = self.target
        stacked = r[None, :] if rows is None else np.concatenate([r[None, :], rows])
        exact = target.exact_rows(p, stacked - self.y_offset, u_ref, self._subset)
        if exact is not None:  # (every row reachable: one product)
            x, u, y = exact
            current = TargetResult(x[0], u[0], y[0], True)
            target.last = current  # (the last good target, which a failed one reports)
            if keep:
                self._keep(r, current)
                for i in [] if rows is None else self._runs(rows)[0].tolist():
                    self._keep(rows[i], TargetResult(x[i + 1], u[i + 1], y[i + 1], True))
            return (current, y, u, None) if rows is None else (current, y[1:], u[1:], None)
        current = self._compute(p, r, u_ref)[0]
        if not current.ok:
            return current, None, None, current
        if rows is None:
            return current, current.y[None, :], current.u[None, :], None
        starts, runs = self._runs(rows)
        found = [self._compute(p, rows[i], u_ref) for i in starts.tolist()]
        for t, _ in found:
            if not t.ok:
                return current, None, None, t
        return self._assembled(current, found, runs)

    def _compute(self, p: np.ndarray, r: np.ndarray, u_ref: np.ndarray) -> tuple:
        """``compute``'s target of setpoint ``r`` (model units), kept when it succeeds."""
        t = self.target.compute(p, r - self.y_offset, u_ref, self._active)
        return self._keep(r, t) if t.ok else (t, [])

    def _keep(self, r: np.ndarray, t: TargetResult) -> tuple:
        if len(self._kept) >= ROW_TARGETS_KEPT:
            self._kept.clear()
        entry = self._kept[r.tobytes()] = (t, t.y.tolist() + t.u.tolist())
        return entry

    def _assembled(self, current: TargetResult, found: list, runs: np.ndarray) -> tuple:
        """The step's targets from one kept entry per run of equal rows."""
        if len(found) == 1:
            t = found[0][0]
            return current, t.y[None, :], t.u[None, :], None
        # (a few rows: one array from lists is quicker than numpy's small calls)
        table = np.array([yu for (_, yu), n in zip(found, runs.tolist()) for _ in range(n)])
        ncv = self.target.ncv
        return current, table[:, :ncv], table[:, ncv:], None

    def _runs(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First row and length of each run of equal rows (kept for the last trajectory)."""
        key = rows.tobytes()
        if key != self._segments[0]:
            listed = rows.tolist()  # (a few rows: plain Python is quicker than numpy here)
            starts = [0] + [i for i in range(1, len(listed)) if listed[i] != listed[i - 1]]
            ends = starts[1:] + [self.n_p]
            lengths = [b - a for a, b in zip(starts, ends)]
            self._segments = (key, np.array(starts), np.array(lengths))
        return self._segments[1], self._segments[2]
