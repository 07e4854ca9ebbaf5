"""Where the RTI's QP time goes: the sparse RTI's HPIPM QP at one state of the
``bench_nmpc`` scenario, timed in its parts, and the condensed RTI's step (the fast
default) at the same point (a sentence for the NMPC section of docs/benchmarks.md; run by
``benchmarks/bench_nmpc.py``).
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from benchmarks.bench_nmpc import CONDENSED, NP, SPARSE, U0, plant, settings
from chem_apc.control.nmpc import NonlinearMPC


def hpipm_probe(model, repeats: int = 300) -> str:
    """The sparse RTI's (HPIPM) QP at step 30 of the scenario, timed (median of ``repeats``
    calls) as the RTI calls it, with HPIPM's OCP structure given explicitly (N, nx, nu,
    ng), and with 1 and 2 interior-point iterations (the fixed cost and the cost per
    iteration); the QP-data call and the condensed RTI's whole step at the same point."""
    s = settings(model, NP)
    mpc = NonlinearMPC(model, s, solver=SPARSE)
    sim = plant(model)
    y, u = sim.measure(), U0.copy()
    mpc.initialize(y, u)
    for _ in range(30):
        u = mpc.step(y, s.setpoints, u).u
        y = sim.step(u).y
    p, lbx, ubx, lbg, ubg = mpc.last_problem
    x, lam_x, lam_g = mpc._warm
    be = mpc.solver
    h, grad, gv, jac = be._data(x, p, lam_g)
    gv = np.asarray(gv, float).ravel()
    args = dict(h=h, g=grad, a=jac, lbx=lbx - x, ubx=ubx - x, lba=lbg - gv, uba=ubg - gv)

    def timed(fn) -> float:
        fn()
        t = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            t.append(time.perf_counter() - t0)
        return float(np.median(t)) * 1e3

    def conic(**opts):
        base = {"error_on_fail": False, "hpipm": {"iter_max": 100, "warm_start": 1}}
        return ca.conic(
            "probe", "hpipm", {"h": h.sparsity(), "a": jac.sparsity()}, {**base, **opts}
        )

    default = be._qp
    iters = int((default(**args), default.stats())[1]["iter_count"])
    st = mpc.nlp.stages
    structured = conic(N=st["N"], nx=st["nx"], nu=st["nu"], ng=st["ng"])
    one = conic(hpipm={"iter_max": 1, "warm_start": 1})
    t_def, t_struct = timed(lambda: default(**args)), timed(lambda: structured(**args))
    t1 = timed(lambda: one(**args))
    t_data = timed(lambda: be._data(x, p, lam_g))
    cond = NonlinearMPC(model, s, solver=CONDENSED).solver
    own = cond.solve(x, lam_x, lam_g, p, lbx, ubx, lbg, ubg, cold=True)  # its own warm start
    t_cond = timed(lambda: cond._step(x, own.lam_x, own.lam_g, p, (lbx, ubx, lbg, ubg)))
    per_iter = (t_def - t1) / max(iters - 1, 1)
    return (
        f"Where the sparse RTI's HPIPM QP time goes (its QP at step 30 of the scenario, median of "
        f"{repeats} calls, this machine at the end of the run): HPIPM through CasADi's "
        f"`conic` {t_def:.3f} ms for {iters} interior-point iterations; with the OCP "
        f"structure given explicitly (N={st['N']}, nx={st['nx'][0]}, nu={st['nu'][0]}, "
        f"ng={st['ng'][1]}) {t_struct:.3f} ms: CasADi already detects the stage structure, "
        f"it is not solved as one dense stage; stopped after 1 iteration {t1:.3f} ms (the "
        f"set-up, CasADi's conversion of the sparse data to HPIPM's stage blocks, the "
        f"Python call, and one Riccati recursion over {st['N']} stages of {st['nx'][0]} "
        f"states and {st['nu'][0]} controls), each further iteration {per_iter:.3f} ms. "
        f"The QP-data call (Hessian, gradient, constraints, Jacobian) {t_data:.3f} ms. The "
        f"condensed RTI's (the fast default's) whole step at the same point (linearisation "
        f"and condensing in one call, Hessian, QP, the step and the bounds' and "
        f"inequalities' multipliers expanded) {t_cond:.3f} ms."
    )
