"""The run contract (lamp_agents.common.runs), the same for every agent through the CLI: the
same files, a run killed with SIGKILL resumed where it stopped, a finished one left alone, a
logdir with other settings refused by name; and pretraining, then finetuning from its logdir."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lamp_agents.cli import main
from lamp_agents.common.registry import AGENTS
from lamp_agents.common.runs import CONFIG_FILE, DONE_FILE, SCHEMA, read_curve
from tests.deadlines import deadline

TASK = "LampReachTarget-v0"
TINY = ["--preset", "tiny", "--max-episode-steps", "10", "--eval-every", "20", "--no-progress"]
CHECKPOINTS = {"feature-sac": "model.zip", "mwm": "checkpoint.pt", "ppo": "model.zip"}
# A field of each agent's that shapes its networks, set to a value its tiny preset does not have.
NETWORK_CHANGE = {"feature-sac": "net_arch=48,48", "mwm": "rssm_deter=40", "ppo": "image_size=40"}
RECORD_KEYS = {"schema", "agent", "kind", "env_id", "preset", "config", "steps", "eval_every",
               "seed", "device", "version", "reward_model", "reward_checkpoint"}  # fmt: skip


def refused(argv: list[str], capsys: pytest.CaptureFixture) -> str:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    return capsys.readouterr().err


def test_every_agent_is_registered_for_every_command() -> None:
    assert set(AGENTS) == set(CHECKPOINTS)
    for entry in AGENTS.values():
        api = entry.api()
        assert entry.name == api.AGENT and api.DEFAULT_PRESET in api.PRESETS
        assert api.get_config() == api.PRESETS[api.DEFAULT_PRESET]
        for name in ("train_from_scratch", "pretrain", "finetune", "with_novelty"):
            assert callable(getattr(api, name)), (entry.name, name)


def sigkill_after_first_evaluation(argv: list[str], logdir: Path, checkpoint: str) -> None:
    """Run ``lamp`` with ``argv`` in a process of its own and SIGKILL it once its first
    evaluation and checkpoint are on disk, whatever it is writing at that moment."""
    command = [sys.executable, "-m", "lamp_agents.cli", *argv]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    process = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    limit = deadline(120)
    while time.monotonic() < limit and process.poll() is None:
        if read_curve(logdir) and (logdir / checkpoint).is_file():
            break
        time.sleep(0.02)
    alive = process.poll() is None
    process.send_signal(signal.SIGKILL)
    _, err = process.communicate()
    assert alive, f"the run ended before it could be killed: {err.decode()[-2000:]}"


@pytest.mark.parametrize("agent", sorted(CHECKPOINTS))
def test_a_killed_run_resumes_a_finished_one_is_left_and_others_are_refused(
    agent, tmp_path, capsys
) -> None:
    logdir = tmp_path / "run"
    argv = ["train", "--agent", agent, "--env", TASK, "--steps", "60", "--logdir", str(logdir),
            *TINY]  # fmt: skip
    sigkill_after_first_evaluation(argv, logdir, CHECKPOINTS[agent])
    first = read_curve(logdir)
    assert first and int(first[0]["step"]) == 20
    assert not (logdir / DONE_FILE).exists()
    capsys.readouterr()

    assert main(argv) == 0
    out = capsys.readouterr().out
    assert f"resuming {logdir} (its last evaluation at env step {first[-1]['step']})" in out
    rows = read_curve(logdir)
    assert rows[0] == first[0]  # kept as it was: the run went on, it did not start again
    steps = [int(row["step"]) for row in rows]
    assert steps == [20, 40, 60]  # PPO too: its rollouts stop at the budget, one row at its end
    assert {CONFIG_FILE, "curve.csv", DONE_FILE, CHECKPOINTS[agent]} <= {
        p.name for p in logdir.iterdir()
    }
    record = json.loads((logdir / CONFIG_FILE).read_text())
    assert set(record) >= RECORD_KEYS and record["schema"] == SCHEMA
    assert (record["agent"], record["kind"], record["preset"]) == (agent, "scratch", "tiny")
    assert (record["steps"], record["eval_every"], record["seed"]) == (60, 20, 0)
    assert record["config"]["max_episode_steps"] == 10
    done = json.loads((logdir / DONE_FILE).read_text())
    assert done["env_steps"] == steps[-1]

    files = {p: p.stat().st_mtime_ns for p in logdir.rglob("*") if p.is_file()}
    assert main(argv) == 0
    assert "had finished before: nothing to do" in capsys.readouterr().out
    assert {p: p.stat().st_mtime_ns for p in logdir.rglob("*") if p.is_file()} == files

    other = [*argv[:5], "--steps", "80", "--logdir", str(logdir), *TINY[:3], "12", *TINY[4:],
             "--seed", "1"]  # fmt: skip
    with pytest.raises(SystemExit):
        main(other)
    out, err = capsys.readouterr()
    assert f"{logdir} holds a run with other settings (" in err
    for named in ("config.max_episode_steps: saved 10, given 12", "seed: saved 0, given 1"):
        assert named in err
    # a larger budget is no difference of its own: the message says what else must match, and
    # nothing claimed the run was being extended
    assert "; steps: saved" not in err and "(steps: saved" not in err
    assert "a larger --steps extends it only with" in err
    assert "extending" not in out
    assert {p: p.stat().st_mtime_ns for p in logdir.rglob("*") if p.is_file()} == files


@pytest.mark.parametrize("agent", sorted(CHECKPOINTS))
def test_a_larger_budget_goes_on_from_the_finished_runs_last_checkpoint(
    agent, tmp_path, capsys
) -> None:
    logdir = tmp_path / "run"
    argv = ["train", "--agent", agent, "--env", TASK, "--logdir", str(logdir), *TINY]
    assert main([*argv, "--steps", "40"]) == 0
    first = read_curve(logdir)
    assert [int(row["step"]) for row in first] == [20, 40]
    capsys.readouterr()

    assert main([*argv, "--steps", "80"]) == 0
    out = capsys.readouterr().out
    assert f"extending {logdir} from 40 to 80 env steps (its last evaluation at env step 40)" in out
    rows = read_curve(logdir)
    assert rows[: len(first)] == first  # the first steps were not run again
    steps = [int(row["step"]) for row in rows]
    assert steps == [20, 40, 60, 80]
    assert "finished (80 env steps)" in out
    assert json.loads((logdir / CONFIG_FILE).read_text())["steps"] == 80
    assert json.loads((logdir / DONE_FILE).read_text())["env_steps"] == steps[-1]

    err = refused([*argv, "--steps", "60"], capsys)  # a smaller budget is another run
    assert "steps: saved 80, given 60" in err


@pytest.mark.parametrize("agent", sorted(CHECKPOINTS))
def test_finetune_takes_the_pretrainings_logdir(agent, tmp_path, capsys) -> None:
    pre, fin = tmp_path / "pre", tmp_path / "fin"
    steps = ["--steps", "20", *TINY]
    assert main(["pretrain", "--agent", agent, "--logdir", str(pre), *steps]) == 0
    assert json.loads((pre / CONFIG_FILE).read_text())["kind"] == "pretrain"
    finetune = ["finetune", "--agent", agent, "--env", TASK, "--logdir", str(fin)]
    err = refused([*finetune, "--checkpoint", str(pre / CHECKPOINTS[agent]), *TINY[2:]], capsys)
    assert "--checkpoint takes a pretraining's logdir" in err and f"give {pre}" in err
    err = refused([*finetune, "--checkpoint", str(pre), "--steps", "20", *TINY], capsys)
    assert "finetuning takes the pretraining's config: use --set, not --preset" in err
    err = refused([*finetune, "--checkpoint", str(pre), *TINY[2:], "--set", NETWORK_CHANGE[agent]],
                  capsys)  # fmt: skip
    field = NETWORK_CHANGE[agent].split("=")[0]
    assert f"{field} is the pretraining's" in err and "loads the pretrained networks" in err
    assert not fin.exists()
    assert main([*finetune, "--checkpoint", str(pre), "--steps", "20", *TINY[2:]]) == 0
    record = json.loads((fin / CONFIG_FILE).read_text())
    assert (record["kind"], record["pretrained"]) == ("finetune", str(pre))
    assert record["preset"] == "tiny"
    assert read_curve(fin) and (fin / DONE_FILE).is_file()


def test_a_run_refused_before_it_starts_leaves_no_record_behind(tmp_path, capsys) -> None:
    """A reward model that will not load fails after the run's record was written: the record
    goes (and the folder this command made), so the corrected command is not refused."""
    argv = ["train", "--env", TASK, "--steps", "20", *TINY, "--reward-model", "r3m"]
    new, kept = tmp_path / "new", tmp_path / "kept"
    kept.mkdir()
    for logdir in (new, kept):
        err = refused([*argv, "--logdir", str(logdir)], capsys)
        assert "checkpoint" in err
    assert not new.exists()
    assert [p.name for p in kept.iterdir()] in ([], [".lock"])


@pytest.mark.parametrize("agent", ["feature-sac", "ppo"])
def test_a_pretraining_on_a_task_env_is_refused_before_anything_is_written(agent, tmp_path):
    """feature-SAC and PPO pretrain on LampPretrain-v0 only (MWM's pretraining takes any env)."""
    api = AGENTS[agent].api()
    with pytest.raises(ValueError, match=f"pretrains on LampPretrain-v0 only, not '{TASK}'"):
        api.pretrain(TASK, tmp_path / "pre", 20, api.get_config("tiny"))
    assert not (tmp_path / "pre").exists()
