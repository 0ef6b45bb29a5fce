"""The ``lamp experiment`` pipeline end to end on the tiny preset: files, statistics, kill and
resume, ablation grids, bad input.

One tiny grid (1 task, scratch + lamp, 1 seed, 1 spawned worker, feature-SAC) is launched as a
subprocess, SIGKILLed once a run has finished and the next is past its first checkpoint, and
rerun to completion with the same command; the other tests reuse its logdir. About a minute in
all.
"""

import csv
import json
import os
from pathlib import Path

import pytest

from lamp_agents.cli import build_parser, main
from lamp_agents.experiment import ARMS, TASK_IDS, get_preset, make_grid
from lamp_agents.experiment.grid import start_order
from lamp_agents.experiment.report import render
from lamp_agents.experiment.storage import claim_config
from tests.agents.grid_helpers import (
    ARGS,
    FEW_REPS,
    RUNS,
    TASK,
    Killed,
    assert_one_curve_per_run,
    kill_then_rerun,
    rows,
    run_cli,
    run_key,
)

# The tests on the module's killed grid run in one worker, in order (it builds the grid once).
on_the_grid = pytest.mark.xdist_group("tiny_grid")


@pytest.fixture(scope="module")
def killed(tmp_path_factory) -> Killed:
    """The tiny grid on the local backend, killed once a run is done and rerun to the end."""
    return kill_then_rerun(tmp_path_factory.mktemp("experiment"), rerun_here=True, mid_unit=True)


@pytest.fixture(scope="module")
def logdir(killed) -> Path:
    return killed.logdir


@on_the_grid
def test_sigkill_then_rerun_completes_every_run_once(killed):
    assert 1 <= len(killed.done) < len(RUNS), "killed mid-experiment"
    assert not killed.orphans_left, "the killed driver's workers exited with it"
    assert_one_curve_per_run(killed.logdir)
    assert f"{len(RUNS) - len(killed.done)} run(s) finished in this call" in killed.rerun_stdout
    # Runs finished before the kill were not redone: same done record, curve and model file.
    done_after = rows(killed.logdir / "runs_done.csv")
    assert all(row in done_after for row in killed.done)
    finished = {run_key(row) for row in killed.done}
    before = [row for row in killed.results if run_key(row) in finished]
    after = [row for row in rows(killed.logdir / "results.csv") if run_key(row) in finished]
    assert after == before
    for path, mtime in killed.models.items():
        assert path.stat().st_mtime_ns == mtime


@on_the_grid
def test_a_unit_killed_part_way_resumes_from_its_checkpoint(killed):
    """The run killed after its first evaluation went on from it: that curve row is kept as it
    was (its seconds too) and recorded, once, with the rows made after the kill."""
    assert len(killed.part_way) == 1
    ((folder, before),) = killed.part_way.items()
    assert [int(row["step"]) for row in before] == [30]
    after = rows(folder / "curve.csv")
    assert after[: len(before)] == before and [int(row["step"]) for row in after] == [30, 60]
    arm = folder.name.split("_")[0]
    recorded = [row for row in rows(killed.logdir / "results.csv") if row["arm"] == arm]
    assert [(r["step"], float(r["success_rate"])) for r in recorded] == [
        (r["step"], float(r["success_rate"])) for r in after
    ]


@on_the_grid
def test_tiny_grid_writes_curves_summary_figures_and_models(logdir, killed):
    results = rows(logdir / "results.csv")
    assert list(results[0]) == ["arm", "task", "seed", "step", "success_rate", "return"]
    steps = sorted(int(r["step"]) for r in results if r["arm"] == "scratch")
    assert steps == [30, 60]  # an evaluation every 30 of 60 finetuning steps
    assert all(0.0 <= float(r["success_rate"]) <= 1.0 for r in results)
    for figure in (
        "finetune_curves",
        "pretrain_curves",
        "sample_efficiency",
        "performance_profile",
        "arm_scores",
    ):
        png = (logdir / f"{figure}.png").read_bytes()
        assert png.startswith(b"\x89PNG") and len(png) > 1000, figure
    summary = json.loads((logdir / "summary.json").read_text())
    assert {(r["arm"], r["task"], str(r["seed"])) for r in summary["runs"]} == RUNS
    for arm in ("scratch", "lamp"):
        stats = summary["arms"][arm]
        low, high = stats["ci95"]
        assert low <= stats["iqm_success_auc"] <= high
    improvement = summary["probability_of_improvement"]["lamp>scratch"]
    assert improvement["ci95"][0] <= improvement["p"] <= improvement["ci95"][1]
    assert summary["bootstrap_reps"] == 100
    assert "| lamp>scratch |" in (logdir / "final_success.md").read_text()
    assert "IQM success AUC" in killed.rerun_stdout
    assert (logdir / "pretrain" / "lamp_seed0" / "model.zip").exists()
    for arm, task, seed in RUNS:
        assert (logdir / "runs" / f"{arm}_{task}_seed{seed}" / "model.zip").exists()


