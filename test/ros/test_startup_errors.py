"""Start-up errors of the installed nodes: one [FATAL] line naming the key or the file,
exit code 2, no traceback; what the README documents as accepted is accepted."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.ros

from rosharness import write_yaml  # noqa: E402

PLANT = """/cstr/plant_sim_node:
  ros__parameters:
    model: nonlinear_cstr
    mode: free_running
    real_time_factor: 1000.0
    duration: 1.0
{extra}"""

EXITS_ON_IMPORT = "import sys\nsys.exit(3)\n"
RAISES_ON_IMPORT = "raise RuntimeError('broken plant module')\n"


def _run(launch, path, **kwargs):
    proc = launch("plant_sim_node", path, **kwargs)
    code = proc.wait(60.0)
    return code, proc.output()


def _assert_one_fatal_line(code, out, *needles):
    assert code == 2, out
    assert "Traceback" not in out, out
    fatal = [line for line in out.splitlines() if line.startswith("[FATAL]")]
    assert len(fatal) == 1, out
    for needle in needles:
        assert needle in fatal[0], out


@pytest.mark.parametrize(
    "case, text, needle",
    [
        (
            "ros_refuses_mixed_list",
            PLANT.format(extra="    initial_state: [1.0, 'a']\n"),
            "bad.yaml",
        ),
        (
            "ros_refuses_a_list_mixing_ints_and_doubles",
            PLANT.format(extra="    initial_state: [2, 350.0]\n"),
            "'initial_state' [2, 350.0] mixes types",
        ),
        (
            "a_key_given_twice",
            PLANT.format(extra="    duration: 0.2\n"),
            "'duration' is given twice (lines 6 and 7)",
        ),
        (
            "negative_seed",
            PLANT.format(extra="    seed: -1\n"),
            "'seed' must be >= 0",
        ),
        (
            "no_ros__parameters",
            "/cstr/plant_sim_node:\n  model: nonlinear_cstr\n",
            "ros__parameters",
        ),
        (
            "infinite_duration",
            PLANT.format(extra="").replace("duration: 1.0", "duration: .inf"),
            "'duration'",
        ),
        (
            "infinite_noise",
            PLANT.format(extra="    measurement_noise_std: [.inf, 0.1]\n"),
            "'measurement_noise_std'",
        ),
        (
            "yaml11_boolean_name",
            PLANT.format(extra="    measured_disturbances: [on]\n"),
            "quote each name",
        ),
        (
            "nan_duration",
            PLANT.format(extra="").replace("duration: 1.0", "duration: .nan"),
            "'duration'",
        ),
    ],
)
def test_bad_params_file_exits_2_with_one_line(tmp_path, launch, case, text, needle):
    path = write_yaml(tmp_path / "bad.yaml", text)
    code, out = _run(launch, path)
    _assert_one_fatal_line(code, out, needle)


@pytest.mark.parametrize(
    "source, needle", [(EXITS_ON_IMPORT, "SystemExit(3)"), (RAISES_ON_IMPORT, "broken plant")]
)
def test_user_module_failing_on_import_exits_2_naming_the_file(tmp_path, launch, source, needle):
    module = tmp_path / "my_plant.py"
    module.write_text(source)
    path = write_yaml(
        tmp_path / "plant.yaml",
        PLANT.format(extra=f"    model_module: {module}\n").replace(
            "model: nonlinear_cstr", "model: my_plant"
        ),
    )
    code, out = _run(launch, path)
    _assert_one_fatal_line(code, out, "my_plant.py", needle)


def test_explicit_empty_list_is_the_documented_default(tmp_path, launch):
    path = write_yaml(tmp_path / "empty.yaml", PLANT.format(extra="    initial_state: []\n"))
    code, out = _run(launch, path)
    assert code == 0, out
    assert "ready" in out


MPC = """/column/mpc_node:
  ros__parameters:
    model: distillation_column
    prediction_horizon: 5
    control_horizon: 2
{extra}"""

WRONG_EQUATIONS = """import casadi as ca

from chem_apc.models import ProcessModel, Variable, register_model


@register_model
class TwoStatesOneEquation(ProcessModel):
    name = "two_states_one_equation"
    states = (Variable("a", "m", 0.0, 1.0, 0.5), Variable("b", "m", 0.0, 1.0, 0.5))
    inputs = (Variable("u", "m/min", 0.0, 1.0, 0.5, rate_limit=1.0),)
    outputs = states
    time_unit = "min"
    seconds_per_time_unit = 60.0
    sample_time = 1.0

    def dynamics(self, x, u, d):
        return [u["u"] - x["a"]]  # b's equation forgotten
