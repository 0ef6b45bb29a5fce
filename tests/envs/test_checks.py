"""lamp_envs.checks: the one wording of a bad choice, shared by the three packages."""

import re

import pytest

from lamp_envs.checks import check_choice, check_choices


def test_a_valid_choice_passes():
    check_choice("arm", "lamp", ["scratch", "lamp"])
    check_choices("prompt style", [1, 6], range(1, 7))
    check_choices("arm", [], ["lamp"])


def test_unknown_names_are_named_as_names_with_the_valid_ones():
    message = "unknown arm 'nope', 'vlm2'; valid: scratch, lamp"
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        check_choices("arm", ["lamp", "nope", "vlm2"], ("scratch", "lamp"))
    with pytest.raises(ValueError, match=r"^unknown prompt style '2'; valid: 1, 2$"):
        check_choice("prompt style", "2", (1, 2))


def test_a_bool_is_no_number():
    with pytest.raises(ValueError, match="unknown prompt style True"):
        check_choice("prompt style", True, (1, 2))
    check_choice("flag", True, (True, False))


def test_the_demo_names_an_unknown_env(capsys):
    from lamp_envs.demo import main

    with pytest.raises(SystemExit):
        main(["--envs", "LampReachTarget-v0", "LampNope-v0"])
    assert "unknown env id 'LampNope-v0'; valid: LampPretrain-v0" in capsys.readouterr().err