@on_the_grid
def test_report_renders_the_grids_numbers_from_its_files(logdir):
    """A results page's tables: every number is the one in summary.json and results.csv."""
    page = render(logdir)
    summary = json.loads((logdir / "summary.json").read_text())
    for arm, stats in summary["arms"].items():
        (low, high), iqm = stats["ci95"], stats["iqm_success_auc"]
        assert f"| {arm} | {stats['runs']} | {iqm:.2f} [{low:.2f}, {high:.2f}] |" in page
    p = summary["probability_of_improvement"]["lamp>scratch"]
    assert f"| lamp>scratch | {p['p']:.2f} [{p['ci95'][0]:.2f}, {p['ci95'][1]:.2f}] |" in page
    for row in rows(logdir / "results.csv"):
        assert f"{float(row['success_rate']):.2f} ({float(row['return']):.1f})" in page
    assert render(logdir, "summary") + "\n" + render(logdir, "runs") == page
    # The grid's run logdirs (config.json + curve.csv each), as a folder of runs.
    runs = render(logdir / "runs", "runs")
    for name in ("scratch_LampReachTarget-v0_seed0", "lamp_LampReachTarget-v0_seed0"):
        curve = rows(logdir / "runs" / name / "curve.csv")
        cells = [f"{float(r['success_rate']):.2f} ({float(r['return']):.1f})" for r in curve]
        assert f"| {name} | " in runs and all(cell in runs for cell in cells)
    header = [cell.strip() for cell in runs.splitlines()[2].split("|")]
    assert "kind" in header  # a setting the two runs differ in: scratch and finetune


@on_the_grid
def test_rerun_skips_finished_runs(logdir, capsys):
    """Nothing is retrained, rewritten or refilmed."""
    kept = [logdir / "results.csv", logdir / "runs_done.csv", *logdir.glob("*/*/model.zip")]
    before = {path: path.stat().st_mtime_ns for path in kept}
    run_cli(logdir)
    assert "0 run(s) finished" in capsys.readouterr().out
    assert {path: path.stat().st_mtime_ns for path in kept} == before


@on_the_grid
def test_plot_redraws_the_summary_with_the_bootstrap_samples_asked_for(logdir, capsys):
    assert main(["plot", "--logdir", str(logdir), "--bootstrap-reps", "50"]) == 0
    assert "IQM success AUC" in capsys.readouterr().out
    summary = json.loads((logdir / "summary.json").read_text())
    assert summary["bootstrap_reps"] == 50
    low, high = summary["arms"]["lamp"]["ci95"]
    assert low <= summary["arms"]["lamp"]["iqm_success_auc"] <= high


