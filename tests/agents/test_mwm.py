"""The MWM agent with the ``tiny`` preset: the math of its parts, its updates, the loops and CLI,
checkpoints (mismatches refused), and a run killed with SIGKILL that resumes."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from PIL import Image

from lamp_agents.cli import main
from lamp_agents.experiment.plots import moving_average
from lamp_agents.mwm.actor_critic import TruncNormal, lambda_returns
from lamp_agents.mwm.agent import MWMAgent
from lamp_agents.mwm.checkpoint import load_into, read_checkpoint, save_checkpoint
from lamp_agents.mwm.config import get_config
from lamp_agents.mwm.envs import lamp_spaces, make_eval_envs
from lamp_agents.mwm.replay import Replay
from lamp_agents.mwm.train import evaluate
from lamp_envs import instructions
from lamp_rewards import load_reward_model
from tests.deadlines import deadline

TINY = get_config("tiny")
EPISODE = 12  # env steps per episode in the loop tests
TASK = "LampReachTarget-v0"


def _spaces(config=TINY, lang_dim=8):
    return lamp_spaces(config, lang_dim)


def _batch(rng, batch, length, config=TINY, lang_dim=8):
    size = config.image_size
    data = {
        key: rng.integers(0, 255, (batch, length, size, size, 3), dtype=np.uint8)
        for key in config.camera_keys
    }
    data["state"] = rng.normal(size=(batch, length, 10)).astype(np.float32)
    data["lang_embedding"] = np.broadcast_to(
        rng.normal(size=(batch, 1, lang_dim)), (batch, length, lang_dim)
    ).astype(np.float32)
    data["action"] = rng.uniform(-1, 1, (batch, length, 4)).astype(np.float32)
    data["reward"] = rng.normal(size=(batch, length)).astype(np.float32)
    data["vlm_reward"] = rng.normal(size=(batch, length)).astype(np.float32)
    data["is_first"] = np.zeros((batch, length), bool)
    data["is_first"][:, 0] = True
    data["is_terminal"] = np.zeros((batch, length), bool)
    return data


def _agent(config=TINY, seed=0):
    torch.manual_seed(seed)
    return MWMAgent(config, *_spaces(config))


# --- the math ------------------------------------------------------------------------------


def test_lambda_returns_match_a_hand_computation():
    reward = torch.tensor([1.0, 2.0])
    value = torch.tensor([0.5, 1.0, 3.0])
    discount = torch.tensor([0.9, 0.8])
    lam = 0.5
    r1 = 2.0 + 0.8 * 3.0  # bootstrapped from v_2
    r0 = 1.0 + 0.9 * ((1 - lam) * 1.0 + lam * r1)
    np.testing.assert_allclose(lambda_returns(reward, value, discount, lam), [r0, r1], rtol=1e-6)


def test_trunc_normal_samples_stay_in_bounds_and_log_prob_integrates_to_one():
    dist = TruncNormal(torch.tensor([[0.8]]), torch.tensor([[0.5]]))
    samples = torch.stack([dist.rsample() for _ in range(2000)])
    assert samples.min() > -1 and samples.max() < 1
    grid = torch.linspace(-0.999, 0.999, 2001).view(-1, 1, 1)
    density = dist.log_prob(grid).exp().squeeze()
    assert torch.trapezoid(density, dx=grid[1, 0, 0] - grid[0, 0, 0]).item() == pytest.approx(
        1.0, abs=1e-2
    )
    # the entropy is -E[log p]: compare with a Monte Carlo estimate
    mc = -dist.log_prob(samples).mean().item()
    assert dist.entropy().item() == pytest.approx(mc, abs=0.05)


# --- updates -------------------------------------------------------------------------------


def test_world_model_updates_lower_its_loss_on_a_fixed_batch():
    agent = _agent()
    batch = _batch(np.random.default_rng(0), 4, 8)
    data = agent.to_torch(batch)
    tokens = agent.tokens(data["images"], data["mae_state"])

    def wm_loss():
        loss, _, _ = agent.world_model.loss(
            tokens, data["action"], data["vlm_reward"], data["is_first"], data["is_terminal"],
            data["proprio"],
        )
        return loss

    before = wm_loss().item()
    for _ in range(15):
        agent.train_step(batch)
    assert wm_loss().item() < 0.8 * before


def test_mae_updates_lower_its_loss():
    agent = _agent()
    batch = _batch(np.random.default_rng(1), 4, 4)
    first = [agent.train_mae(batch)["mae_loss"] for _ in range(3)]
    last = [agent.train_mae(batch)["mae_loss"] for _ in range(30)][-3:]
    assert np.mean(last) < np.mean(first)



def _same_parameters(a: torch.nn.Module, b: torch.nn.Module, atol: float) -> bool:
    return all(
        torch.allclose(x, y, atol=atol)
        for x, y in zip(a.parameters(), b.parameters(), strict=True)
    )


def test_chunked_updates_are_the_one_piece_updates():
    """frame_chunk / imag_chunk only change how the work is cut up, not the update."""
    chunked_config = get_config("tiny", frame_chunk=5, imag_chunk=3)
    whole, chunked = _agent(seed=3), _agent(chunked_config, seed=3)
    batch = _batch(np.random.default_rng(4), 4, 8)
    metrics = []
    for agent in (whole, chunked):
        torch.manual_seed(5)
        metrics.append(agent.train_step(batch))
    assert metrics[1] == pytest.approx(metrics[0], rel=1e-4, abs=1e-6)
    for part in ("world_model", "actor_critic", "explorer"):
        assert _same_parameters(whole.parts()[part], chunked.parts()[part], atol=1e-6), part
    assert not _same_parameters(whole.mae, _agent(seed=4).mae, atol=1e-6)  # the check can fail
    # MAE steps accumulate micro-batches: with the same masks, the same step
    visible = whole.mae._sample_visible(1, whole.device)
    for agent in (whole, chunked):
        agent.mae._sample_visible = lambda batch, device: visible.expand(batch, -1)
        metrics.append(agent.train_mae(batch))
    assert metrics[3] == pytest.approx(metrics[2], rel=1e-4)
    assert _same_parameters(whole.mae, chunked.mae, atol=1e-5)  # Adam: g / (|g| + eps)


def test_chunked_imagination_needs_the_fixed_intrinsic_scale():
    with pytest.raises(ValueError, match="p2e_norm_momentum"):
        get_config("tiny", imag_chunk=3, p2e_norm_momentum=0.99)
    get_config("tiny", imag_chunk=0, p2e_norm_momentum=0.99)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("rssm_deter", -1, "rssm_deter must be a positive integer"),
        ("batch", 0, "batch must be a positive integer"),
        ("prefill", -1, "prefill must be an integer >= 0"),
        ("actor_layers", (), "actor_layers must be positive layer widths"),
        ("discount", 1.5, r"discount must be in \[0.0, 1.0\]"),
        ("mask_ratio", 1.0, r"mask_ratio must be in \(0, 1\)"),
        ("mae_reward_scale", -1.0, "mae_reward_scale must be >= 0"),
        ("mae_heads", 3, "mae_embed_dim .* is not a multiple of mae_heads 3"),
    ],
)
def test_the_config_refuses_values_that_would_fail_inside_a_network(field, value, message):
    with pytest.raises(ValueError, match=message):
        get_config("small", **{field: value})
    get_config("small", prefill=0, frame_chunk=0)  # 0 means none for these

def test_rnd_exploration_mixes_its_bonus_into_the_training_reward():
    # RND's Nature-CNN needs 36 px or more
    config = get_config("tiny", exploration="rnd", alpha=0.9, image_size=64, mae_patch_size=16)
    agent = _agent(config)
    batch = _batch(np.random.default_rng(2), 2, 8, config)
    data = agent.to_torch(batch)
    reward = agent.training_reward(data)
    assert reward.shape == (2, 8)
    assert not torch.allclose(reward, data["vlm_reward"])
    agent.train_step(batch)
    # the actor step freezes the explorer and gives each parameter its own flag back
    assert not any(p.requires_grad for p in agent.explorer.networks.target.parameters())
    assert all(p.requires_grad for p in agent.explorer.networks.predictor.parameters())


def test_act_returns_a_bounded_action_and_carries_its_state():
    agent = _agent()
    obs_space, _ = _spaces()
    obs = obs_space.sample()
    action, state = agent.act(obs, None)
    assert action.shape == (4,) and np.all(np.abs(action) <= 1)
    actions = []
    for _ in range(2):  # the latent is sampled even when acting greedily: seed it
        torch.manual_seed(5)
        actions.append(agent.act(obs, state, explore=False)[0])
    np.testing.assert_array_equal(*actions)
    assert state[0]["deter"].shape == (1, TINY.rssm_deter)


def test_batched_acting_restarts_only_the_envs_whose_episode_starts():
    agent = _agent()
    obs_space, _ = _spaces()
    one = {k: v for k, v in obs_space.sample().items()}
    batch = {k: np.stack([v, v]) for k, v in one.items()}
    actions, state = agent.act_batch(batch, None, np.array([True, True]), explore=False)
    assert actions.shape == (2, 4) and np.all(np.abs(actions) <= 1)
    start = state[0]["deter"][0].clone()  # the deterministic state after a restart
    torch.testing.assert_close(state[0]["deter"][1], start)
    _, state = agent.act_batch(batch, state, np.array([False, False]))
    _, state = agent.act_batch(batch, state, np.array([True, False]))
    torch.testing.assert_close(state[0]["deter"][0], start)  # restarted
    assert not torch.allclose(state[0]["deter"][1], start)  # carried on


class _SeedLog(gym.Wrapper):
    """Records the seed of every reset."""

    def __init__(self, env, log: list):
        super().__init__(env)
        self.log = log

    def reset(self, *, seed=None, options=None):
        self.log.append(seed)
        return self.env.reset(seed=seed, options=options)


def test_evaluation_runs_its_layouts_side_by_side_in_waves(tmp_path):
    model = load_reward_model()
    config = get_config("tiny", eval_episodes=3, eval_envs=2, max_episode_steps=EPISODE)
    envs = make_eval_envs(TASK, model, config, instruction=instructions(TASK)[0])
    assert len(envs) == config.eval_sub_envs == 2
    seeds = [[], []]
    logged = [_SeedLog(env, log) for env, log in zip(envs, seeds, strict=True)]
    agent = MWMAgent(config, envs[0].observation_space, envs[0].action_space)
    metrics = evaluate(agent, logged, config.eval_episodes, seed=7, video=tmp_path / "first.gif")
    assert seeds == [[7, 9], [8]]  # episode i on layout seed + i, in waves of two
    assert 0.0 <= metrics["success_rate"] <= 1.0 and np.isfinite(metrics["return"])
    with Image.open(tmp_path / "first.gif") as gif:
        assert gif.n_frames == EPISODE + 1  # the first episode's reset and each of its steps
    for env in envs:
        env.close()


def test_instruction_can_also_enter_actor_and_critic_directly():
    agent = _agent(get_config("tiny", lang_to_actor_critic=True))
    assert agent.actor_critic.actor.net[0].in_features == TINY.feat_dim + 8
    agent.train_step(_batch(np.random.default_rng(6), 2, 8))
    action, _ = agent.act(_spaces()[0].sample(), None, explore=False)
    assert action.shape == (4,)


def test_training_from_scratch_trains_the_critic_body():
    agent = _agent()
    body = [p.clone() for p in agent.actor_critic.critic[0].parameters()]
    agent.start_task_training()
    assert agent.explorer is None and agent.reward_key == "reward"
    for _ in range(3):
        agent.train_step(_batch(np.random.default_rng(3), 2, 8))
    assert any(not torch.equal(b, a) for b, a in
               zip(body, agent.actor_critic.critic[0].parameters(), strict=True))


def test_training_from_scratch_through_the_cli(tmp_path, capsys):
    logdir = tmp_path / "scratch"
    args = _cli("train", "--env", "LampReachTarget-v0", "--steps", "36", "--logdir", str(logdir))
    assert main(args) == 0
    state = read_checkpoint(logdir / "checkpoint.pt")
    assert state["kind"] == "scratch" and state["env_steps"] == 36
    assert state["instruction"] == "reach the red target" and "explorer" not in state["parts"]
    with pytest.raises(SystemExit):
        main(_cli("train", "--env", "LampPretrain-v0", "--logdir", str(tmp_path / "bad")))
    assert "is not a lamp downstream task" in capsys.readouterr().err


def test_finetuning_linear_probes_the_critic():
    agent = _agent()
    body = [p.clone() for p in agent.actor_critic.critic[0].parameters()]
    head = [p.clone() for p in agent.actor_critic.critic[-1].parameters()]
    actor = [p.clone() for p in agent.actor_critic.actor.parameters()]
    agent.start_finetuning()
    assert agent.explorer is None and agent.reward_key == "reward"
    for _ in range(3):
        agent.train_step(_batch(np.random.default_rng(3), 2, 8))
    for before, after in zip(body, agent.actor_critic.critic[0].parameters(), strict=True):
        torch.testing.assert_close(before, after)
    assert any(not torch.equal(b, a) for b, a in
               zip(head, agent.actor_critic.critic[-1].parameters(), strict=True))
    assert any(not torch.equal(b, a) for b, a in
               zip(actor, agent.actor_critic.actor.parameters(), strict=True))


# --- checkpoints -----------------------------------------------------------------------------


def test_checkpoint_round_trip_restores_every_part(tmp_path):
    agent = _agent(seed=0)
    agent.train_step(_batch(np.random.default_rng(4), 2, 8))
    path = save_checkpoint(tmp_path / "ckpt.pt", agent, env_steps=7)
    other = _agent(seed=1)
    state = read_checkpoint(path)
    load_into(other, state)
    assert state["env_steps"] == 7 and other.train_steps == agent.train_steps
    for name, part in agent.parts().items():
        for key, value in part.state_dict().items():
            if isinstance(value, torch.Tensor):
                torch.testing.assert_close(value, other.parts()[name].state_dict()[key])


def test_checkpoint_with_mismatched_shapes_is_refused(tmp_path):
    path = save_checkpoint(tmp_path / "ckpt.pt", _agent())
    wider = get_config("tiny", rssm_deter=48)
    with pytest.raises(ValueError, match=r"(?s)does not fit.*rssm.gru.linear.weight: checkpoint"):
        load_into(_agent(wider), read_checkpoint(path))


def test_bad_checkpoint_files_give_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no MWM checkpoint"):
        read_checkpoint(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable MWM checkpoint"):
        read_checkpoint(tmp_path / "junk.pt")
    torch.save({"weights": 1}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not an MWM checkpoint"):
        read_checkpoint(tmp_path / "other.pt")


def test_env_with_other_image_size_is_refused():
    obs, act = _spaces(get_config("tiny", image_size=64, mae_patch_size=8))
    with pytest.raises(ValueError, match="image_size=32"):
        MWMAgent(TINY, obs, act)


# --- the loops, through the CLI ----------------------------------------------------------------


def _cli(*args: str) -> list[str]:
    return [*args, "--agent", "mwm", "--preset", "tiny", "--max-episode-steps", str(EPISODE),
            "--no-progress"]


def test_pretrain_then_finetune_through_the_cli(tmp_path, capsys):
    pre, fin = tmp_path / "pre", tmp_path / "fin"
    assert main(_cli("pretrain", "--steps", "96", "--logdir", str(pre))) == 0
    replay = Replay(pre / "replay")
    assert replay.num_steps == 96 and replay.num_episodes == 8
    episode = replay.sample(1, EPISODE + 1)
    assert {"reward", "vlm_reward", "lang_embedding"} <= set(episode)
    assert (pre / "metrics.csv").read_text().count("train") >= 1
    args = ["finetune", "--agent", "mwm", "--checkpoint", str(pre), "--env",
            "LampReachTarget-v0", "--steps", "36", "--logdir", str(fin), "--tune-instruction", "2",
            "--max-episode-steps", str(EPISODE), "--no-progress"]
    assert main(args) == 0
    state = read_checkpoint(fin / "checkpoint.pt")
    assert state["kind"] == "finetune" and state["env_steps"] == 36
    assert "explorer" not in state["parts"]
    assert "36 env steps" in capsys.readouterr().out
    figure = tmp_path / "curves.png"
    assert main(["plot", str(pre), str(fin), "--out", str(figure)]) == 0
    assert figure.stat().st_size > 10_000


def test_moving_average():
    values = np.array([1.0, 3.0, 5.0, 7.0])
    np.testing.assert_allclose(moving_average(values, 2), [1.0, 2.0, 4.0, 6.0])


def test_any_config_field_is_set_from_the_cli_and_saved(tmp_path, capsys):
    logdir = tmp_path / "run"
    assert main(_cli("pretrain", "--steps", str(EPISODE), "--logdir", str(logdir),
                     "--set", "rssm_deter=24", "alpha=0.5")) == 0  # fmt: skip
    config = read_checkpoint(logdir / "checkpoint.pt")["config"]
    assert config["rssm_deter"] == 24 and config["alpha"] == 0.5
    assert config["rssm_deter"] != TINY.rssm_deter  # not the preset's value
    with pytest.raises(SystemExit):
        main(_cli("pretrain", "--logdir", str(tmp_path / "bad"), "--set", "no_such_field=1"))
    assert "no_such_field" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # the command without --agent: feature-SAC's fields
        main(["pretrain", "--preset", "small", "--set", "rssm_deter=128", "--logdir",
              str(tmp_path / "default_agent")])  # fmt: skip
    error = capsys.readouterr().err
    assert "has no field 'rssm_deter'" in error and "add --agent mwm" in error
    with pytest.raises(SystemExit):  # a field no agent has gets no hint
        main(["pretrain", "--set", "no_such_field=1", "--logdir", str(tmp_path / "none")])
    assert "--agent" not in capsys.readouterr().err.splitlines()[-1]
    with pytest.raises(SystemExit):  # its own field, a bad value: it said "add --agent ppo"
        main(["pretrain", "--preset", "tiny", "--set", "batch_size=3000", "--logdir",
              str(tmp_path / "value")])  # fmt: skip
    error = capsys.readouterr().err.splitlines()[-1]
    assert "exceeds buffer_size" in error and "--agent" not in error


def test_cli_errors_are_clear(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["finetune", "--agent", "mwm", "--checkpoint", str(tmp_path / "none.pt"), "--env",
              "LampReachTarget-v0", "--logdir", str(tmp_path / "f")])
    assert "none.pt holds no lamp run (no config.json)" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # -1 used to run forever, growing memory
        main(["pretrain", "--agent", "mwm", "--max-episode-steps", "-1", "--logdir",
              str(tmp_path / "p")])
    assert "--max-episode-steps: must be positive, got -1" in capsys.readouterr().err
    assert not (tmp_path / "p").exists()
    with pytest.raises(SystemExit):
        main(["pretrain", "--agent", "mwm", "--preset", "huge", "--logdir", str(tmp_path / "p")])
    checkpoint = save_checkpoint(tmp_path / "tiny.pt", _agent())
    with pytest.raises(SystemExit):
        main(["finetune", "--agent", "mwm", "--checkpoint", str(checkpoint), "--preset", "small",
              "--env", "LampReachTarget-v0", "--logdir", str(tmp_path / "f")])
    assert "finetuning takes the pretraining's config: use --set" in capsys.readouterr().err


def test_a_running_pretraining_locks_its_logdir_and_a_killed_one_resumes(tmp_path, capsys):
    """One pretraining process, checked twice: a second pretraining on its logdir is refused
    while it runs, and once SIGKILLed the same command resumes it to the same step count."""
    logdir = tmp_path / "run"
    steps = 12 * EPISODE
    command = [sys.executable, "-m", "lamp_agents.cli",
               *_cli("pretrain", "--steps", str(steps), "--logdir", str(logdir))]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    limit = deadline(120)
    refused = False
    # kill once a checkpoint and some more episodes exist (mid-way through the run)
    while time.monotonic() < limit and proc.poll() is None:
        saved = sorted((logdir / "replay").glob("*.npz")) if (logdir / "replay").exists() else []
        if not refused and (logdir / ".lock").exists() and saved:
            with pytest.raises(SystemExit) as exit_info:
                main(_cli("pretrain", "--steps", "48", "--logdir", str(logdir)))
            assert exit_info.value.code == 2
            assert "another lamp process is using" in capsys.readouterr().err
            refused = True
        if (logdir / "checkpoint.pt").exists() and len(saved) >= 5:
            break
        time.sleep(0.05)
    assert refused and proc.poll() is None, "the run ended before it could be checked and killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    episodes_before = len(list((logdir / "replay").glob("*.npz")))
    assert 0 < episodes_before < 12
    # The same command resumes it (in this process: a second start-up would add seconds).
    assert main(_cli("pretrain", "--steps", str(steps), "--logdir", str(logdir))) == 0
    replay = Replay(logdir / "replay")
    assert replay.num_steps == steps and replay.num_episodes == 12
    names = sorted(p.name for p in Path(logdir / "replay").glob("*.npz"))
    assert [int(n.split("-")[0]) for n in names] == list(range(12))  # none lost, none twice
    assert read_checkpoint(logdir / "checkpoint.pt")["env_steps"] == steps


class Killed(BaseException):
    """What a run killed mid-way dies of (a BaseException: nothing catches it on the way)."""


def test_a_resume_makes_the_updates_of_episodes_that_landed_after_the_checkpoint(
    tmp_path, monkeypatch
):
    from lamp_agents.mwm.train import MetricsLog

    killed, whole = tmp_path / "killed", tmp_path / "whole"
    write = MetricsLog.write

    def dying(self, step, kind, values):  # once episode 6 is on disk: checkpoint at episode 4
        if (kind, step) == ("episode", 6 * EPISODE):
            raise Killed
        write(self, step, kind, values)

    monkeypatch.setattr(MetricsLog, "write", dying)
    with pytest.raises(Killed):
        main(_cli("pretrain", "--steps", str(8 * EPISODE), "--logdir", str(killed)))
    monkeypatch.undo()
    # A kill after episodes 5 and 6 landed, before their checkpoint: the replay is ahead of it.
    assert read_checkpoint(killed / "checkpoint.pt")["env_steps"] == 4 * EPISODE
    assert Replay(killed / "replay").num_steps == 6 * EPISODE
    assert main(_cli("pretrain", "--steps", str(8 * EPISODE), "--logdir", str(killed))) == 0
    assert main(_cli("pretrain", "--steps", str(8 * EPISODE), "--logdir", str(whole))) == 0
    resumed, uninterrupted = (read_checkpoint(d / "checkpoint.pt") for d in (killed, whole))
    assert resumed["env_steps"] == uninterrupted["env_steps"] == 8 * EPISODE
    assert resumed["train_steps"] == uninterrupted["train_steps"] > 0


class _RunsCode:
    """Unpickling this calls ``Path.touch`` on a marker: what a hostile checkpoint would do."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def test_a_checkpoint_without_its_config_is_named_incomplete(tmp_path):
    path = tmp_path / "checkpoint.pt"
    torch.save({"format": "lamp-mwm/1", "parts": {}}, path)  # was a raw KeyError: 'config'
    with pytest.raises(ValueError, match="incomplete MWM checkpoint: no config"):
        read_checkpoint(path)


