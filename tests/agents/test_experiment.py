"""The ``lamp experiment`` pipeline end to end on the tiny preset: files, resume, bad input.

One tiny grid (1 task, scratch + lamp_rnd, 1 seed) is run once through the CLI in spawned worker
processes and reused by the resume tests; about 30 s in all.
"""

import csv
import os
from collections import Counter
from pathlib import Path

import pytest

from lamp_agents.cli import main
from lamp_agents.experiment import ARMS, TASK_IDS, make_grid
from lamp_agents.plots import final_success_table

TASK = "LampReachTarget-v0"
ARGS = ["experiment", "--preset", "tiny", "--tasks", TASK, "--arms", "scratch", "lamp_rnd"]
ARGS += ["--seeds", "0", "--workers", "1", "--no-progress"]


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def run_cli(logdir: Path) -> None:
    assert main([*ARGS, "--logdir", str(logdir)]) == 0


def assert_one_curve_per_run(logdir: Path) -> None:
    results = rows(logdir / "results.csv")
    keys = Counter((r["arm"], r["task"], r["seed"], r["step"]) for r in results)
    assert max(keys.values()) == 1, "duplicated steps"
    assert {k[:3] for k in keys} == {("scratch", TASK, "0"), ("lamp_rnd", TASK, "0")}
    done = rows(logdir / "runs_done.csv")
    assert sorted((r["arm"], r["task"], r["seed"]) for r in done) == sorted(
        [("lamp_rnd", TASK, "0"), ("scratch", TASK, "0")]
    )


@pytest.fixture(scope="module")
def logdir(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("experiment")
    run_cli(path)
    return path


def test_tiny_grid_writes_curves_figure_and_table(logdir, capsys):
    assert_one_curve_per_run(logdir)
    results = rows(logdir / "results.csv")
    assert list(results[0]) == ["arm", "task", "seed", "step", "success_rate", "return"]
    steps = sorted(int(r["step"]) for r in results if r["arm"] == "scratch")
    assert steps == [32, 64, 96]  # log_every 32 over 96 finetuning steps
    assert all(0.0 <= float(r["success_rate"]) <= 1.0 for r in results)
    png = (logdir / "finetune_curves.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 1000
    table = (logdir / "final_success.md").read_text()
    assert "| scratch |" in table and "| lamp_rnd |" in table and TASK in table
    assert (logdir / "pretrain" / "lamp_rnd_seed0.zip").exists()


def test_rerun_skips_finished_runs(logdir, capsys):
    before = (logdir / "results.csv").read_text()
    run_cli(logdir)
    assert "0 run(s) finished" in capsys.readouterr().out
    assert (logdir / "results.csv").read_text() == before


def test_killed_run_restarts_cleanly(logdir, capsys):
    """Runs with rows but no done mark (killed mid-run) are redone without duplicated rows,
    and the shared pretraining checkpoint is reused, not retrained."""
    checkpoint = logdir / "pretrain" / "lamp_rnd_seed0.zip"
    mtime = checkpoint.stat().st_mtime_ns
    header = (logdir / "runs_done.csv").read_text().splitlines()[0]
    (logdir / "runs_done.csv").write_text(header + "\n")  # neither run finished
    with open(logdir / "results.csv", "a") as f:  # a partial curve left by the killed run
        f.write(f"scratch,{TASK},0,32,0.5,1.0\nscratch,{TASK},0,1000,0.5,1.0\n")
    run_cli(logdir)
    assert "2 run(s) finished" in capsys.readouterr().out
    assert_one_curve_per_run(logdir)
    steps = sorted(int(r["step"]) for r in rows(logdir / "results.csv") if r["arm"] == "scratch")
    assert steps == [32, 64, 96]
    assert checkpoint.stat().st_mtime_ns == mtime


@pytest.mark.parametrize(
    ("flag", "value", "valid"),
    [
        ("--arms", "bogus", ", ".join(ARMS)),
        ("--tasks", "LampNope-v0", TASK_IDS[0]),
        ("--preset", "huge", "tiny, small, paper"),
    ],
)
def test_bad_input_names_the_valid_choices(flag, value, valid, tmp_path, capsys):
    argv = [*ARGS, "--logdir", str(tmp_path), flag, value]
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert value in err and valid in err
    assert not os.listdir(tmp_path)  # refused before anything was written


def test_grid_and_table_helpers():
    with pytest.raises(ValueError, match="valid: scratch, rnd, lamp, lamp_rnd"):
        make_grid(["lamp", "nope"], [TASK], [0])
    seeds = {0: [(10, 0.0, 1.0), (20, 0.5, 2.0)], 1: [(10, 0.0, 1.0), (20, 1.0, 3.0)]}
    curves = {("lamp", TASK): seeds}
    assert "| lamp | 0.75 ± 0.25 (n=2) |" in final_success_table(curves)


def test_help_lists_the_subcommands(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "experiment" in out and "plot" in out
