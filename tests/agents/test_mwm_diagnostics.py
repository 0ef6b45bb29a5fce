"""``lamp diagnose``: the five checks of an MWM task run, their parts on known inputs."""

import json

import numpy as np
import pytest

from lamp_agents.cli import main
from lamp_agents.mwm.diagnostics import action_saturation, probe_r2, return_to_go
from tests.agents.test_mwm import _cli


def test_return_to_go_is_the_discounted_sum_of_the_rewards_that_follow():
    reward = np.array([0.0, 1.0, 2.0, 3.0])  # entry 0: the reset, no reward
    assert return_to_go(reward, 0.5).tolist() == [1 + 0.5 * 2 + 0.25 * 3, 2 + 0.5 * 3, 3, 0]


def test_action_saturation_drops_the_prefill_and_splits_training_in_order(tmp_path):
    # four episodes of 4 steps: the first (the prefill) at the bounds, then ever more saturated
    per_episode = [1.0, 0.0, 0.5, 1.0]
    for index, share in enumerate(per_episode):
        action = np.zeros((5, 4), np.float32)  # entry 0 is the reset's placeholder
        action[1:, : int(share * 4)] = -1.0
        np.savez(tmp_path / f"{index:09d}-4.npz", action=action)
    (tmp_path / "000000099-4.npz.tmp").write_bytes(b"a killed write")  # not an episode
    shares, histograms = action_saturation(tmp_path, prefill=4, parts=3)
    assert shares == [0.0, 0.5, 1.0]
    assert all(abs(sum(h) - 1) < 1e-9 for h in histograms)
    assert histograms[2][0] == 1.0  # every component of the last episode in the lowest bin


def test_the_probe_finds_a_nonlinear_reward_that_its_inputs_carry_and_none_in_noise():
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (1200, 6))
    target = -np.linalg.norm(x[:, :3] - x[:, 3:], axis=1)  # a reach reward: tip and target xyz
    assert probe_r2(x[:1000], target[:1000], x[1000:], target[1000:]) > 0.8
    tip_only = x[:, :3]  # the target's position missing: most of the reward cannot be told
    assert probe_r2(tip_only[:1000], target[:1000], tip_only[1000:], target[1000:]) < 0.3
    noise = rng.normal(size=1200)
    assert probe_r2(x[:1000], noise[:1000], x[1000:], noise[1000:]) < 0.05


def test_a_task_run_is_diagnosed_through_the_cli(tmp_path, capsys):
    logdir = tmp_path / "scratch"
    train = _cli("train", "--env", "LampReachTarget-v0", "--steps", "36", "--logdir", str(logdir))
    assert main(train) == 0
    capsys.readouterr()
    argv = ["diagnose", str(logdir), "--episodes", "2", "--max-episode-steps", "12"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "reward head" in out and "wrote" in out
    saved = json.loads((logdir / "diagnosis" / "diagnosis.json").read_text())
    assert saved["env_id"] == "LampReachTarget-v0" and saved["expert_episodes"] == 2
    episode = saved["curves"]["episode"]
    assert len(episode["reward"]) == len(episode["value"]) == 13  # 12 steps + the reset
    for key in ("reward_rmse", "reward_std", "own_reward_rmse", "imagined_rmse", "value_to_return"):
        assert np.isfinite(saved[key]), key
    # tiny: three episodes, the last one scores the probes fitted on the two before it
    assert set(saved["probe_r2"]) == {"reward head", "proprio", "tokens", "latent"}
    assert all(np.isfinite(r2) and r2 <= 1 for r2 in saved["probe_r2"].values())
    # tiny's prefill is 20 steps: two of the three 12-step episodes hold policy actions
    shares = saved["action_saturation"]
    assert len(shares) == 2 and all(0 <= share <= 1 for share in shares)
    assert (logdir / "diagnosis" / "diagnosis.png").stat().st_size > 10_000
    assert main([*argv, "--out", str(tmp_path / "again")]) == 0  # the same figures again
    assert json.loads((tmp_path / "again" / "diagnosis.json").read_text()) == saved
    # The instruction is embedded by the run's own reward model: one recorded as r3m from a
    # checkpoint that is gone is named, not replaced by the builtin one.
    record = json.loads((logdir / "config.json").read_text())
    gone = str(tmp_path / "r3m_gone.pt")
    record.update(reward_model="r3m", reward_checkpoint=gone)
    (logdir / "config.json").write_text(json.dumps(record))
    with pytest.raises(SystemExit):
        main(argv)
    assert gone in capsys.readouterr().err


def test_diagnosing_a_pretraining_is_a_clear_error(tmp_path, capsys):
    logdir = tmp_path / "pre"
    assert main(_cli("pretrain", "--steps", "12", "--logdir", str(logdir))) == 0
    with pytest.raises(SystemExit):
        main(["diagnose", str(logdir)])
    assert "is not an MWM task run" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["diagnose", str(tmp_path / "nothing")])
    assert "nothing" in capsys.readouterr().err
