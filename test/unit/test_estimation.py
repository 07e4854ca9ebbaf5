"""Linear estimators of chem_apc.estimation.kalman, checked against independent numbers:
hand-derived detectability cases, a Riccati recursion iterated to convergence, and the
true disturbances of a simulated plant."""

from __future__ import annotations

import numpy as np
import pytest

from chem_apc.errors import ConfigError
from chem_apc.estimation.kalman import (
    MeasuredStateEstimator,
    OutputBiasEstimator,
    SteadyStateKalmanFilter,
    build_augmented_model,
    build_estimator,
    check_detectability,
    steady_consistent_state,
)
from chem_apc.models.base import LinearStateSpaceModel, Variable
from chem_apc.models.registry import create_model


def _column_lin():
    m = create_model("distillation_column")
    mats = m.matrices()
    lin = {**mats, "D": np.zeros((2, 2)), "Dd": np.zeros((2, 2)), "f0": np.zeros(2)}
    return m, lin


def _toy(a, b, c, bd, n_dist=None):
    """A LinearStateSpaceModel with the given matrices (not registered)."""
    a, b, c = np.atleast_2d(a), np.atleast_2d(b), np.atleast_2d(c)
    bd = np.atleast_2d(bd)
    nx, nu, ny = a.shape[0], b.shape[1], c.shape[0]
    nd = bd.shape[1] if n_dist is None else n_dist

    class Toy(LinearStateSpaceModel):
        name = "toy_for_estimation"
        states = tuple(Variable(f"x{i}", "-", -10, 10) for i in range(nx))
        inputs = tuple(Variable(f"u{i}", "-", -1, 1) for i in range(nu))
        disturbances = tuple(Variable(f"d{i}", "-", -1, 1) for i in range(nd))
        outputs = tuple(Variable(f"y{i}", "-", -10, 10) for i in range(ny))
        A, B, C, Bd = a.tolist(), b.tolist(), c.tolist(), bd.tolist()

    m = Toy()
    lin = {**m.matrices(), "D": np.zeros((ny, nu)), "Dd": np.zeros((ny, nd)), "f0": np.zeros(nx)}
    return m, lin


def test_augmented_model_blocks():
    m, lin = _column_lin()
    aug = build_augmented_model(lin, m, ("load_top", "load_bottom"))
    assert aug.kind == "input" and aug.na == 4 and aug.nd == 2
    np.testing.assert_allclose(aug.A[:2, 2:], lin["Bd"])
    np.testing.assert_allclose(aug.A[2:, 2:], np.eye(2))
    bias = build_augmented_model(lin, m, ())
    assert bias.kind == "output"
    np.testing.assert_allclose(bias.C, np.hstack([lin["C"], np.eye(2)]))
    assert bias.disturbance_names == ("T_top_bias", "T_bottom_bias")


def test_detectability_accepts_column_models():
    m, lin = _column_lin()
    check_detectability(build_augmented_model(lin, m, ("load_top", "load_bottom")), m.state_names)
    check_detectability(build_augmented_model(lin, m, ()), m.state_names)


def test_more_disturbances_than_outputs_is_refused():
    m, lin = _toy([[0.9, 0.0], [0.0, 0.8]], [[1.0], [0.5]], [[1.0, 1.0]], np.eye(2))
    with pytest.raises(ConfigError, match="at most 1"):
        check_detectability(build_augmented_model(lin, m, ("d0", "d1")), m.state_names)


def test_indistinguishable_disturbances_are_refused():
    # both disturbances enter the same state the same way: rank [I-A, -Bd; C, 0] = 3 < 4
    m, lin = _toy([[0.9, 0.1], [0.0, 0.8]], np.eye(2), np.eye(2), [[1.0, 1.0], [0.0, 0.0]])
    with pytest.raises(ConfigError, match="estimated_disturbances"):
        check_detectability(build_augmented_model(lin, m, ("d0", "d1")), m.state_names)


def test_unobservable_unstable_mode_is_refused():
    # x0 grows (1.1) and no output sees it
    m, lin = _toy([[1.1, 0.0], [0.0, 0.5]], np.eye(2), [[0.0, 1.0]], [[0.0], [1.0]])
    with pytest.raises(ConfigError, match="not detectable"):
        check_detectability(build_augmented_model(lin, m, ("d0",)), m.state_names)


