"""Linear state and disturbance estimation for offset-free linear MPC.

The plant model is linearised (deviation variables) and augmented with random-walk
disturbance states ``p``::

    [x; p][k+1] = A_a [x; p][k] + B_a u[k] + c_a        (c_a: drift of a non-steady point)
    y[k]        = C_a [x; p][k] + D u[k-1]

``p`` is either a chosen set of the model's disturbances (entering through ``Bd`` and
``Dd``: an *input* disturbance model) or one additive bias per output (an *output*
disturbance model). The measurement at time k is taken before the new move, while
``u[k-1]`` is still applied, hence ``D u[k-1]``.

Measured disturbances ``m`` (deviations from the operating point's ``d0``) are known
inputs, not states: their columns of ``Bd`` and ``Dd`` are ``B_m`` and ``D_m``::

    [x; p][k+1] = A_a [x; p][k] + B_a u[k] + B_m m[k] + c_a
    y[k]        = C_a [x; p][k] + D u[k-1] + D_m m[k]

``m[k]`` is the value measured at sample k, in force over the interval that follows (as
the plant simulator publishes it); the estimator keeps it (:attr:`LinearEstimator.dm`)
for the next prediction.

Three estimators share one interface (:class:`LinearEstimator`):

* :class:`SteadyStateKalmanFilter` -- the filtered-form steady-state Kalman filter;
* :class:`OutputBiasEstimator` -- open-loop model prediction plus a filtered output bias
  (the DMC-style correction);
* :class:`MeasuredStateEstimator` -- states read from the outputs, no offset correction.

:func:`build_augmented_model` is also meant for other estimators that need the
augmented linear model.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from chem_apc.errors import ConfigError
from chem_apc.models.base import LinearStateSpaceModel, ProcessModel
from chem_apc.models.discretize import discrete_linearization

_UNIT_CIRCLE_TOL = 1e-9


@dataclass(frozen=True)
class AugmentedModel:
    """The linear deviation model augmented with disturbance states.

    Attributes:
        A, B, C, D: augmented matrices (``na x na``, ``na x nu``, ``ny x na``, ``ny x nu``).
        offset: constant drift ``c_a`` per step (zero at a steady operating point).
        nx: number of model states (the first ``nx`` augmented states).
        kind: ``'input'`` (model disturbances), ``'output'`` (output bias) or ``'none'``.
        disturbance_names: names of the disturbance states, in order.
        disturbance_index: positions of estimated model disturbances (``'input'`` only).
        Bm, Dm: columns of ``Bd`` (rows of the augmented state, zero for ``p``) and ``Dd``
            of the measured disturbances (``na x nm``, ``ny x nm``).
        measured_index: positions of the measured disturbances in the model's vector.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    offset: np.ndarray
    nx: int
    kind: str
    disturbance_names: tuple[str, ...]
    disturbance_index: np.ndarray
    Bm: np.ndarray | None = None
    Dm: np.ndarray | None = None
    measured_index: np.ndarray | None = None

    def __post_init__(self) -> None:
        na, ny = self.A.shape[0], self.C.shape[0]
        if self.measured_index is None:
            object.__setattr__(self, "measured_index", np.zeros(0, int))
        nm = len(self.measured_index)
        if self.Bm is None:
            object.__setattr__(self, "Bm", np.zeros((na, nm)))
        if self.Dm is None:
            object.__setattr__(self, "Dm", np.zeros((ny, nm)))

    @property
    def nm(self) -> int:
        """Number of measured disturbances (known inputs)."""
        return len(self.measured_index)

    @property
    def na(self) -> int:
        return self.A.shape[0]

    @property
    def nd(self) -> int:
        return self.na - self.nx

    @property
    def nu(self) -> int:
        return self.B.shape[1]

    @property
    def ny(self) -> int:
        return self.C.shape[0]