@on_the_grid
def test_a_run_ended_but_not_marked_done_is_recorded_once_from_its_folder(logdir, capsys):
    """A run with stray rows but no done mark (as a kill between its end and its record leaves
    it) is recorded from its own finished logdir, without duplicated rows and not retrained."""
    checkpoint = logdir / "pretrain" / "lamp_seed0" / "model.zip"
    model = logdir / "runs" / f"lamp_{TASK}_seed0" / "model.zip"
    mtime, model_mtime = checkpoint.stat().st_mtime_ns, model.stat().st_mtime_ns
    done = [row for row in rows(logdir / "runs_done.csv") if row["arm"] != "lamp"]
    with open(logdir / "runs_done.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(done[0]))
        writer.writeheader()
        writer.writerows(done)
    with open(logdir / "results.csv", "a") as f:  # a partial curve left by the killed run
        f.write(f"lamp,{TASK},0,30,0.5,1.0\nlamp,{TASK},0,1000,0.5,1.0\n")
    run_cli(logdir)
    out = capsys.readouterr().out
    assert "1 run(s) finished" in out
    assert_one_curve_per_run(logdir)
    steps = sorted(int(r["step"]) for r in rows(logdir / "results.csv") if r["arm"] == "lamp")
    assert steps == [30, 60]
    assert checkpoint.stat().st_mtime_ns == mtime
    assert model.stat().st_mtime_ns == model_mtime


def test_a_unit_folder_the_run_contract_cannot_resume_is_started_over(tmp_path, capsys):
    """An older lamp's leftovers (files, no config.json) are emptied, and the unit runs."""
    from lamp_agents.common.runs import open_run, run_record
    from lamp_agents.experiment.units import _attempt
    from lamp_agents.feature_sac.config import PRESETS as SAC_PRESETS

    folder = tmp_path / "runs" / "scratch_seed0"
    folder.mkdir(parents=True)
    (folder / "metrics.csv").write_text("step\n")
    record = run_record("feature-sac", "scratch", SAC_PRESETS["tiny"], SAC_PRESETS, env_id=TASK,
                        steps=60, eval_every=30, seed=0, device="cpu")  # fmt: skip
    seen = []

    def unit():
        seen.append(sorted(path.name for path in folder.iterdir()))
        with open_run(folder, record) as run:
            assert not run.resumed

    _attempt(folder, unit)
    assert seen == [["metrics.csv"], []]
    assert json.loads((folder / "config.json").read_text()) == record
    assert "holds files but no config.json" in capsys.readouterr().err


def test_an_ablation_grid_over_two_prompt_styles_runs(tmp_path, capsys):
    argv = ["experiment", "--preset", "tiny", "--arms", "lamp", "lamp",
            "--prompt-styles", "2", "6", "--seeds", "0", "0", "--workers", "0",
            *FEW_REPS, "--logdir", str(tmp_path)]  # fmt: skip
    assert main(argv) == 0
    out, err = capsys.readouterr()
    assert "2 run(s) finished" in out  # repeated names count once
    # the progress bar counts the pretrainings as well as the runs
    assert "pretrainings done 0/2, runs done 0/2" in err
    assert "pretrainings done 2/2, runs done 2/2" in err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["arms"]) == {"lamp", "lamp@style6"}
    pretrainings = {p.name for p in (tmp_path / "pretrain").iterdir()}
    assert pretrainings == {"lamp_seed0", "lamp@style6_seed0"}
    saved = json.loads((tmp_path / "pretrain" / "lamp@style6_seed0" / "config.json").read_text())
    assert saved["prompt_style"] == 6 and saved["config"]["alpha"] == 0.9


@pytest.mark.parametrize(
    ("flag", "value", "valid"),
    [
        ("--arms", "bogus", ", ".join(ARMS)),
        ("--tasks", "LampNope-v0", TASK_IDS[0]),
        ("--preset", "huge", "tiny, quick, small, grasp, table, paper"),
        ("--prompt-styles", "9", "1, 2, 3, 4, 5, 6"),
        ("--set", "no_such_field=1", "FeatureSACConfig has no field"),
        ("--agent", "dreamer", "invalid choice"),
        ("--reward-models", "r3m", "need --reward-checkpoint NAME=PATH"),
        ("--seeds", "-1", "must be >= 0"),  # was gymnasium's traceback from a worker
        ("--tune-instruction", "-3", "must be >= 0"),  # was accepted as 0
        ("--device", "gpu0", "not a torch device"),
        ("--device", "cuda:15", "CUDA device(s)"),  # not on this machine: refused up front
        # each of these used to be accepted: a traceback inside the run, or silently ignored
        ("--device", "xpu", "lamp runs on cpu, cuda, mps devices only"),
        ("--workers", "-1", "--workers: must be >= 0"),
        ("--set", "learning_rate=inf", "learning_rate must be a finite number, got 'inf'"),
        ("--set", "alpha=nan", "alpha must be a finite number, got 'nan'"),
        ("--reward-checkpoint", "clip=/models/clip.pt", "for ['clip'], which no run uses"),
        ("--reward-checkpoint", "r3m=/models/r3m.pt", "for ['r3m'], which no run uses"),
        ("--address", "ray://head:10001", "is a Ray cluster's: add --backend ray"),
    ],
)
def test_bad_input_names_the_valid_choices(flag, value, valid, tmp_path, capsys):
    argv = [*ARGS, "--logdir", str(tmp_path), flag, value]
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert value.split("=")[0] in err and valid in err
    assert not os.listdir(tmp_path)  # refused before anything was written


