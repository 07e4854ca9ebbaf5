"""Extended Kalman filter on a process model augmented with random-walk disturbances.

The augmented state is ``z = [x; p]``. ``p`` is either a chosen set of the model's
disturbances (``estimated_disturbances``, for example the CSTR's inlet concentration) or,
when none are chosen, one additive bias per measured output. Both are random walks::

    x[k+1] = F(x[k], u[k], d(p[k])) + w_x,      p[k+1] = p[k] + w_p
    y[k]   = h(x[k], u[k], d(p[k])) + b(p[k]) + v

``F`` is the RK4 discretisation of the model over one control interval; its Jacobians come
from CasADi. :meth:`ExtendedKalmanFilter.step` (predict, project, correct, project) is one
CasADi function built once, the gain from a symbolic solve of the small innovation system;
a sample with a missing entry takes the general path (:meth:`~ExtendedKalmanFilter.predict`
then :meth:`~ExtendedKalmanFilter.update`), which gives the same estimate and skips the
entry. Disturbances that are not estimated are known inputs: the measured ones
(a controller's feedforward, :meth:`ExtendedKalmanFilter.set_known_disturbances` or the
``d`` of :meth:`~ExtendedKalmanFilter.step`) at their measured values, the others at their
nominal values. All noise figures are standard deviations: ``process_noise`` per state
and ``disturbance_noise`` per estimated disturbance per control interval,
``measurement_noise`` per output.
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

from chem_apc.casadi_buffer import BufferedFunction, dense
from chem_apc.errors import ConfigError
from chem_apc.models.base import ProcessModel
from chem_apc.models.discretize import rk4_step_function

MAX_FUSED_OUTPUTS = 8
"""Largest output count for which the EKF step is one function (the innovation system is
solved symbolically)."""


class DisturbanceModel:
    """Maps the estimated disturbance vector ``p`` to model disturbances and output bias.

    Args:
        model: the process model.
        estimated: names of model disturbances to estimate; empty: one output bias per
            model output.
        measured: names of measured disturbances (known inputs, disjoint from
            ``estimated``); the others stay at their nominal values.
    """

    def __init__(
        self, model: ProcessModel, estimated: Sequence[str] = (), measured: Sequence[str] = ()
    ) -> None:
        self.model = model
        self.estimated = tuple(estimated)
        self.measured = tuple(measured)
        self.measured_index = np.array([model.index("disturbances", n) for n in measured], int)
        both = sorted(set(self.estimated) & set(self.measured))
        if both:
            raise ConfigError(
                f"disturbances {both} are both measured and estimated: name each once"
            )
        self.output_bias = not self.estimated
        if self.output_bias:
            self.index = np.zeros(0, int)
            self.names = tuple(f"{n}_bias" for n in model.output_names)
            self.variables = tuple(model.outputs)
            self.nominal = np.zeros(model.ny)
        else:
            self.index = np.array([model.index("disturbances", n) for n in self.estimated], int)
            self.names = self.estimated
            self.variables = tuple(model.disturbances[i] for i in self.index)
            self.nominal = model.nominal_disturbance()[self.index]
        self.n = len(self.names)
        lo = np.array([-np.inf if self.output_bias else v.lower for v in self.variables])
        hi = np.array([np.inf if self.output_bias else v.upper for v in self.variables])
        self.lower, self.upper = lo, hi

    def known(self, d) -> np.ndarray:
        """The model's disturbance vector with the measured entries of ``d`` (every model
        disturbance [model units]) and the others nominal."""
        d = np.asarray(d, float).ravel()
        if d.size != self.model.nd:
            raise ConfigError(
                f"known disturbances need {self.model.nd} values "
                f"{list(self.model.disturbance_names)}, got {d.size}"
            )
        out = self.model.nominal_disturbance()
        out[self.measured_index] = d[self.measured_index]
        return out

    def disturbances(self, p, known=None) -> np.ndarray:
        """Every model disturbance [model units] for the estimate ``p``: the estimated
        ones from ``p``, the others from ``known`` (from :meth:`known`; default nominal)."""
        d = self.model.nominal_disturbance() if known is None else np.array(known, float)
        if not self.output_bias:
            d[self.index] = np.asarray(p, float).ravel()
        return d

    def bias(self, p) -> np.ndarray:
        """Additive bias per model output [output units]."""
        if self.output_bias:
            return np.asarray(p, float).ravel().copy()
        return np.zeros(self.model.ny)

    def symbolic(self, p: ca.SX, measured: ca.SX | None = None) -> tuple[ca.SX, ca.SX]:
        """``(d, bias)`` as CasADi expressions of ``p`` and of the measured disturbances
        ``measured`` (``self.measured`` order); the others are nominal constants (so the
        functions of a filter without measured disturbances stay as small as before)."""
        m = self.model
        entries = [ca.SX(v) for v in m.nominal_disturbance()]
        for j, i in enumerate(self.measured_index):
            entries[i] = measured[j]
        if not self.output_bias:
            for j, i in enumerate(self.index):
                entries[i] = p[j]
        d = ca.vertcat(*entries) if entries else ca.SX(0, 1)
        return d, (p if self.output_bias else ca.SX.zeros(m.ny))


def _std(values, n: int, what: str) -> np.ndarray:
    arr = np.asarray(values, float).ravel()
    if arr.size != n or np.any(~np.isfinite(arr)) or np.any(arr < 0):
        raise ConfigError(f"{what} needs {n} finite standard deviations >= 0, got {arr.tolist()}")
    return arr


class ExtendedKalmanFilter:
    """EKF of the augmented model; the estimate it keeps is the filtered one (after ``update``).

    Args:
        model: the process model.
        dt: control interval [model time unit].
        estimated_disturbances: model disturbances to estimate (empty: output biases).
        process_noise: std per state per interval [state units].
        disturbance_noise: std per estimated disturbance per interval.
        measurement_noise: std per model output [output units].
        substeps: RK4 steps per interval.
        measured_disturbances: model disturbances that are known inputs (feedforward).
    """

    def __init__(
        self,
        model: ProcessModel,
        dt: float,
        estimated_disturbances: Sequence[str],
        process_noise,
        disturbance_noise,
        measurement_noise,
        substeps: int = 4,
        measured_disturbances: Sequence[str] = (),
    ) -> None:
        self.model = model
        self.dist = DisturbanceModel(model, estimated_disturbances, measured_disturbances)
        nx, nz = model.nx, model.nx + self.dist.n
        self.nz = nz
        q = np.concatenate(
            [
                _std(process_noise, nx, "process_noise"),
                _std(disturbance_noise, self.dist.n, "disturbance_noise"),
            ]
        )
        self.r_std = _std(measurement_noise, model.ny, "measurement_noise")
        if np.any(self.r_std <= 0):
            raise ConfigError(
                "measurement_noise must be > 0 for every output (the EKF divides "
                "by it); give a small value for a near-perfect sensor"
            )
        self.Qn = np.diag(q**2)
        self.Rn = np.diag(self.r_std**2)
        self.x_lo, self.x_hi = model.bounds("states")
        self._build(rk4_step_function(model, dt, substeps))
        self.z = np.concatenate([model.nominal_state(), self.dist.nominal])
        self.P = self._initial_covariance(np.zeros(0, int))
        self.d_known = model.nominal_disturbance()
        """The known disturbance vector in force (measured values, else nominal)."""
        self.initialized = False

    @classmethod
    def from_settings(cls, model: ProcessModel, settings) -> ExtendedKalmanFilter:
        """From a resolved :class:`chem_apc.control.config.MPCSettings`."""
        return cls(
            model,
            settings.sample_time,
            settings.estimated_disturbances,
            settings.process_noise,
            settings.disturbance_noise,
            settings.measurement_noise,
            measured_disturbances=getattr(settings, "measured_disturbances", ()),
        )

    def _known_args(self, d: np.ndarray) -> tuple:
        """The measured entries of ``d`` as the functions' last input (none without)."""
        idx = self.dist.measured_index
        return (d[idx],) if idx.size else ()

    def _build(self, step: ca.Function) -> None:
        m = self.model
        z, u = ca.SX.sym("z", self.nz), ca.SX.sym("u", m.nu)
        dm = ca.SX.sym("d_measured", self.dist.measured_index.size)
        known = [dm] if self.dist.measured_index.size else []
        x, p = z[: m.nx], z[m.nx :]
        d, bias = self.dist.symbolic(p, dm)
        z_next = ca.vertcat(step(x, u, d), p)
        y = m.h(x, u, d) + bias
        self._predict = ca.Function("ekf_predict", [z, u, *known], [z_next, ca.jacobian(z_next, z)])
        self._output = ca.Function("ekf_output", [z, u, *known], [y, ca.jacobian(y, z)])
        self._fused = self._build_fused(step) if m.ny <= MAX_FUSED_OUTPUTS else None
        # the per-sample call through a zero-copy buffer (no conversion of its arrays)
        fused = self._fused
        self._fused_buffer = BufferedFunction(fused) if fused and dense(fused) else None

    def _build_fused(self, step: ca.Function) -> ca.Function:
        """``(z, P, u, y[, dm_before, dm_now]) -> (z+, P+, innovation)``: :meth:`predict`
        with the measured disturbances ``dm_before`` (in force over the interval), then
        :meth:`update` with ``dm_now`` (in force at the measurement); without measured
        disturbances the last two inputs are left out."""
        m, nz, nm = self.model, self.nz, self.dist.measured_index.size
        z, u, y = ca.SX.sym("z", nz), ca.SX.sym("u", m.nu), ca.SX.sym("y", m.ny)
        d_before, d_now = ca.SX.sym("dm_before", nm), ca.SX.sym("dm_now", nm)
        cov = ca.SX.sym("P", nz, nz)
        lo = np.concatenate([self.x_lo, self.dist.lower])
        hi = np.concatenate([self.x_hi, self.dist.upper])

        def augmented(zz, known):
            d, bias = self.dist.symbolic(zz[m.nx :], known)
            return ca.vertcat(step(zz[: m.nx], u, d), zz[m.nx :]), m.h(zz[: m.nx], u, d) + bias

        z_next = augmented(z, d_before)[0]
        a = ca.jacobian(z_next, z)
        zp = ca.fmin(ca.fmax(z_next, lo), hi)
        pp = a @ cov @ a.T + self.Qn
        pp = 0.5 * (pp + pp.T)
        zs = ca.SX.sym("zs", nz)  # the output map and its Jacobian at the projected point
        y_s = augmented(zs, d_now)[1]
        c = ca.substitute(ca.jacobian(y_s, zs), zs, zp)
        innovation = y - ca.substitute(y_s, zs, zp)
        gain = ca.solve(c @ pp @ c.T + self.Rn, c @ pp).T
        z_new = ca.fmin(ca.fmax(zp + gain @ innovation, lo), hi)
        ikc = ca.SX.eye(nz) - gain @ c
        p_new = ikc @ pp @ ikc.T + gain @ self.Rn @ gain.T
        return ca.Function(
            "ekf_step",
            [z, cov, u, y, *([d_before, d_now] if nm else [])],
            [z_new, 0.5 * (p_new + p_new.T), innovation],
        )

    def _initial_covariance(self, measured: np.ndarray) -> np.ndarray:
        m = self.model
        sx = np.array([0.1 * v.scale for v in m.states])
        states_out = [m.output_names.index(m.state_names[i]) for i in measured]
        sx[measured] = self.r_std[states_out]
        q = np.sqrt(np.diag(self.Qn))
        sp = np.maximum(10.0 * q[m.nx :], 1e-6)
        return np.diag(np.concatenate([np.maximum(sx, 1e-9), sp]) ** 2)

    # ------------------------------------------------------------------ public
    @property
    def x_hat(self) -> np.ndarray:
        """Filtered state [state units]."""
        return self.z[: self.model.nx].copy()

    @property
    def p_hat(self) -> np.ndarray:
        """Filtered estimated disturbances (or output biases)."""
        return self.z[self.model.nx :].copy()

    def disturbances(self) -> np.ndarray:
        """Every model disturbance: estimated ones at their current estimate, the others
        known (:attr:`d_known`)."""
        return self.dist.disturbances(self.p_hat, self.d_known)

    def set_known_disturbances(self, d) -> None:
        """The measured disturbances from now on: the ``measured_disturbances`` entries
        of ``d`` (every model disturbance [model units]); the others stay nominal."""
        self.d_known = self.dist.known(d)

    def output_bias(self) -> np.ndarray:
        """Estimated additive output bias (zeros unless the bias model is used)."""
        return self.dist.bias(self.p_hat)

    def initialize(self, y, u=None, d=None) -> None:
        """Start from measured outputs ``y`` (every model output, in ``model.outputs`` order).

        States that are outputs take the measured value, the others their nominal value;
        estimated disturbances start at nominal (biases at zero). Non-finite entries are
        ignored. ``d``: the known disturbance vector (default: kept).
        """
        m = self.model
        if d is not None:
            self.set_known_disturbances(d)
        y = np.asarray(y, float).ravel()
        if y.size != m.ny:
            raise ConfigError(
                f"initialize: y needs {m.ny} values {list(m.output_names)}, got {y.size}"
            )
        x = m.nominal_state()
        measured = []
        for i, name in enumerate(m.state_names):
            if name in m.output_names and np.isfinite(y[m.output_names.index(name)]):
                x[i] = y[m.output_names.index(name)]
                measured.append(i)
        self.z = np.concatenate([np.clip(x, self.x_lo, self.x_hi), self.dist.nominal])
        self.P = self._initial_covariance(np.array(measured, int))
        self.initialized = True

    def predict(self, u) -> None:
        """Propagate the estimate over one interval with input ``u`` held."""
        z_next, a = self._predict(self.z, np.asarray(u, float), *self._known_args(self.d_known))
        z_next = np.asarray(z_next, float).ravel()
        a = np.asarray(a, float)
        if not (np.all(np.isfinite(z_next)) and np.all(np.isfinite(a))):
            self.P = self.P + self.Qn  # keep the estimate, admit more uncertainty
            return
        self.z = self._project(z_next)
        self.P = a @ self.P @ a.T + self.Qn
        self.P = 0.5 * (self.P + self.P.T)

    def update(self, y, u) -> np.ndarray:
        """Correct with measurement ``y``; non-finite entries are skipped.

        Returns:
            the innovation ``y - y_pred`` (NaN where skipped) [output units].
        """
        y = np.asarray(y, float).ravel()
        y_pred, c = self._output(self.z, np.asarray(u, float), *self._known_args(self.d_known))
        y_pred, c = np.asarray(y_pred, float).ravel(), np.asarray(c, float)
        innovation = y - y_pred
        ok = np.isfinite(innovation)
        if not ok.any() or not np.all(np.isfinite(c[ok])):
            return innovation
        c_ok, r_ok = c[ok], self.Rn[np.ix_(ok, ok)]
        s = c_ok @ self.P @ c_ok.T + r_ok
        gain = np.linalg.solve(s, c_ok @ self.P).T
        self.z = self._project(self.z + gain @ innovation[ok])
        ikc = np.eye(self.nz) - gain @ c_ok
        self.P = ikc @ self.P @ ikc.T + gain @ r_ok @ gain.T  # Joseph form: stays PSD
        self.P = 0.5 * (self.P + self.P.T)
        return innovation

    def step(self, y, u_prev, d=None) -> np.ndarray:
        """``predict(u_prev)`` (with the known disturbances in force over the interval),
        then the known disturbances ``d`` of this sample (default: unchanged), then
        ``update(y, u_prev)``: one function call where every entry of ``y`` is finite.
        Returns the innovation [output units]."""
        y = np.asarray(y, float).ravel()
        u = np.asarray(u_prev, float).ravel()
        d_before = self.d_known
        d_now = d_before if d is None else self.dist.known(d)
        if self._fused is not None and y.size == self.model.ny and np.all(np.isfinite(y)):
            known = self._known_args(d_before) + self._known_args(d_now)
            z_new, p_new, innovation = self._fused_call(u, y, known)
            if np.isfinite(z_new).all() and np.isfinite(p_new).all():
                self.z, self.P, self.d_known = z_new, p_new, d_now
                return innovation
        self.predict(u)
        self.d_known = d_now
        return self.update(y, u)

    def _fused_call(self, u, y, known) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The fused step's ``(z+, P+, innovation)`` as new arrays (through the buffer
        where the function is dense; ``P`` is symmetric, so its flat order is moot)."""
        buf = self._fused_buffer
        if buf is None:
            z_new, p_new, innovation = self._fused(self.z, self.P, u, y, *known)
            return (
                np.asarray(z_new, float).ravel(),
                np.asarray(p_new, float),
                np.asarray(innovation, float).ravel(),
            )
        z_new, p_new, innovation = buf(self.z, self.P.ravel(order="F"), u, y, *known)
        p_new = p_new.reshape(self.nz, self.nz, order="F").copy()
        return z_new.copy(), p_new, innovation.copy()

    def _project(self, z: np.ndarray) -> np.ndarray:
        nx = self.model.nx
        z = z.copy()
        z[:nx] = np.clip(z[:nx], self.x_lo, self.x_hi)
        z[nx:] = np.clip(z[nx:], self.dist.lower, self.dist.upper)
        return z


class NonlinearMeasuredStateEstimator:
    """``estimator: none``: every state is measured, disturbances stay nominal.

    Same interface as :class:`ExtendedKalmanFilter`.
    """

    def __init__(self, model: ProcessModel, measured_disturbances: Sequence[str] = ()) -> None:
        missing = [n for n in model.state_names if n not in model.output_names]
        if missing:
            raise ConfigError(
                f"estimator 'none' needs every state measured; states {missing} "
                "are not outputs of the model. Use estimator 'kalman'."
            )
        self.model = model
        self.dist = DisturbanceModel(model, (), measured_disturbances)
        self._pos = [model.output_names.index(n) for n in model.state_names]
        self.z = np.concatenate([model.nominal_state(), np.zeros(model.ny)])
        self.d_known = model.nominal_disturbance()
        self.initialized = False

    x_hat = ExtendedKalmanFilter.x_hat
    p_hat = ExtendedKalmanFilter.p_hat
    set_known_disturbances = ExtendedKalmanFilter.set_known_disturbances

    def disturbances(self) -> np.ndarray:
        """The known disturbances (measured, else nominal): none is estimated."""
        return self.d_known.copy()

    def output_bias(self) -> np.ndarray:
        return np.zeros(self.model.ny)

    def initialize(self, y, u=None, d=None) -> None:
        if d is not None:
            self.set_known_disturbances(d)
        self.update(y, u)
        self.initialized = True

    def predict(self, u) -> None:
        """Nothing to propagate: the next measurement replaces the state."""

    def update(self, y, u) -> np.ndarray:
        y = np.asarray(y, float).ravel()
        x = y[self._pos]
        ok = np.isfinite(x)
        self.z[: self.model.nx][ok] = x[ok]
        return np.zeros(self.model.ny)

    def step(self, y, u_prev, d=None) -> np.ndarray:
        if d is not None:
            self.set_known_disturbances(d)
        return self.update(y, u_prev)


class NonlinearOutputBiasEstimator:
    """``estimator: bias``: open-loop model state plus a filtered output bias.

    ``bias <- (1 - a) bias + a (y - h(x_model))`` with filter factor ``a`` (1: no filter).
    Same interface as :class:`ExtendedKalmanFilter`.
    """

    def __init__(
        self,
        model: ProcessModel,
        dt: float,
        bias_filter: float,
        substeps: int = 4,
        measured_disturbances: Sequence[str] = (),
    ) -> None:
        self.model = model
        self.dist = DisturbanceModel(model, (), measured_disturbances)
        self.alpha = float(bias_filter)
        self._step = rk4_step_function(model, dt, substeps)
        self.z = np.concatenate([model.nominal_state(), np.zeros(model.ny)])
        self.x_lo, self.x_hi = model.bounds("states")
        self.d_known = model.nominal_disturbance()
        self.initialized = False

    x_hat = ExtendedKalmanFilter.x_hat
    p_hat = ExtendedKalmanFilter.p_hat
    disturbances = NonlinearMeasuredStateEstimator.disturbances
    set_known_disturbances = ExtendedKalmanFilter.set_known_disturbances

    def output_bias(self) -> np.ndarray:
        return self.p_hat

    def initialize(self, y, u=None, d=None) -> None:
        m = self.model
        if d is not None:
            self.set_known_disturbances(d)
        y = np.asarray(y, float).ravel()
        x = m.nominal_state()
        for i, name in enumerate(m.state_names):
            if name in m.output_names and np.isfinite(y[m.output_names.index(name)]):
                x[i] = y[m.output_names.index(name)]
        self.z = np.concatenate([np.clip(x, self.x_lo, self.x_hi), np.zeros(m.ny)])
        self.update(y, m.nominal_input() if u is None else u)
        self.initialized = True

    def predict(self, u) -> None:
        m = self.model
        x = np.asarray(self._step(self.x_hat, np.asarray(u, float), self.d_known), float).ravel()
        if np.all(np.isfinite(x)):
            self.z[: m.nx] = np.clip(x, self.x_lo, self.x_hi)

    def update(self, y, u) -> np.ndarray:
        m = self.model
        y_model = m.evaluate_outputs(self.x_hat, np.asarray(u, float), self.d_known)
        innovation = np.asarray(y, float).ravel() - y_model - self.p_hat
        ok = np.isfinite(innovation)
        self.z[m.nx :][ok] += self.alpha * innovation[ok]
        return innovation

    def step(self, y, u_prev, d=None) -> np.ndarray:
        self.predict(u_prev)
        if d is not None:
            self.set_known_disturbances(d)
        return self.update(y, u_prev)


Estimator = ExtendedKalmanFilter | NonlinearMeasuredStateEstimator | NonlinearOutputBiasEstimator


def make_estimator(model: ProcessModel, settings) -> Estimator:
    """The estimator that ``settings.estimator`` names ('kalman', 'bias' or 'none')."""
    if settings.estimator == "kalman":
        return ExtendedKalmanFilter.from_settings(model, settings)
    measured = getattr(settings, "measured_disturbances", ())
    if settings.estimator == "bias":
        return NonlinearOutputBiasEstimator(
            model, settings.sample_time, settings.bias_filter, measured_disturbances=measured
        )
    if settings.estimator == "none":
        return NonlinearMeasuredStateEstimator(model, measured)
    raise ConfigError(f"estimator must be 'kalman', 'bias' or 'none', got '{settings.estimator}'")
