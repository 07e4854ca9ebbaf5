"""The EKF step as one CasADi function: predict, project, correct, project in a single call.

:class:`FusedExtendedKalmanFilter` is :class:`~chem_apc.estimation.ekf.ExtendedKalmanFilter`
with :meth:`step` evaluated by one function built once (exact Jacobians by algorithmic
differentiation, the Kalman gain by a symbolic solve of the small innovation system, the
Joseph-form covariance update). It gives the same estimate; only the Python and call
overhead of the separate steps goes. Where the fused path cannot be used -- a non-finite
measurement entry, a non-finite result, more than :data:`MAX_FUSED_OUTPUTS` outputs -- the
step falls back to the general implementation, which skips missing entries.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from chem_apc.estimation.ekf import ExtendedKalmanFilter
from chem_apc.models.base import ProcessModel
from chem_apc.models.discretize import rk4_step_function

MAX_FUSED_OUTPUTS = 8
"""Largest output count for which the innovation system is solved symbolically."""


class FusedExtendedKalmanFilter(ExtendedKalmanFilter):
    """See the module docstring; same arguments as ``ExtendedKalmanFilter``."""

    def __init__(self, model: ProcessModel, dt: float, *args, substeps: int = 4, **kwargs):
        super().__init__(model, dt, *args, substeps=substeps, **kwargs)
        self._fused = (
            self._build_fused(rk4_step_function(model, dt, substeps))
            if model.ny <= MAX_FUSED_OUTPUTS
            else None
        )

    def _build_fused(self, step: ca.Function) -> ca.Function:
        m, nz = self.model, self.nz
        z, u, y = ca.SX.sym("z", nz), ca.SX.sym("u", m.nu), ca.SX.sym("y", m.ny)
        P = ca.SX.sym("P", nz, nz)
        lo = np.concatenate([self.x_lo, self.dist.lower])
        hi = np.concatenate([self.x_hi, self.dist.upper])

        def project(v):
            return ca.fmin(ca.fmax(v, lo), hi)

        def augmented(zz):
            x, p = zz[: m.nx], zz[m.nx :]
            d, bias = self.dist.symbolic(p)
            return ca.vertcat(step(x, u, d), p), m.h(x, u, d) + bias

        z_next, _ = augmented(z)
        a = ca.jacobian(z_next, z)
        zp = project(z_next)
        pp = a @ P @ a.T + self.Qn
        pp = 0.5 * (pp + pp.T)
        # the output map and its Jacobian at the projected prediction
        zs = ca.SX.sym("zs", nz)
        _, y_s = augmented(zs)
        c = ca.substitute(ca.jacobian(y_s, zs), zs, zp)
        y_pred = ca.substitute(y_s, zs, zp)
        innovation = y - y_pred
        s = c @ pp @ c.T + self.Rn
        gain = ca.solve(s, c @ pp).T
        z_new = project(zp + gain @ innovation)
        ikc = ca.SX.eye(nz) - gain @ c
        p_new = ikc @ pp @ ikc.T + gain @ self.Rn @ gain.T
        p_new = 0.5 * (p_new + p_new.T)
        return ca.Function("ekf_fused_step", [z, P, u, y], [z_new, p_new, innovation])

    def step(self, y, u_prev) -> np.ndarray:
        """``predict(u_prev)`` then ``update(y, u_prev)`` in one call; returns the
        innovation [output units]."""
        y = np.asarray(y, float).ravel()
        u = np.asarray(u_prev, float).ravel()
        if self._fused is not None and y.size == self.model.ny and np.all(np.isfinite(y)):
            z_new, p_new, innovation = self._fused(self.z, self.P, u, y)
            z_new = np.asarray(z_new, float).ravel()
            p_new = np.asarray(p_new, float)
            if np.all(np.isfinite(z_new)) and np.all(np.isfinite(p_new)):
                self.z, self.P = z_new, p_new
                return np.asarray(innovation, float).ravel()
        return super().step(y, u_prev)

    @classmethod
    def from_settings(cls, model: ProcessModel, settings) -> FusedExtendedKalmanFilter:
        return cls(
            model,
            settings.sample_time,
            settings.estimated_disturbances,
            settings.process_noise,
            settings.disturbance_noise,
            settings.measurement_noise,
        )