@pytest.mark.parametrize(
    ("agent", "setting", "message"),
    [  # a traceback from inside SB3 or the MWM agent, after the logdir was written, before
        ("ppo", "n_steps=-4", "n_steps must be a positive integer, got -4"),
        ("ppo", "learning_rate=0", "learning_rate must be positive, got 0.0"),
        ("mwm", "model_optimizer.warmup=-5", "weight_decay and warmup must be >= 0"),
        ("mwm", "reward_scale=1e999", "reward_scale must be a finite number"),
    ],
)
def test_bad_settings_of_every_agent_are_refused_up_front(agent, setting, message, tmp_path,
                                                          capsys):  # fmt: skip
    argv = [*ARGS, "--agent", agent, "--set", setting, "--logdir", str(tmp_path)]
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert not os.listdir(tmp_path)


@pytest.mark.parametrize(("agent", "arm"), [("ppo", "lamp"), ("mwm", "lamp")])
def test_the_same_grid_runs_on_the_other_agents(agent, arm, tmp_path, capsys):
    argv = ["experiment", "--agent", agent, "--preset", "tiny", "--arms", "scratch", arm,
            "--workers", "0", "--no-progress", *FEW_REPS, "--logdir", str(tmp_path)]  # fmt: skip
    assert main(argv) == 0
    assert "2 run(s) finished" in capsys.readouterr().out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["arms"]) == {"scratch", arm}
    saved = json.loads((tmp_path / "config.json").read_text())
    assert (saved["agent"], saved["device"]) == (agent, "cpu")
    steps = sorted(int(r["step"]) for r in rows(tmp_path / "results.csv") if r["arm"] == arm)
    assert steps and steps[-1] >= 60
    assert (tmp_path / "pretrain_curves.png").exists()


def test_ppo_refuses_the_p2e_arm_before_anything_runs(tmp_path, capsys):
    argv = ["experiment", "--agent", "ppo", "--preset", "tiny", "--arms", "scratch", "p2e",
            "--workers", "0", "--no-progress", "--logdir", str(tmp_path)]  # fmt: skip
    with pytest.raises(SystemExit):
        main(argv)
    assert "--agent ppo has no Plan2Explore" in capsys.readouterr().err
    assert not os.listdir(tmp_path)


def test_grid_counts_each_run_once_and_names_the_valid_arms():
    with pytest.raises(ValueError, match="unknown arm 'nope'; valid: scratch, p2e, rnd, lamp, vlm"):
        make_grid(["lamp", "nope"], [TASK], [0])
    # the Python API took these: -1 failed in a worker, 1.5 became seed 1
    for seed, shown in ((-1, "-1"), (1.5, "1.5"), (True, "True")):
        with pytest.raises(ValueError, match=f"^seed must be an integer >= 0, got {shown}$"):
            make_grid(["scratch"], [TASK], [0, seed])
    grid = make_grid(["scratch", "lamp"], [TASK, TASK], [1, 1, 0], prompt_styles=[2, 6])
    assert [r.name for r in grid] == [
        f"scratch_{TASK}_seed1", f"lamp_{TASK}_seed1", f"lamp@style6_{TASK}_seed1",
        f"scratch_{TASK}_seed0", f"lamp_{TASK}_seed0", f"lamp@style6_{TASK}_seed0",
    ]  # fmt: skip