def test_kalman_gain_matches_iterated_riccati_recursion():
    m, lin = _column_lin()
    aug = build_augmented_model(lin, m, ("load_top", "load_bottom"))
    q_std, d_std, r_std = np.array([0.05, 0.05]), np.array([0.02, 0.03]), np.array([0.1, 0.1])
    kf = SteadyStateKalmanFilter(aug, q_std, d_std, r_std)
    q = np.diag(np.concatenate([q_std, d_std]) ** 2)
    r = np.diag(r_std**2)
    p = np.eye(aug.na)
    for _ in range(5000):  # covariance recursion of the predictor form
        s = aug.C @ p @ aug.C.T + r
        p = aug.A @ (p - p @ aug.C.T @ np.linalg.solve(s, aug.C @ p)) @ aug.A.T + q
    gain = p @ aug.C.T @ np.linalg.inv(aug.C @ p @ aug.C.T + r)
    np.testing.assert_allclose(kf.gain, gain, rtol=1e-8, atol=1e-10)


def test_kalman_recovers_true_load_disturbance():
    m, lin = _column_lin()
    aug = build_augmented_model(lin, m, ("load_top", "load_bottom"))
    kf = SteadyStateKalmanFilter(aug, [0.01, 0.01], [0.05, 0.05], [0.01, 0.01])
    a, b, bd = lin["A"], lin["B"], lin["Bd"]
    d_true = np.array([0.3, -0.2])
    x, u = np.zeros(2), np.array([0.1, -0.4])
    kf.initialize(np.zeros(2), np.zeros(2))
    for _ in range(300):
        x = a @ x + b @ u + bd @ d_true
        kf.update(x, u)
    np.testing.assert_allclose(kf.z[2:], d_true, atol=1e-9)
    np.testing.assert_allclose(kf.z[:2], x, atol=1e-9)


def test_steady_consistent_state_reproduces_a_plant_at_rest():
    m, lin = _column_lin()
    a, b, bd = lin["A"], lin["B"], lin["Bd"]
    u, d = np.array([0.4, -1.0]), np.array([0.2, 0.1])
    x_ss = np.linalg.solve(np.eye(2) - a, b @ u + bd @ d)
    z_in = steady_consistent_state(
        build_augmented_model(lin, m, ("load_top", "load_bottom")), x_ss, u
    )
    np.testing.assert_allclose(z_in, np.concatenate([x_ss, d]), atol=1e-12)
    # output-bias model: states at the model's own steady state, bias takes the mismatch
    z_b = steady_consistent_state(build_augmented_model(lin, m, ()), x_ss, u)
    x_model = np.linalg.solve(np.eye(2) - a, b @ u)
    np.testing.assert_allclose(z_b[:2], x_model, atol=1e-12)
    np.testing.assert_allclose(z_b[:2] + z_b[2:], x_ss, atol=1e-12)


def test_output_bias_filter_converges_to_constant_offset():
    m, lin = _column_lin()
    aug = build_augmented_model(lin, m, ())
    est = OutputBiasEstimator(aug, alpha=0.5)
    a, b = lin["A"], lin["B"]
    offset, u, x = np.array([0.7, -0.3]), np.array([0.2, 0.3]), np.zeros(2)
    est.initialize(np.zeros(2), np.zeros(2))
    for _ in range(200):
        x = a @ x + b @ u
        est.update(x + offset, u)
    np.testing.assert_allclose(est.z[2:], offset, atol=1e-9)


def test_bias_estimator_refuses_unstable_model():
    m, lin = _toy([[1.05]], [[1.0]], [[1.0]], [[1.0]])
    with pytest.raises(ConfigError, match="open-loop stable"):
        OutputBiasEstimator(build_augmented_model(lin, m, ()), 0.5)


def test_measured_state_estimator_needs_full_column_rank():
    m, lin = _toy([[0.9, 0.0], [0.0, 0.8]], np.eye(2), [[1.0, 1.0]], [[0.0], [1.0]])
    with pytest.raises(ConfigError, match="rank"):
        MeasuredStateEstimator(build_augmented_model(lin, m, (), kind="none"))


@pytest.mark.parametrize(
    "dist_std, meas_std, match",
    [
        ([0.0, 0.1], [0.1, 0.1], "disturbance_noise"),
        ([0.1, 0.1], [0.0, 0.1], "measurement_noise"),
    ],
)
def test_kalman_refuses_zero_noise(dist_std, meas_std, match):
    m, lin = _column_lin()
    aug = build_augmented_model(lin, m, ("load_top", "load_bottom"))
    with pytest.raises(ConfigError, match=match):
        SteadyStateKalmanFilter(aug, [0.1, 0.1], dist_std, meas_std)


