"""Options a command would not use are refused, not dropped: each of these used to be accepted
and ignored."""

from __future__ import annotations

import json

import pytest

from lamp_agents.cli import build_parser, main
from lamp_agents.mwm import commands as mwm_commands

RUN = ["train", "--agent", "mwm", "--env", "LampReachTarget-v0", "--logdir", "unused"]


def refused(argv: list[str], capsys: pytest.CaptureFixture) -> str:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    return capsys.readouterr().err


def test_mwm_takes_eval_every_as_its_config_field() -> None:
    # it was feature-SAC's only: an MWM run evaluated at its config's interval instead
    args = build_parser().parse_args([*RUN, "--preset", "tiny", "--eval-every", "20"])
    assert mwm_commands.config(args).eval_every == 20
    args = build_parser().parse_args([*RUN, "--eval-every", "20", "--set", "eval_every=40"])
    with pytest.raises(ValueError, match="^--eval-every and --set eval_every disagree: give one$"):
        mwm_commands.config(args)
    assert mwm_commands.config(build_parser().parse_args(RUN)).eval_every == 3_000  # small's


def test_plot_options_that_its_logdirs_do_not_take(tmp_path, capsys) -> None:
    experiment, run = tmp_path / "experiment", tmp_path / "run"
    experiment.mkdir()
    (experiment / "results.csv").write_text("arm,task,seed,step,success_rate,return\n")
    run.mkdir()
    err = refused(["plot", "--logdir", str(experiment), str(run)], capsys)
    assert f"give --logdir or logdirs, not both (['{run}'] would be ignored)" in err
    err = refused(["plot", str(experiment), "--out", "x.png", "--title", "t"], capsys)
    assert "whose figures take no --out, --title (those are for run logdirs)" in err
    assert sorted(p.name for p in experiment.iterdir()) == ["results.csv"]
    err = refused(["plot", str(run), "--bootstrap-reps", "50", "--out", str(run / "c.png")], capsys)
    assert "--bootstrap-reps is for an experiment's logdir" in err and not (run / "c.png").exists()


def test_feature_sac_finetuning_takes_no_other_language_model(tmp_path, capsys) -> None:
    pre = tmp_path / "pre"
    pre.mkdir()
    saved = {"agent": "feature-sac", "kind": "pretrain", "config": {},
             "reward_model": "builtin", "reward_checkpoint": None}  # fmt: skip
    (pre / "config.json").write_text(json.dumps(saved))
    argv = ["finetune", "--checkpoint", str(pre), "--env", "LampReachTarget-v0"]
    err = refused([*argv, "--logdir", str(tmp_path / "ft"), "--reward-model", "r3m"], capsys)
    assert "embeds the instruction with its pretraining's language model (builtin" in err
    assert not (tmp_path / "ft").exists()


def test_a_field_set_twice_is_refused(tmp_path, capsys) -> None:
    # the last value used to win silently
    argv = ["train", "--env", "LampReachTarget-v0", "--logdir", str(tmp_path / "run")]
    err = refused([*argv, "--set", "gamma=0.9", "batch_size=64", "gamma=0.95"], capsys)
    assert "--set gives gamma twice ('gamma=0.9', 'gamma=0.95')" in err
    assert not (tmp_path / "run").exists()