"""


@pytest.mark.parametrize(
    "case, node, text, needle",
    [
        (
            "duplicated_cv_names",
            "mpc_node",
            MPC.format(extra="    cv_names: [T_top, T_top]\n"),
            "'cv_names'",
        ),
        (
            "infinite_setpoint",
            "mpc_node",
            MPC.format(extra="    setpoints: [.inf, 0.0]\n"),
            "'setpoints'",
        ),
        (
            "infinite_weight",
            "mpc_node",
            MPC.format(extra="    cv_weights: [.inf, 8.0]\n"),
            "'cv_weights'",
        ),
        (
            "absurd_weight",
            "mpc_node",
            MPC.format(extra="    cv_weights: [1.0e300, 8.0]\n"),
            "'cv_weights'",
        ),
        (
            "absurd_soft_limit",
            "mpc_node",
            MPC.format(extra="    cv_upper: [-1.0e300, 1.0e300]\n"),
            "'cv_upper' of 'T_top' = -1e+300 K is outside its plausible range",
        ),
        (
            "initial_move_length",
            "mpc_node",
            MPC.format(extra="    initial_move: [0.0]\n"),
            "'initial_move'",
        ),
        (
            "initial_move_range",
            "mpc_node",
            MPC.format(extra="    initial_move: [1.0e6, 0.0]\n"),
            "'initial_move'",
        ),
        (
            "schedule_unknown_cv",
            "plant_sim_node",
            PLANT.format(extra="    setpoint_schedule:\n      names: [X]\n      initial: [1.0]\n"),
            "'setpoint_schedule.names'",
        ),
        (
            "duplicated_schedule_names",
            "plant_sim_node",
            PLANT.format(
                extra="    setpoint_schedule:\n      names: [C, C]\n      initial: [1.0, 2.0]\n"
            ),
            "'setpoint_schedule.names'",
        ),
        (
            "initial_state_range",
            "plant_sim_node",
            PLANT.format(extra="    initial_state: [2.0, 1.0e9]\n"),
            "'initial_state'",
        ),
        (
            "initial_input_length",
            "plant_sim_node",
            PLANT.format(extra="    initial_input: [0.1]\n"),
            "'initial_input'",
        ),
        (
            "absurd_process_noise",
            "plant_sim_node",
            PLANT.format(extra="    process_noise_std: [1.0e300, 0.0]\n"),
            "'process_noise_std'",
        ),
    ],
)
def test_bad_values_exit_2_naming_the_key(tmp_path, launch, case, node, text, needle):
    path = write_yaml(tmp_path / "bad.yaml", text)
    ns = "/column" if node == "mpc_node" else "/cstr"
    proc = launch(node, path, namespace=ns)
    _assert_one_fatal_line(proc.wait(60.0), proc.output(), needle)


RTO = """/cstr/rto_node:
  ros__parameters:
    model: cstr_rto
{extra}"""

NMPC = """/cstr/mpc_node:
  ros__parameters:
    model: nonlinear_cstr
    controller: nonlinear
    cv_names: [T]
    setpoints: [350.0]
{extra}"""


@pytest.mark.parametrize(
    "node, text, needles",
    [
        (
            "plant_sim_node",
            PLANT.format(extra="    model_parameters: {V: -1.0}\n"),
            ("model_parameters.V", "(0, inf) m3", "liquid volume"),
        ),
        (
            "rto_node",
            RTO.format(extra="    model_parameters: {A1: 0.0}\n"),
            ("model_parameters.A1", "(0, inf) 1/h"),
        ),
        (
            "rto_node",
            RTO.format(extra="    model_parameters: {product_price: -1.0}\n"),
            ("model_parameters.product_price", "(0, inf) $/kg"),
        ),
        (
            "mpc_node",
            NMPC.format(extra="    model_parameters: {k0: 0.0}\n"),
            ("model_parameters.k0", "(0, inf) 1/min"),
        ),
    ],
)
def test_a_model_constant_outside_its_declared_range_exits_2_naming_key_range_and_file(
    tmp_path, launch, node, text, needles
):
    path = write_yaml(tmp_path / "bad.yaml", text)
    proc = launch(node, path)
    _assert_one_fatal_line(proc.wait(60.0), proc.output(), *needles, "bad.yaml")


def test_model_with_the_wrong_number_of_equations_exits_2_naming_it(tmp_path, launch):
    module = tmp_path / "two_states.py"
    module.write_text(WRONG_EQUATIONS)
    text = PLANT.format(extra=f"    model_module: {module}\n").replace(
        "model: nonlinear_cstr", "model: two_states_one_equation"
    )
    code, out = _run(launch, write_yaml(tmp_path / "plant.yaml", text))
    _assert_one_fatal_line(code, out, "two_states_one_equation", "dynamics()", "1 equations")


def test_infinite_soft_limits_mean_none_and_are_accepted(tmp_path, launch):
    text = MPC.format(extra="    cv_upper: [.inf, 1.0]\n    cv_lower: [-.inf, -.inf]\n")
    proc = launch("mpc_node", write_yaml(tmp_path / "soft.yaml", text), namespace="/column")
    deadline = 60.0
    import time

    start = time.monotonic()
    while "ready" not in proc.output() and time.monotonic() - start < deadline:
        assert proc.proc.poll() is None, proc.output()
        time.sleep(0.2)
    assert "ready" in proc.output(), proc.output()
    assert proc.signal() == 0


def test_a_bad_blas_thread_count_exits_2_naming_the_variable(tmp_path, launch, monkeypatch):
    monkeypatch.setenv("CHEM_APC_BLAS_THREADS", "two")
    code, out = _run(launch, write_yaml(tmp_path / "plant.yaml", PLANT.format(extra="")))
    _assert_one_fatal_line(code, out, "CHEM_APC_BLAS_THREADS", "'two'")


def test_a_bad_executor_name_exits_2_naming_the_variable(tmp_path, launch, monkeypatch):
    monkeypatch.setenv("CHEM_APC_EXECUTOR", "multi")
    code, out = _run(launch, write_yaml(tmp_path / "plant.yaml", PLANT.format(extra="")))
    _assert_one_fatal_line(code, out, "CHEM_APC_EXECUTOR", "'multi'", "events")