def test_an_alpha_ablation_varies_the_lamp_arm_and_its_pretrainings_use_it(monkeypatch):
    from lamp_agents.experiment.runners import AgentRunner

    grid = make_grid(["scratch", "p2e", "lamp"], [TASK], [0], alphas=[0.5, 0.9, 0.5])
    assert [r.label for r in grid] == ["scratch", "p2e", "lamp@alpha0.5", "lamp"]
    assert [r.pretraining.mix for r in grid[1:]] == [1.0, 0.5, 0.9]
    with pytest.raises(ValueError, match=r"alpha must be a number in \[0, 1\], got 1.5"):
        make_grid(["lamp"], [TASK], [0], alphas=[1.5])
    with pytest.raises(ValueError, match="alphas vary the lamp arm, which this grid does not"):
        make_grid(["scratch", "p2e"], [TASK], [0], alphas=[0.5])

    runner = AgentRunner("feature-sac", get_preset("tiny"), overrides={}, reward_checkpoints={})
    used = []
    monkeypatch.setattr(runner.api, "pretrain", lambda env, folder, steps, config, **_: used.append(
        (folder, config.alpha, config.novelty)))  # fmt: skip
    for run in grid[1:]:
        runner.pretrain(run.pretraining, Path(run.pretraining.name), report=None)
    assert used == [(Path("p2e_seed0"), 1.0, "p2e"), (Path("lamp@alpha0.5_seed0"), 0.5, "p2e"),
                    (Path("lamp_seed0"), 0.9, "p2e")]  # fmt: skip


def test_runs_that_need_no_pretraining_start_beside_the_pretrainings():
    grid = make_grid(["scratch", "p2e", "lamp"], [TASK], [0])
    scratch, p2e, lamp = grid
    jobs = [p2e.pretraining, lamp.pretraining]
    # quick's grid: one worker trains scratch while the other pretrains both
    assert start_order(jobs, [scratch]) == [p2e.pretraining, scratch, lamp.pretraining]
    assert start_order([], [scratch]) == [scratch] and start_order(jobs, []) == jobs


def test_a_logdir_that_is_a_file_is_a_usage_error(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    with pytest.raises(SystemExit) as exit_info:
        main([*ARGS, "--logdir", str(tmp_path / "file")])
    assert exit_info.value.code == 2
    assert "is a file, not a folder" in capsys.readouterr().err


@on_the_grid
def test_a_logdir_refuses_another_configuration(logdir, capsys):
    before = (logdir / "results.csv").read_text()
    with pytest.raises(SystemExit) as exit_info:
        main([*ARGS, "--logdir", str(logdir), "--finetune-steps", "200"])
    assert exit_info.value.code == 2
    assert "another configuration (finetune_steps differ" in capsys.readouterr().err
    assert (logdir / "results.csv").read_text() == before


def test_a_logdir_may_go_on_on_another_device_but_not_with_other_budgets(tmp_path):
    """As a run may resume elsewhere, a grid started on a CPU may go on on a GPU."""
    claim_config(tmp_path, {"finetune_steps": 100, "device": "cpu"})
    claim_config(tmp_path, {"finetune_steps": 100, "device": "cuda"})
    assert json.loads((tmp_path / "config.json").read_text())["device"] == "cuda"
    with pytest.raises(ValueError, match=r"\(finetune_steps differ"):
        claim_config(tmp_path, {"finetune_steps": 200, "device": "cuda"})


def test_quick_preset_is_the_default():
    """``lamp experiment`` alone is the README's main job: the quick preset, Figure 5's arms on
    one task and seed, with the feature-SAC agent."""
    args = build_parser().parse_args(["experiment"])
    assert (args.preset, args.agent, args.arms, args.tasks, args.seeds) == (
        "quick", "feature-sac", None, None, None,
    )  # fmt: skip
    quick = get_preset("quick")
    assert (quick.tasks, quick.seeds, quick.arms) == ((TASK,), (0,), ("scratch", "p2e", "lamp"))
    assert quick.eval_episodes >= 20


def test_the_grasp_preset_is_four_arms_on_the_cup_with_three_seeds():
    grasp = get_preset("grasp")
    grid = make_grid(grasp.arms, grasp.tasks, grasp.seeds)
    assert {run.task for run in grid} == {"LampPickUpCup-v0"}
    pretrainings = {run.pretraining for run in grid if run.pretraining is not None}
    assert (len(grid), len(pretrainings)) == (12, 9)  # as the preset's docs page says


def test_help_lists_the_subcommands(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert "experiment" in out and "plot" in out