def test_a_checkpoint_never_runs_code_when_read(tmp_path):
    marker = tmp_path / "code-ran"
    hostile = tmp_path / "checkpoint.pt"
    torch.save({"format": "lamp-mwm/1", "config": _RunsCode(marker)}, hostile)
    with pytest.raises(ValueError, match="not a readable MWM checkpoint"):
        read_checkpoint(hostile)
    assert not marker.exists()


def test_resuming_with_other_settings_is_refused(tmp_path, capsys):
    logdir = tmp_path / "run"
    assert main(_cli("pretrain", "--steps", str(2 * EPISODE), "--logdir", str(logdir))) == 0
    before = sorted(p.name for p in (logdir / "replay").iterdir())
    for flags, named in [
        (["--prompt-style", "6"], "prompt_style: saved 2, given 6"),
        (["--seed", "1"], "seed: saved 0, given 1"),
        (["--set", "alpha=0.5"], "alpha: saved 0.9, given 0.5"),
        (["--env", "LampReachTarget-v0"], "env_id: saved 'LampPretrain-v0'"),
    ]:
        with pytest.raises(SystemExit):
            main(_cli("pretrain", "--steps", str(4 * EPISODE), "--logdir", str(logdir), *flags))
        assert named in capsys.readouterr().err
    assert sorted(p.name for p in (logdir / "replay").iterdir()) == before