def linear_deviation_model(
    model: ProcessModel,
    dt: float,
    operating_point: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """Discrete-time deviation model of ``model`` with period ``dt``.

    A :class:`LinearStateSpaceModel` gives its own matrices; any other model its
    zero-order-hold linearisation at ``operating_point`` (x0, u0, d0; default nominal).
    Returns A, B, Bd, C, D, Dd, f0 (drift per step, zero at a steady state), x0, u0,
    d0, y0.
    """
    if isinstance(model, LinearStateSpaceModel):
        m = model.matrices()
        x0, u0, d0 = (
            (model.nominal_state(), model.nominal_input(), model.nominal_disturbance())
            if operating_point is None
            else (np.asarray(v, float) for v in operating_point)
        )
        f0 = m["A"] @ x0 + m["B"] @ u0 + m["Bd"] @ d0 - x0
        return {
            **m,
            "D": np.zeros((model.ny, model.nu)),
            "Dd": np.zeros((model.ny, model.nd)),
            "f0": f0,
            "x0": x0,
            "u0": u0,
            "d0": d0,
            "y0": m["C"] @ x0,
        }
    if operating_point is None:
        operating_point = (
            model.nominal_state(),
            model.nominal_input(),
            model.nominal_disturbance(),
        )
    x0, u0, d0 = (np.asarray(v, float) for v in operating_point)
    return discrete_linearization(model, x0, u0, d0, dt=dt)


def build_augmented_model(
    lin: Mapping[str, np.ndarray],
    model: ProcessModel,
    estimated: Sequence[str] = (),
    kind: str | None = None,
    measured: Sequence[str] = (),
) -> AugmentedModel:
    """Augment the deviation model ``lin`` (keys A, B, Bd, C, D, Dd, f0) with disturbances.

    Args:
        lin: discrete-time deviation model, as from
            :func:`chem_apc.models.discretize.discrete_linearization`.
        model: the process model (for disturbance and output names).
        estimated: model disturbances to estimate; empty: one output bias per output.
        kind: force ``'none'`` (no disturbance states); default from ``estimated``.
        measured: model disturbances that are measured (known inputs ``B_m``, ``D_m``;
            none of them in ``estimated``).
    """
    a, b, c = (np.atleast_2d(np.asarray(lin[k], float)) for k in ("A", "B", "C"))
    nx, nu, ny = a.shape[0], b.shape[1], c.shape[0]
    d = np.asarray(lin.get("D", np.zeros((ny, nu))), float).reshape(ny, nu)
    f0 = np.asarray(lin.get("f0", np.zeros(nx)), float).reshape(nx)
    kind = kind or ("input" if estimated else "output")
    bd_all = np.asarray(lin.get("Bd", np.zeros((nx, model.nd))), float).reshape(nx, model.nd)
    dd_all = np.asarray(lin.get("Dd", np.zeros((ny, model.nd))), float).reshape(ny, model.nd)
    m_idx = np.array([model.index("disturbances", n) for n in measured], int)
    both = sorted(set(measured) & set(estimated))
    if both:
        raise ConfigError(
            f"{both} are both measured and estimated; a measured disturbance is a known "
            "input: remove it from 'estimated_disturbances'"
        )
    known = {"measured_index": m_idx, "Dm": dd_all[:, m_idx]}
    if kind == "none":
        return AugmentedModel(
            a, b, c, d, f0, nx, "none", (), np.zeros(0, int), bd_all[:, m_idx], **known
        )
    if kind == "input":
        idx = np.array([model.index("disturbances", n) for n in estimated], int)
        bd, dd = bd_all[:, idx], dd_all[:, idx]
        names = tuple(estimated)
    else:
        idx = np.zeros(0, int)
        bd, dd = np.zeros((nx, ny)), np.eye(ny)
        names = tuple(f"{n}_bias" for n in model.output_names)
    nd = len(names)
    a_aug = np.block([[a, bd], [np.zeros((nd, nx)), np.eye(nd)]])
    b_aug = np.vstack([b, np.zeros((nd, nu))])
    c_aug = np.hstack([c, dd])
    off = np.concatenate([f0, np.zeros(nd)])
    b_m = np.vstack([bd_all[:, m_idx], np.zeros((nd, len(m_idx)))])
    return AugmentedModel(a_aug, b_aug, c_aug, d, off, nx, kind, names, idx, b_m, **known)


def check_detectability(aug: AugmentedModel, state_names: Sequence[str]) -> None:
    """Raise :class:`ConfigError` unless ``(A_a, C_a)`` is detectable (PBH test).

    Every mode with ``|lambda| >= 1`` -- the random-walk disturbances included -- must be
    observable from the outputs, or the estimator cannot converge and offset-free
    control is lost.
    """
    if aug.nd > aug.ny:
        raise ConfigError(
            f"{aug.nd} disturbances {list(aug.disturbance_names)} cannot be estimated from "
            f"{aug.ny} measured outputs; estimate at most {aug.ny} "
            "(set 'estimated_disturbances' to fewer names, or leave it empty for output bias)"
        )
    na = aug.na
    for lam in np.linalg.eigvals(aug.A):
        if abs(lam) < 1.0 - _UNIT_CIRCLE_TOL:
            continue
        pbh = np.vstack([lam * np.eye(na) - aug.A, aug.C.astype(complex)])
        if np.linalg.matrix_rank(pbh, tol=1e-9 * max(1.0, np.abs(pbh).max())) >= na:
            continue
        if abs(lam - 1.0) < 1e-6 and aug.nd:
            raise ConfigError(
                "the augmented model is not detectable: the disturbances "
                f"{list(aug.disturbance_names)} cannot be told apart from each other or from "
                f"a steady state of {list(state_names)} through the outputs (rank "
                "[I-A, -Bd; C, Dd] < nx + nd). Choose other 'estimated_disturbances' "
                "(ones that move the outputs independently) or leave it empty to use one "
                "output bias per output"
            )
        raise ConfigError(
            f"the model is not detectable: the mode with eigenvalue {lam:.4g} (|.|>=1) is not "
            "seen by the outputs, so no estimator can track it. Measure more outputs or "
            "stabilise that mode in a lower control layer"
        )


class LinearEstimator:
    """Common interface: ``z`` is the augmented deviation state ``[x; p]``; ``dm`` the
    measured disturbances (deviations) in force since the last sample (known inputs)."""

    def __init__(self, aug: AugmentedModel) -> None:
        self.aug = aug
        self.z = np.zeros(aug.na)
        self.dm = np.zeros(aug.nm)
        self._known = bool(aug.nm) and bool(np.any(aug.Bm) or np.any(aug.Dm))
        self._feedthrough = bool(np.any(aug.D))

    def _take(self, dm: np.ndarray | None) -> None:
        """Keep this sample's measured disturbances (None: unchanged)."""
        if dm is not None and self.dm.size:
            self.dm = np.array(dm, float).reshape(self.aug.nm)

    def initialize(self, dy: np.ndarray, du: np.ndarray, dm: np.ndarray | None = None) -> None:
        """Bumpless start: ``z`` reproduces ``dy`` and is as close to steady as possible
        (at input ``du`` and measured disturbances ``dm``)."""
        self._take(dm)
        self.z = steady_consistent_state(self.aug, dy, du, self.dm)

    def predict(self, du_prev: np.ndarray, dm: np.ndarray | None = None) -> None:
        """Advance the estimate over one interval with input ``du_prev`` and the measured
        disturbances in force over it (no measurement); then keep ``dm``, this sample's."""
        a = self.aug
        z = a.A @ self.z + a.B @ du_prev + a.offset
        if self._known:
            z += a.Bm @ self.dm
        self.z = z
        self._take(dm)

    def update(self, dy: np.ndarray, du_prev: np.ndarray, dm: np.ndarray | None = None) -> None:
        """Advance over the last interval (move ``du_prev``) and correct with ``dy``
        (``dm``: the measured disturbances of this sample)."""
        raise NotImplementedError

    def innovation(self, dy: np.ndarray, du_prev: np.ndarray) -> np.ndarray:
        a = self.aug
        e = dy - a.C @ self.z
        if self._feedthrough:
            e -= a.D @ du_prev
        if self._known:
            e -= a.Dm @ self.dm
        return e


def steady_consistent_state(
    aug: AugmentedModel, dy: np.ndarray, du: np.ndarray, dm: np.ndarray | None = None
) -> np.ndarray:
    """``z`` with ``C_a z + D du + D_m dm = dy`` exactly, closest to a steady state at
    input ``du`` (and measured disturbances ``dm``).

    Among the states that reproduce the measurement, the one with the smallest
    steady-state residual ``||(I - A) z - B du - B_m dm - c||`` is taken, so that a plant
    found at rest is estimated at rest (with the mismatch carried by the disturbances).
    """
    c = aug.C
    known = dm is not None and aug.nm > 0
    target = dy - aug.D @ du - (aug.Dm @ dm if known else 0.0)
    z_p = np.linalg.lstsq(c, target, rcond=None)[0]
    null = sla.null_space(c)
    if null.size == 0:
        return z_p
    nx = aug.nx
    e = (np.eye(aug.na) - aug.A)[:nx]
    g = aug.B[:nx] @ du + aug.offset[:nx] + (aug.Bm[:nx] @ dm if known else 0.0)
    t = np.linalg.lstsq(e @ null, g - e @ z_p, rcond=None)[0]
    return z_p + null @ t


class SteadyStateKalmanFilter(LinearEstimator):
    """Filtered-form steady-state Kalman filter on the augmented model.

    Args:
        aug: augmented model.
        process_std: state-noise std per model state [state units per step].
        disturbance_std: random-walk std per disturbance state [its units per step].
        measurement_std: measurement-noise std per output [output units].

    Raises:
        ConfigError: if the Riccati equation has no stabilising solution.
    """

    def __init__(
        self,
        aug: AugmentedModel,
        process_std: np.ndarray,
        disturbance_std: np.ndarray,
        measurement_std: np.ndarray,
    ) -> None:
        super().__init__(aug)
        process_std = np.asarray(process_std, float).reshape(aug.nx)
        disturbance_std = np.asarray(disturbance_std, float).reshape(aug.nd)
        measurement_std = np.asarray(measurement_std, float).reshape(aug.ny)
        if aug.nd and np.any(disturbance_std <= 0):
            raise ConfigError(
                "'disturbance_noise' must be > 0 for every estimated disturbance, or the "
                f"filter never moves them and offset-free control is lost; got {disturbance_std}"
            )
        if np.any(measurement_std <= 0):
            raise ConfigError(
                f"'measurement_noise' must be > 0 for every output; got {measurement_std}"
            )
        q = np.diag(np.concatenate([process_std, disturbance_std]) ** 2)
        r = np.diag(measurement_std**2)
        try:
            p = sla.solve_discrete_are(aug.A.T, aug.C.T, q, r)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise ConfigError(
                f"the Kalman filter's Riccati equation has no stabilising solution ({exc}); "
                "make 'process_noise' positive for the model's unstable or integrating "
                "states"
            ) from exc
        s = aug.C @ p @ aug.C.T + r
        self.covariance = p
        self.gain = np.linalg.solve(s, aug.C @ p).T
        closed = (np.eye(aug.na) - self.gain @ aug.C) @ aug.A
        radius = max(abs(np.linalg.eigvals(closed)))
        if not radius < 1.0:
            raise ConfigError(
                f"the steady-state Kalman filter is not stable (spectral radius {radius:.4g}); "
                "check the noise figures and the detectability of the model"
            )
        # predict and correct in one product: z <- W [z; du; dm_old; dy; dm_new] + w
        k, filt = self.gain, np.eye(aug.na) - self.gain @ aug.C
        self._w = np.hstack([closed, filt @ aug.B - k @ aug.D, filt @ aug.Bm, k, -k @ aug.Dm])
        self._w0 = filt @ aug.offset

    def update(self, dy: np.ndarray, du_prev: np.ndarray, dm: np.ndarray | None = None) -> None:
        old = self.dm
        self._take(dm)
        self.z = self._w.dot(np.concatenate([self.z, du_prev, old, dy, self.dm])) + self._w0


class OutputBiasEstimator(LinearEstimator):
    """Open-loop model prediction of the states plus a filtered output bias.

    ``p <- (1 - alpha) p + alpha (y - C x - D u - D_m m)``; ``alpha = 1`` takes the last
    mismatch as it is. The states are never corrected, so the model must be open-loop
    stable.
    """

    def __init__(self, aug: AugmentedModel, alpha: float) -> None:
        if aug.kind != "output":
            raise ConfigError(
                "the 'bias' estimator estimates one output bias per output; "
                "leave 'estimated_disturbances' empty or use 'kalman'"
            )
        radius = max(abs(np.linalg.eigvals(aug.A[: aug.nx, : aug.nx])), default=0.0)
        if radius >= 1.0:
            raise ConfigError(
                f"the 'bias' estimator predicts the states open loop, but the model is not "
                f"open-loop stable (spectral radius {radius:.4g}); use estimator 'kalman'"
            )
        if not 0.0 < alpha <= 1.0:
            raise ConfigError(
                f"'bias_filter' must be in (0, 1] for the 'bias' estimator, got {alpha}"
            )
        super().__init__(aug)
        self.alpha = float(alpha)

    def update(self, dy: np.ndarray, du_prev: np.ndarray, dm: np.ndarray | None = None) -> None:
        self.predict(du_prev, dm)
        nx = self.aug.nx
        self.z[nx:] = self.z[nx:] + self.alpha * self.innovation(dy, du_prev)


class MeasuredStateEstimator(LinearEstimator):
    """States read from the outputs by least squares (``C`` of full column rank)."""

    def __init__(self, aug: AugmentedModel) -> None:
        if aug.nd:
            raise ConfigError(
                "estimator 'none' estimates no disturbances; leave "
                "'estimated_disturbances' empty or use 'kalman'"
            )
        if np.linalg.matrix_rank(aug.C) < aug.nx:
            raise ConfigError(
                f"estimator 'none' needs every state measured (rank C = {aug.nx}), but rank C "
                f"= {np.linalg.matrix_rank(aug.C)}; use estimator 'kalman'"
            )
        super().__init__(aug)
        self._pinv = np.linalg.pinv(aug.C)
        self._pinv_d = self._pinv @ aug.D
        self._pinv_dm = self._pinv @ aug.Dm

    def _read(self, dy: np.ndarray, du: np.ndarray) -> np.ndarray:
        z = self._pinv.dot(dy)
        if self._feedthrough:
            z -= self._pinv_d @ du
        if self._known:
            z -= self._pinv_dm @ self.dm
        return z

    def initialize(self, dy: np.ndarray, du: np.ndarray, dm: np.ndarray | None = None) -> None:
        self._take(dm)
        self.z = self._read(dy, du)

    def update(self, dy: np.ndarray, du_prev: np.ndarray, dm: np.ndarray | None = None) -> None:
        self._take(dm)
        self.z = self._read(dy, du_prev)


def build_estimator(
    kind: str,
    aug: AugmentedModel,
    process_std: np.ndarray,
    disturbance_std: np.ndarray,
    measurement_std: np.ndarray,
    bias_filter: float,
    state_names: Sequence[str],
) -> LinearEstimator:
    """The estimator ``kind`` ('kalman', 'bias' or 'none') for ``aug``, checked."""
    if kind == "none":
        return MeasuredStateEstimator(aug)
    check_detectability(aug, state_names)
    if kind == "bias":
        return OutputBiasEstimator(aug, bias_filter)
    if kind == "kalman":
        return SteadyStateKalmanFilter(aug, process_std, disturbance_std, measurement_std)
    raise ConfigError(f"unknown estimator '{kind}'; use 'kalman', 'bias' or 'none'")
