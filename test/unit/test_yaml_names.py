"""YAML 1.1 boolean words used as names (``cv_names: [y]``) are refused from the text,
with the line and the fix, before a reader turns them into ``True``."""

from __future__ import annotations

import pytest

from chem_apc.config.yaml_names import (
    YAML11_BOOLEAN_WORDS,
    boolean_names,
    check_params_files,
    check_yaml_names,
    params_files,
)
from chem_apc.errors import ConfigError

NODE = """/tank/mpc_node:
  ros__parameters:
    model: my_tank
    cv_names: [{word}]
    mv_names:
      - {word}
"""


@pytest.mark.parametrize("word", sorted(YAML11_BOOLEAN_WORDS) + ["Y", "ON", "Off"])
def test_an_unquoted_boolean_word_in_a_list_is_refused_with_the_line(word):
    text = NODE.format(word=word)
    with pytest.raises(ConfigError, match="quote each name") as err:
        check_yaml_names(text, "tank.yaml")
    message = str(err.value)
    assert "tank.yaml" in message and "line 4" in message and "line 6" in message
    assert "cv_names[0]" in message and f"'{word}'" in message


@pytest.mark.parametrize("quoted", ["'y'", '"on"', "yy", "y1", "true", "false", "No_2"])
def test_quoted_names_and_real_booleans_pass(quoted):
    assert boolean_names(NODE.format(word=quoted)) == []


def test_a_key_is_checked_a_scalar_value_is_not():
    assert boolean_names("limits:\n  y: [0, 1]\n") == ["line 2: limits.y is 'y'"]
    assert boolean_names("refine: yes\nenabled: off\n") == []  # a boolean parameter


def test_text_that_is_not_yaml_is_left_to_its_reader():
    assert boolean_names("a: [1, 2\n") == [] and boolean_names("") == []


def test_params_files_of_a_node_command_line_are_checked(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(NODE.format(word="n"))
    good = tmp_path / "good.yaml"
    good.write_text(NODE.format(word="'n'"))
    argv = ["mpc_node", "--ros-args", "--params-file", str(good), "--params-file", str(bad)]
    assert params_files(argv) == [str(good), str(bad)]
    with pytest.raises(ConfigError, match="bad.yaml: line 4"):
        check_params_files(argv)
    check_params_files(argv[:4])  # only the good one
