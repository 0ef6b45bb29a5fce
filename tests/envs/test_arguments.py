"""lamp_envs.arguments: the argparse types every command line shares."""

import argparse

import pytest

from lamp_envs.arguments import non_negative_int, positive_float, positive_int


@pytest.mark.parametrize(
    ("kind", "text", "value"),
    [(positive_int, "3", 3), (non_negative_int, "0", 0), (positive_float, "3e-4", 3e-4)],
)
def test_good_words_become_values(kind, text, value):
    assert kind(text) == value


@pytest.mark.parametrize(
    ("kind", "text", "message"),
    [
        (positive_int, "0", "must be positive, got 0"),
        (positive_int, "2.5", "'2.5' is not an integer"),
        (non_negative_int, "-1", "must be >= 0, got -1"),
        (positive_float, "0", "must be positive and finite, got 0"),
        (positive_float, "nan", "must be positive and finite, got nan"),
        (positive_float, "inf", "must be positive and finite, got inf"),
        (positive_float, "fast", "'fast' is not a number"),
    ],
)
def test_bad_words_say_why(kind, text, message):
    with pytest.raises(argparse.ArgumentTypeError, match=f"^{message}$"):
        kind(text)


def test_the_demo_refuses_an_out_that_is_a_file(tmp_path, capsys):
    from lamp_envs.demo import main

    taken = tmp_path / "taken"
    taken.write_text("mine")  # it raised FileExistsError with a traceback
    with pytest.raises(SystemExit) as exit_info:
        main(["--out", str(taken), "--envs", "LampReachTarget-v0", "--episodes", "1"])
    assert exit_info.value.code == 2
    assert f"--out {taken} is a file: give a folder" in capsys.readouterr().err
    assert taken.read_text() == "mine"
