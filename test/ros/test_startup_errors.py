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