def test_build_estimator_unknown_kind():
    m, lin = _column_lin()
    with pytest.raises(ConfigError, match="unknown estimator"):
        build_estimator(
            "ekf",
            build_augmented_model(lin, m, ()),
            [0.1] * 2,
            [0.1] * 2,
            [0.1] * 2,
            0.5,
            m.state_names,
        )


@pytest.mark.parametrize(
    "kind, linear_type, nonlinear_type",
    [
        ("kalman", "SteadyStateKalmanFilter", "ExtendedKalmanFilter"),
        ("bias", "OutputBiasEstimator", "NonlinearOutputBiasEstimator"),
        ("none", "MeasuredStateEstimator", "NonlinearMeasuredStateEstimator"),
    ],
)
def test_factories_build_the_estimator_the_settings_name(kind, linear_type, nonlinear_type):
    """The estimators a controller gets injected come from the settings alone."""
    from chem_apc.control.config import resolve_settings
    from chem_apc.estimation.factory import linear_estimator, nonlinear_estimator

    model = create_model("distillation_column")
    settings = resolve_settings(model, {"model": "distillation_column", "estimator": kind})
    lin = linear_estimator(model, settings)
    assert type(lin).__name__ == linear_type
    assert (lin.aug.nx, lin.aug.nu, lin.aug.ny) == (2, 2, 2)
    assert lin.aug.nd == (0 if kind == "none" else 2)  # output biases unless 'none'
    assert type(nonlinear_estimator(model, settings)).__name__ == nonlinear_type


def test_measured_disturbances_are_known_inputs_of_every_estimator():
    """A measured disturbance is a column of Bd (and Dd), not a state: the Kalman filter's
    fused update equals predict-then-correct written out with it (the value of the last
    interval in the prediction, this sample's in the output), and a plant driven by it
    is tracked with zero innovation by all three estimators."""
    m, lin = _column_lin()
    lin = {**lin, "Dd": np.array([[0.3, 0.0], [0.0, 0.0]]), "f0": np.array([0.01, -0.02])}
    aug = build_augmented_model(lin, m, ("load_bottom",), measured=("load_top",))
    assert aug.nd == 1 and aug.nm == 1 and aug.measured_index.tolist() == [0]
    np.testing.assert_array_equal(aug.Bm, [[1.0], [0.0], [0.0]])
    np.testing.assert_array_equal(aug.Dm, [[0.3], [0.0]])
    kf = SteadyStateKalmanFilter(aug, [0.1, 0.1], [0.05], [0.1, 0.1])
    rng = np.random.default_rng(5)
    z, dm_old = rng.normal(size=3), np.array([0.2])
    kf.z, kf.dm = z.copy(), dm_old.copy()
    du, dy, dm_new = rng.normal(size=2), rng.normal(size=2), np.array([-0.4])
    pred = aug.A @ z + aug.B @ du + aug.Bm @ dm_old + aug.offset
    expected = pred + kf.gain @ (dy - aug.C @ pred - aug.D @ du - aug.Dm @ dm_new)
    kf.update(dy, du, dm_new)
    np.testing.assert_allclose(kf.z, expected, rtol=1e-12, atol=1e-14)
    assert kf.dm.tolist() == [-0.4]
    with pytest.raises(ConfigError, match="both measured and estimated"):
        build_augmented_model(lin, m, ("load_top",), measured=("load_top",))
    # the plant x+ = A x + B u + Bd d + f0, y = x + Dd d, with d = (load_top, 0) known and
    # the estimate started right: every estimator stays on the true state, bias zero
    a, b = np.array(m.A), np.array(m.B)
    for kind in ("kalman", "bias", "none"):
        est_aug = build_augmented_model(
            lin, m, (), "none" if kind == "none" else None, measured=("load_top",)
        )
        est = build_estimator(kind, est_aug, [0.1] * 2, [0.05] * 2, [0.1] * 2, 0.5, m.state_names)
        x, d = np.array([0.5, -0.2]), np.array([0.1])
        est.z, est.dm = np.concatenate([x, np.zeros(est_aug.nd)]), d.copy()
        for k in range(5):
            u = rng.normal(size=2)
            x = a @ x + b @ u + np.array([d[0], 0.0]) + lin["f0"]  # (last interval's d)
            d = np.array([0.1 + 0.05 * k])
            est.update(x + lin["Dd"][:, :1] @ d, u, d)
            np.testing.assert_allclose(est.z[:2], x, atol=1e-12, err_msg=kind)
            np.testing.assert_allclose(est.z[2:], 0.0, atol=1e-12, err_msg=kind)
