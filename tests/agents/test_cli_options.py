"""Options a command would not use are refused, not dropped: each of these used to be accepted
and ignored."""

from __future__ import annotations

import json

import pytest

from lamp_agents.cli import build_parser, main
from lamp_agents.common import commands
from lamp_agents.common.registry import AGENTS
from lamp_agents.common.runs import EVAL_EVERY, package_version

RUN = ["train", "--agent", "mwm", "--env", "LampReachTarget-v0", "--logdir", "unused"]


def refused(argv: list[str], capsys: pytest.CaptureFixture) -> str:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    return capsys.readouterr().err


def test_the_run_flags_mean_the_same_for_every_agent() -> None:
    # --max-episode-steps was a config field of one agent and an argument of the other, and
    # --eval-every was ignored by MWM
    for agent in AGENTS:
        argv = ["train", "--agent", agent, "--env", "LampReachTarget-v0", "--logdir", "unused"]
        args = build_parser().parse_args([*argv, "--max-episode-steps", "20"])
        assert commands.config(args).max_episode_steps == 20
        assert build_parser().parse_args(argv).eval_every == EVAL_EVERY
    args = build_parser().parse_args([*RUN, "--max-episode-steps", "20",
                                      "--set", "max_episode_steps=40"])  # fmt: skip
    with pytest.raises(ValueError, match="^--max-episode-steps and --set max_episode_steps"):
        commands.config(args)


def test_every_set_given_applies() -> None:
    """A second --set used to replace the first: eval_episodes=20 was silently dropped."""
    args = build_parser().parse_args([*RUN, "--set", "eval_episodes=20", "--set", "train_every=2"])
    config = commands.config(args)
    assert (config.eval_episodes, config.train_every) == (20, 2)
    experiment = build_parser().parse_args(
        ["experiment", "--set", "n_steps=3", "--set", "critic_layer_norm=true"]
    )
    assert experiment.set == ["n_steps=3", "critic_layer_norm=true"]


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


def test_finetuning_takes_no_other_language_model(tmp_path, capsys) -> None:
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


def test_a_refused_setting_prints_its_message_without_the_usage_block(tmp_path, capsys) -> None:
    """The usage block is for a line argparse cannot parse; a setting refused after parsing
    says only what is wrong."""
    argv = ["train", "--env", "LampReachTarget-v0", "--logdir", str(tmp_path / "run")]
    err = refused([*argv, "--set", "gama=0.9"], capsys)
    assert err.startswith("lamp train: error: ") and "gama" in err and "usage:" not in err
    assert "usage: lamp train" in refused([*argv, "--steps", "many"], capsys)


def test_the_presets_line_of_the_help_names_every_agents_presets() -> None:
    from lamp_agents.cli import AGENT_PRESETS

    for name, agent in AGENTS.items():
        api = agent.api()
        named = sorted(api.PRESETS, key=lambda p: p != api.DEFAULT_PRESET)
        listed = [p.replace(" (its default)", "") for p in
                  AGENT_PRESETS.split(f"{name}: ")[1].split(";")[0].split(", ")]  # fmt: skip
        assert sorted(listed) == sorted(named) and listed[0] == api.DEFAULT_PRESET, name


def test_finetune_help_leaves_out_what_finetuning_takes_from_its_pretraining(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["finetune", "--help"])
    usage = capsys.readouterr().out
    assert "--preset" not in usage and "--reward-model" not in usage
    assert "agent presets" not in usage


def test_ctrl_c_says_how_to_go_on_in_one_line(monkeypatch, capsys) -> None:
    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(commands, "train", interrupted)
    assert main(["train", "--env", "LampReachTarget-v0", "--logdir", "unused"]) == 130
    err = capsys.readouterr().err
    assert err.strip() == (
        "lamp train: interrupted (the same command goes on from the last checkpoint)"
    )


def test_a_checkpoint_of_the_wrong_kind_is_refused_with_the_way_out(tmp_path, capsys) -> None:
    pre = tmp_path / "pre"
    pre.mkdir()
    saved = {"agent": "mwm", "kind": "pretrain", "config": {}}
    (pre / "config.json").write_text(json.dumps(saved))
    (pre / "checkpoint.pt").write_text("")
    argv = ["finetune", "--env", "LampReachTarget-v0", "--logdir", str(tmp_path / "ft")]
    err = refused([*argv, "--agent", "feature-sac", "--checkpoint", str(pre)], capsys)
    assert "is a mwm run, not a feature-sac pretraining (finetune it with --agent mwm)" in err
    err = refused([*argv, "--agent", "mwm", "--checkpoint", str(pre / "checkpoint.pt")], capsys)
    assert f"not the file {pre / 'checkpoint.pt'}: give {pre}" in err
    (tmp_path / "loose.pt").write_text("")  # in no run's folder: nothing to suggest
    err = refused([*argv, "--agent", "mwm", "--checkpoint", str(tmp_path / "loose.pt")], capsys)
    assert err.rstrip().endswith(f"not the file {tmp_path / 'loose.pt'}")


def test_a_finetuning_without_agent_runs_its_pretrainings_agent(tmp_path, monkeypatch) -> None:
    pre = tmp_path / "pre"
    pre.mkdir()
    (pre / "config.json").write_text(json.dumps({"agent": "mwm", "kind": "pretrain"}))
    agents = []

    def finetune(args):
        agents.append(args.agent)
        return 0

    monkeypatch.setattr(commands, "finetune", finetune)
    argv = ["finetune", "--env", "LampReachTarget-v0", "--logdir", str(tmp_path / "ft")]
    assert main([*argv, "--checkpoint", str(pre)]) == 0
    assert main([*argv, "--checkpoint", str(tmp_path / "missing")]) == 0
    assert agents == ["mwm", "feature-sac"]  # a folder that names no agent: the default's


def test_version_names_the_installed_package(capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"lamp {package_version()}"
