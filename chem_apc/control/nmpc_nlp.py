"""The tracking NLP of the nonlinear MPC, built once, in stage order.

Multiple shooting over ``Np`` RK4 intervals, the variables of each stage next to each
other, so that structure-exploiting solvers (HPIPM's Riccati recursion, fatrop) see an
optimal-control problem. Stage ``k`` (0..Np) has the state

    z_k = [x_k, u_k-1, s_k]      (plant state, the move held over the last interval,
                                  slacks of the soft limits at stage k)

and, for k < Np, the control ``v_k = [du_k, sigma_k]`` (the move's change, the slacks of
stage k+1)::

    x_k+1 = F(x_k, u_k-1 + du_k, d),   u_k = u_k-1 + du_k,   s_k+1 = sigma_k
    z_0 fixed by bounds to [x_hat, u_prev, 0]

    min  sum_k=1..Np |W_cv (y_k - y_t) / s_y|^2 + |W_u (u_k-1 - u_t) / s_u|^2
         + sum_k=0..Nc-1 |W_du du_k / s_u|^2 + rho sum_k s_k
    s.t. u_min <= u_k <= u_max,  |du_k| <= du_max (0 for k >= Nc: moves held),
         y_k / s_y + s_k >= y_lo / s_y,  y_k / s_y - s_k <= y_hi / s_y,  s_k >= 0
         (and the same for each soft state bound), k = 1..Np

with ``y_k = h(x_k, u_k-1, d) + bias`` the CVs. Every variable is scaled: states and moves
``(v - nominal) / scale``, changes ``du / scale``. This is the NLP of
:class:`chem_apc.control.nmpc.NonlinearMPC` with the moves as states, the same optimum.
The quadratic part of the cost is also returned as a residual vector ``r`` (cost =
``r'r + rho sum(slacks)``), for a Gauss-Newton Hessian ``2 J_r' J_r``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from chem_apc.models.base import ProcessModel
from chem_apc.models.discretize import rk4_step_function


class StageLayout:
    """Where each named component of each stage sits in a flat vector.

    ``index[name]`` is an int array ``(rows, stages)``; :meth:`shift` moves every
    component one stage earlier, the last stage repeated.
    """

    def __init__(self, index: dict[str, np.ndarray], size: int) -> None:
        self.index, self.size = index, size
        source = np.arange(size)  # where each entry comes from when shifted
        for idx in index.values():
            if idx.shape[1] > 1:
                source[idx[:, :-1]] = idx[:, 1:]
        self._source = source

    def get(self, vec: np.ndarray, name: str) -> np.ndarray:
        return np.asarray(vec)[self.index[name]]

    def rows(self, name: str, stages: slice | None = None) -> np.ndarray:
        """Flat positions of component ``name`` (at ``stages``), stage by stage."""
        idx = self.index[name] if stages is None else self.index[name][:, stages]
        return idx.ravel(order="F")

    def shift(self, vec: np.ndarray) -> np.ndarray:
        return np.asarray(vec, float)[self._source]


@dataclass
class TrackingNLP:
    """The NLP ``{"x", "p", "f", "g"}``, its layouts, the least-squares residual of its
    cost, the stage structure, and the predicted CVs as a function of ``(w, p)``
    (rows: k = 0..Np)."""

    nlp: dict
    residual: ca.SX
    w: StageLayout
    g: StageLayout
    p_names: list[tuple[str, int, int]]
    outputs: ca.Function
    stages: dict
    equality: np.ndarray

    @property
    def equalities(self) -> int:
        return int(self.equality.sum())


def _parameters(m: ProcessModel, ncv: int, N: int) -> list[tuple[str, int, int]]:
    return [
        ("x0", m.nx, 1),
        ("d", m.nd, 1),
        ("bias", m.ny, 1),
        ("u_prev", m.nu, 1),
        ("yref", ncv, N),
        ("uref", m.nu, N),
        ("wcv", ncv, 1),
        ("wdu", m.nu, 1),
        ("wu", m.nu, 1),
        ("rho", 1, 1),
    ]


def build_tracking_nlp(
    model: ProcessModel,
    sample_time: float,
    horizons: tuple[int, int],
    cv_index: np.ndarray,
    soft_states: list[int],
    substeps: int,
) -> TrackingNLP:
    """The NLP of the module docstring for ``model`` (``horizons``: ``(Np, Nc)``)."""
    m, (N, nc) = model, horizons
    cv = [int(i) for i in cv_index]
    ncv, nsx = len(cv), len(soft_states)
    ns = ncv + nsx
    nz, nv = m.nx + m.nu + ns, m.nu + ns
    x_nom, u_nom = model.nominal_state(), model.nominal_input()
    sx = np.array([v.scale for v in m.states])
    su = np.array([v.scale for v in m.inputs])
    sy = np.array([m.outputs[i].scale for i in cv])
    p_blocks = _parameters(m, ncv, N)
    P = {n: ca.SX.sym(n, r, c) for n, r, c in p_blocks}
    root = {k: ca.sqrt(P[k]) for k in ("wcv", "wdu", "wu")}
    step = rk4_step_function(m, sample_time, substeps)
    d, bias = P["d"], P["bias"]
    Z = [ca.SX.sym(f"z{k}", nz) for k in range(N + 1)]
    V = [ca.SX.sym(f"v{k}", nv) for k in range(N)]
    w_parts, g_parts, res = [], [], []
    w_idx = {n: [] for n in ("x", "u", "s", "du", "sigma")}
    g_idx = {n: [] for n in ("dyn", "cv_lo", "cv_hi", "x_lo", "x_hi")}
    pos_w = pos_g = 0

    def unscale(z):
        return x_nom + sx * z[: m.nx], u_nom + su * z[m.nx : m.nx + m.nu], z[m.nx + m.nu :]

    ys = []
    for k in range(N + 1):  # g per stage: shooting gap to k+1, then stage k's limits
        x, u_held, s = unscale(Z[k])
        w_parts.append(Z[k])
        for name, lo, hi in (("x", 0, m.nx), ("u", m.nx, m.nx + m.nu), ("s", m.nx + m.nu, nz)):
            w_idx[name].append(np.arange(pos_w + lo, pos_w + hi))
        pos_w += nz
        y = (m.h(x, u_held, d) + bias)[cv]
        ys.append(y)
        if k < N:
            w_parts.append(V[k])
            w_idx["du"].append(np.arange(pos_w, pos_w + m.nu))
            w_idx["sigma"].append(np.arange(pos_w + m.nu, pos_w + nv))
            pos_w += nv
            du = V[k][: m.nu]
            u_k = u_held + su * du
            if k < nc:
                res.append(root["wdu"] * du)
            z_next = ca.vertcat((step(x, u_k, d) - x_nom) / sx, (u_k - u_nom) / su, V[k][m.nu :])
            g_parts.append(Z[k + 1] - z_next)  # fatrop wants x_k+1 - F(x_k, u_k)
            g_idx["dyn"].append(np.arange(pos_g, pos_g + nz))
            pos_g += nz
        if k >= 1:  # stage constraints and cost on z_k
            ysc = y / sy
            xs = Z[k][soft_states] if nsx else ca.SX(0, 1)
            # A 1x1 s sliced [1:] is 1x0 in CasADi, not 0x1: build the empty column.
            s_x = s[ncv:] if nsx else ca.SX(0, 1)
            path = [ysc + s[:ncv], ysc - s[:ncv], xs + s_x, xs - s_x]
            for name, expr in zip(("cv_lo", "cv_hi", "x_lo", "x_hi"), path):
                n_rows = expr.shape[0]
                g_idx[name].append(np.arange(pos_g, pos_g + n_rows))
                g_parts.append(expr)
                pos_g += n_rows
            res.append(root["wcv"] * (y - P["yref"][:, k - 1]) / sy)
            res.append(root["wu"] * (u_held - P["uref"][:, k - 1]) / su)
    x_all, g_all = ca.vertcat(*w_parts), ca.vertcat(*g_parts)
    p_all = ca.vertcat(*[ca.vec(P[n]) for n, _, _ in p_blocks])
    r = ca.vertcat(*res)
    slacks = ca.vertcat(*[Z[k][m.nx + m.nu :] for k in range(1, N + 1)])
    cost = ca.sumsqr(r) + P["rho"] * ca.sum1(slacks)
    equality = np.zeros(pos_g, bool)
    for idx in g_idx["dyn"]:
        equality[idx] = True

    def stack(parts: dict) -> dict:
        return {n: (np.column_stack(v) if v else np.zeros((0, 0), int)) for n, v in parts.items()}

    outputs = ca.Function("nmpc_outputs", [x_all, p_all], [ca.horzcat(*ys).T])
    ng = [0] + [2 * ns] * N
    stages = {"N": N, "nx": [nz] * (N + 1), "nu": [nv] * N + [0], "ng": ng}
    return TrackingNLP(
        {"x": x_all, "p": p_all, "f": cost, "g": g_all},
        r,
        StageLayout(stack(w_idx), pos_w),
        StageLayout(stack(g_idx), pos_g),
        p_blocks,
        outputs,
        stages,
        equality,
    )
