"""A CasADi function evaluated through its zero-copy buffer (``Function.buffer()``).

A plain call converts every numpy argument to a CasADi matrix and every result back
(tens of microseconds for a few small arrays); through the buffer the function reads
its inputs from, and writes its outputs into, numpy arrays allocated once, so a call
costs a few microseconds. Used on the per-step paths of the estimator and the MPC.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


class BufferedFunction:
    """``fn`` with its inputs in :attr:`args` and its outputs in :attr:`outs` (flat
    arrays of each one's structural non-zeros, column-major), allocated once.

    Call it with one value per input (anything numpy can broadcast into the flat
    array); it returns :attr:`outs`, which the next call overwrites: copy what you keep.
    """

    def __init__(self, fn: ca.Function) -> None:
        self.fn = fn
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.outs = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        self._buf, self._eval = fn.buffer()
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        for i, o in enumerate(self.outs):
            self._buf.set_res(i, memoryview(o))

    def __call__(self, *values) -> list[np.ndarray]:
        for a, v in zip(self.args, values):
            a[:] = v
        self._eval()
        return self.outs


def dense(fn: ca.Function) -> bool:
    """Whether every input and output of ``fn`` is structurally dense (then the flat
    buffers are the matrices in column-major order)."""
    return all(fn.sparsity_in(i).is_dense() for i in range(fn.n_in())) and all(
        fn.sparsity_out(i).is_dense() for i in range(fn.n_out())
    )


def largest_magnitude(v: ca.SX, zero: ca.SX) -> ca.SX:
    """``max |v|`` (0 for an empty ``v``), non-finite where any entry of ``v`` is: CasADi's
    ``mmax`` skips NaN, so ``zero`` (a symbolic input, given 0.0 at every call, that CasADi
    cannot fold away) times the sum of ``v`` is added (NaN where an entry is NaN or inf)."""
    if v.numel() == 0:
        return ca.SX(0.0)
    return ca.mmax(ca.fabs(v)) + zero * ca.sum1(v)
