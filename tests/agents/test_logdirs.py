"""A command pointed at the wrong kind of folder is refused before it writes there: a run in an
experiment's logdir, one agent's run in another's, an experiment in a run's folder, a plot of
a file that is not a curve."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lamp_agents.cli import main
from lamp_agents.common.locks import logdir_kind

# a run that would be short if it started (it must not)
QUICK = ["--steps", "1", "--no-progress", "--max-episode-steps", "5"]


def folder(path: Path, files: dict[str, str]) -> dict[str, str]:
    path.mkdir()
    for name, text in files.items():
        (path / name).write_text(text)
    return files


def unchanged(path: Path, files: dict[str, str]) -> bool:
    return sorted(p.name for p in path.iterdir()) == sorted(files) and all(
        (path / name).read_text() == text for name, text in files.items()
    )


@pytest.fixture
def logdirs(tmp_path: Path) -> dict[str, tuple[Path, dict[str, str]]]:
    kinds = {
        "experiment": {".driver.lock": "", "config.json": json.dumps({"agent_overrides": {}})},
        "feature-sac": {"config.json": json.dumps({"agent": "feature-sac"}), "model.zip": "z"},
        "mwm": {"checkpoint.pt": "c", "metrics.csv": "kind,step\n"},
    }
    return {kind: (tmp_path / kind, folder(tmp_path / kind, f)) for kind, f in kinds.items()}


def test_the_kind_of_a_folder(logdirs, tmp_path):
    for kind, (path, _) in logdirs.items():
        assert logdir_kind(path) == kind
    assert logdir_kind(tmp_path / "new") is None


@pytest.mark.parametrize(
    ("command", "target", "message"),
    [  # each used to write there: the run's config.json over the experiment's, or mixed files
        (["train", "--env", "LampReachTarget-v0"], "experiment", "is a lamp experiment's logdir"),
        (["train", "--agent", "mwm", "--env", "LampReachTarget-v0"], "experiment",
         "is a lamp experiment's logdir"),
        (["pretrain"], "mwm", "holds a mwm agent's run: give this feature-sac run another"),
        (["train", "--agent", "mwm", "--env", "LampReachTarget-v0"], "feature-sac",
         "holds a feature-sac agent's run: give this mwm run another --logdir"),
    ],
)  # fmt: skip
def test_a_run_is_refused_in_another_kind_of_logdir(command, target, message, logdirs, capsys):
    path, files = logdirs[target]
    with pytest.raises(SystemExit) as exit_info:
        main([*command, "--logdir", str(path), *QUICK])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert unchanged(path, files)


def test_an_experiment_is_refused_in_a_runs_folder(logdirs, capsys):
    # it used to write its locks there, then blame "runs of another configuration"
    for kind in ("feature-sac", "mwm"):
        path, files = logdirs[kind]
        argv = ["experiment", "--preset", "tiny", "--arms", "scratch", "--seeds", "0"]
        with pytest.raises(SystemExit):
            main([*argv, "--workers", "0", "--no-progress", "--logdir", str(path)])
        err = capsys.readouterr().err
        assert f"{path} holds a {kind} agent's run, not an experiment: pass another" in err
        assert unchanged(path, files)


def test_plotting_a_file_that_is_not_a_curve(logdirs, capsys):
    # it used to fail with "'utf-8' codec can't decode byte ..."
    path, _ = logdirs["feature-sac"]
    (path / "model.zip").write_bytes(b"PK\x03\x04\x92\x00")
    with pytest.raises(SystemExit):
        main(["plot", str(path / "model.zip"), "--out", str(path / "curves.png")])
    err = capsys.readouterr().err
    assert "model.zip is a file, not a run's folder or its curve.csv / metrics.csv" in err
    assert not (path / "curves.png").exists()


@pytest.mark.parametrize("kind", ["experiment", "feature-sac"])
def test_diagnose_names_what_the_folder_holds(kind, logdirs, capsys):
    # it used to say "no MWM checkpoint at LOGDIR/checkpoint.pt"
    path, files = logdirs[kind]
    with pytest.raises(SystemExit):
        main(["diagnose", str(path)])
    what = "an experiment's logdir" if kind == "experiment" else "a feature-sac agent's run"
    assert f"{path} is {what}: lamp diagnose checks an MWM run's folder" in capsys.readouterr().err
    assert unchanged(path, files)


@pytest.mark.parametrize(
    "command",
    [["train", "--env", "LampReachTarget-v0", *QUICK],
     ["experiment", "--preset", "tiny", "--arms", "scratch", "--seeds", "0", "--workers", "0",
      "--no-progress"]],
)  # fmt: skip
def test_a_folder_of_other_files_is_refused_and_left_as_it_was(command, tmp_path, capsys):
    # train refused it after writing its .lock there; experiment did not refuse it at all
    path = tmp_path / "notes"
    files = folder(path, {"notes.txt": "mine"})
    with pytest.raises(SystemExit) as exit_info:
        main([*command, "--logdir", str(path)])
    assert exit_info.value.code == 2
    assert f"{path} holds files of no lamp run or experiment (notes.txt)" in capsys.readouterr().err
    assert unchanged(path, files)


def test_a_run_of_another_kind_is_named_and_an_empty_logdir_refused(tmp_path, capsys):
    run = tmp_path / "scratch"
    argv = ["--preset", "tiny", "--steps", "20", "--max-episode-steps", "10", "--no-progress",
            "--eval-every", "20", "--set", "eval_episodes=1", "--logdir"]  # fmt: skip
    assert main(["train", "--env", "LampReachTarget-v0", *argv, str(run)]) == 0
    capsys.readouterr()
    with pytest.raises(SystemExit):  # it said "prompt_style: not saved (an older lamp's run)"
        main(["pretrain", *argv, str(run)])
    err = capsys.readouterr().err
    assert "holds a scratch run, not a pretrain one (lamp train wrote it)" in err
    assert "older lamp" not in err
    with pytest.raises(SystemExit):  # it was the current folder
        main(["train", "--env", "LampReachTarget-v0", *argv, ""])
    assert "--logdir: an empty path: give a folder" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # it was mkdir's "[Errno 20] Not a directory"
        main(["train", "--env", "LampReachTarget-v0", *argv, str(run / "config.json" / "sub")])
    assert f"{run / 'config.json'} is a file, so" in capsys.readouterr().err


def test_plotting_runs_with_no_rows_or_to_a_path_that_is_not_a_png(tmp_path, capsys):
    # both wrote a figure: a blank one, or "curves" reported where matplotlib wrote curves.png
    run = tmp_path / "run"
    folder(run, {"curve.csv": "step,success_rate,return,eval_return,seconds\n"})
    with pytest.raises(SystemExit):
        main(["plot", str(run), "--out", str(tmp_path / "c.png")])
    assert f"no evaluations or episodes yet in {run}: nothing to draw" in capsys.readouterr().err
    (run / "curve.csv").write_text("step,success_rate,return,eval_return,seconds\n10,0.5,1,0,2\n")
    with pytest.raises(SystemExit):
        main(["plot", str(run), "--out", str(tmp_path / "c")])
    assert "give a path ending in .png" in capsys.readouterr().err
    assert main(["plot", str(run), "--out", str(tmp_path / "c.png")]) == 0
    assert not (tmp_path / "c").exists() and (tmp_path / "c.png").is_file()
