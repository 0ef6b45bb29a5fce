"""The feature-SAC agent: frozen features in the replay, SAC's update, the paper's finetuning
protocol (critic linear probe) and from-scratch training. Tiny networks, a few hundred steps."""

import json
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env

import lamp_envs  # noqa: F401
from lamp_agents.cli import main
from lamp_agents.feature_sac import train
from lamp_agents.feature_sac.config import get_config
from lamp_agents.feature_sac.features import FEATURES_KEY, FrozenFeatureVecEnv
from lamp_agents.feature_sac.novelty import FeatureDisagreementVecEnv
from lamp_envs import PRETRAIN_ENV_ID
from tests.deadlines import deadline

warnings.filterwarnings("ignore", category=UserWarning)
TINY = get_config("tiny", max_episode_steps=20)


@pytest.fixture(scope="module")
def models():
    return train.Models(TINY)


@pytest.fixture(scope="module")
def encoder(models):
    return models.encoder


def critic_bodies(agent):
    """Each Q-network's hidden layers, and the critic's input layer (language projection)."""
    critic = agent.policy.critic
    bodies = [*(q[:-1] for q in critic.q_networks), critic.features_extractor]
    return [torch.cat([p.detach().flatten().clone() for p in b.parameters()]) for b in bodies]


def critic_heads(agent):
    return [q[-1].weight.detach().clone() for q in agent.policy.critic.q_networks]


def test_stored_features_equal_a_fresh_encoding_of_the_same_frames(encoder):
    def make():  # SAC reseeds its env with its own seed (sub-env i: seed + i)
        kwargs = {"max_episode_steps": 4}
        return make_vec_env("LampReachTarget-v0", n_envs=2, seed=3, env_kwargs=kwargs)

    venv = FrozenFeatureVecEnv(make(), encoder)
    assert FEATURES_KEY in venv.observation_space.spaces
    assert "image_front" not in venv.observation_space.spaces
    agent = train.new_agent(get_config("tiny", learning_starts=100), venv, seed=3)
    agent.learn(10)  # 5 steps of 2 envs, random actions: one auto-reset in each env
    buffer, raw = agent.replay_buffer, make()
    raw.reset()
    for t in range(5):
        action = buffer.actions[t]
        raw_next, _, dones, infos = raw.step(action)
        for i in range(2):
            real = (
                infos[i]["terminal_observation"]
                if dones[i]
                else {k: v[i] for k, v in raw_next.items()}
            )
            fresh = encoder.encode_frames(np.stack([real["image_front"], real["image_wrist"]]))
            stored = buffer.next_observations[FEATURES_KEY][t, i]
            np.testing.assert_allclose(stored, fresh.flatten().numpy(), rtol=1e-6, atol=1e-6)
            np.testing.assert_array_equal(buffer.next_observations["state"][t, i], real["state"])
        assert buffer.dones[t].tolist() == dones.tolist()
    assert buffer.dones[:5].sum() == 2  # the terminal observations were among those checked


def test_an_update_lowers_the_critic_loss_on_a_fixed_batch(models):
    venv = train.make_task_venv("LampReachTarget-v0", TINY, models, seed=0)
    agent = train.new_agent(TINY, venv, seed=0)
    agent.learn(200)  # fill the buffer (updates start at 50)
    batch = agent.replay_buffer.sample(64)
    torch.manual_seed(0)

    def critic_loss():
        with torch.no_grad():
            next_actions, next_log_prob = agent.actor.action_log_prob(batch.next_observations)
            next_q = torch.cat(agent.critic_target(batch.next_observations, next_actions), 1)
            next_q = next_q.min(1, keepdim=True).values
            ent = torch.exp(agent.log_ent_coef.detach())
            target = batch.rewards + (1 - batch.dones) * agent.gamma * (
                next_q - ent * next_log_prob.reshape(-1, 1)
            )
            qs = agent.critic(batch.observations, batch.actions)
            return sum(torch.nn.functional.mse_loss(q, target) for q in qs).item()

    before = critic_loss()
    fixed = type("Fixed", (), {"sample": lambda self, n, env=None: batch})()
    agent.replay_buffer, buffer = fixed, agent.replay_buffer
    agent.train(gradient_steps=20, batch_size=64)
    agent.replay_buffer = buffer
    assert critic_loss() < before


def test_scratch_trains_the_critic_body_and_finetuning_linear_probes_it(tmp_path, models):
    steps = TINY.learning_starts + 20  # 20 updates per run
    scratch = train.new_agent(TINY, train.make_task_venv("LampPushButton-v0", TINY, models, 0), 0)
    before = critic_bodies(scratch)
    scratch.learn(steps)
    assert all(not torch.equal(a, b) for a, b in zip(before, critic_bodies(scratch), strict=True))

    pretrained = train.pretrain(
        PRETRAIN_ENV_ID, tmp_path / "pre", 80, TINY, eval_every=10_000, progress=False
    ).agent
    bodies, heads = critic_bodies(pretrained), critic_heads(pretrained)
    probe = SAC.load(tmp_path / "pre" / "model.zip")
    train.start_finetuning(probe)  # fresh linear heads on the frozen bodies, temperature 1.0
    assert all(not torch.equal(a, b) for a, b in zip(heads, critic_heads(probe), strict=True))
    assert probe.log_ent_coef.item() == 0.0
    for q, target in zip(probe.critic.q_networks, probe.critic_target.q_networks, strict=True):
        torch.testing.assert_close(q[-1].weight, target[-1].weight)
    tuned = train.finetune(
        "LampPushButton-v0", tmp_path / "ft", steps, tmp_path / "pre", eval_every=10_000,
        progress=False, finetune_critic="probe",
    ).agent  # fmt: skip
    for a, b in zip(bodies, critic_bodies(tuned), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert all(not torch.equal(a, b) for a, b in zip(heads, critic_heads(tuned), strict=True))
    actor = [p.requires_grad for p in tuned.actor.parameters()]
    assert all(actor) and actor
    saved = json.loads((tmp_path / "ft" / "config.json").read_text())
    assert saved["kind"] == "finetune" and saved["instruction"] == "push the red button"
    rows = (tmp_path / "ft" / "curve.csv").read_text().splitlines()
    assert rows[0].startswith("step,success_rate") and rows[-1].startswith(f"{steps},")
    whole = train.finetune(
        "LampPushButton-v0", tmp_path / "whole", steps, tmp_path / "pre", eval_every=10_000,
        progress=False, finetune_critic="bodies",
    ).agent  # fmt: skip
    assert all(not torch.equal(a, b) for a, b in zip(bodies, critic_bodies(whole), strict=True))


def test_disagreement_novelty_falls_where_the_ensemble_has_learned(encoder):
    venv = FrozenFeatureVecEnv(
        make_vec_env("LampReachTarget-v0", n_envs=1, seed=0, env_kwargs={"max_episode_steps": 30}),
        encoder,
    )
    novelty = FeatureDisagreementVecEnv(venv, members=3, hidden=(64,), update_every=0, seed=0)
    obs = novelty.reset()
    action = np.zeros((1, 4), np.float32)  # stand still: one transition seen again and again
    inputs = novelty._input(obs, action)
    novelty.step(action)
    before = novelty.novelty(inputs)[0]
    for _ in range(100):
        novelty.update()
    assert novelty.novelty(inputs)[0] < 0.5 * before
    _, rewards, _, infos = novelty.step(action)
    assert infos[0]["novelty"] > 0 and np.isfinite(rewards).all()


def test_bad_settings_are_refused_clearly(tmp_path):
    with pytest.raises(ValueError, match="unknown feature-SAC preset"):
        get_config("huge")
    with pytest.raises(ValueError, match="no_such_field"):
        get_config("tiny", no_such_field=1)
    with pytest.raises(ValueError, match="not a lamp downstream task"):
        train.train_from_scratch("LampPretrain-v0", tmp_path, 10, TINY)
    with pytest.raises(ValueError, match="unknown novelty 'icm'; valid: "):
        get_config("tiny", novelty="icm")
    for field, value, message in [
        ("batch_size", 0, "batch_size must be a positive integer"),  # SB3 failed at update 1
        ("batch_size", 10**7, "exceeds buffer_size"),
        ("gamma", 1.5, r"gamma must be in \(0, 1\]"),  # was accepted
        ("net_arch", (), "positive layer widths"),
        ("ent_coef", "sometimes", "ent_coef must be positive"),
        ("ent_coef", "auto_-1", "auto_INIT' with INIT > 0"),  # was SB3's AssertionError
        ("ent_coef", "autofoo", "ent_coef must be positive"),  # was taken as 1.0
        ("alpha", -0.1, r"alpha must be in \[0, 1\]"),
        ("eval_envs", 0, "eval_envs must be a positive integer"),
        ("n_steps", True, "n_steps must be a positive integer, got True"),  # was taken as 1
        ("critic_warmup", -1, "critic_warmup must be an integer >= 0"),
    ]:
        with pytest.raises(ValueError, match=message):
            get_config("tiny", **{field: value})


def test_evaluation_envs_are_no_more_than_its_episodes():
    assert get_config("default").eval_sub_envs == 20
    assert get_config("default", eval_episodes=5).eval_sub_envs == 5
    assert get_config("default", eval_episodes=50, eval_envs=10).eval_sub_envs == 10


def test_a_tiny_pretrain_then_finetune_runs_through_the_cli(tmp_path, capsys):
    pre, fin = tmp_path / "pre", tmp_path / "fin"
    common = ["--preset", "tiny", "--max-episode-steps", "20", "--no-progress"]
    assert main(["pretrain", "--steps", "60", "--logdir", str(pre), *common,
                 "--set", "alpha=0.5", "novelty_members=3", "--eval-every", "40"]) == 0  # fmt: skip
    saved = json.loads((pre / "config.json").read_text())
    assert saved["config"]["alpha"] == 0.5 and saved["config"]["novelty_members"] == 3
    assert saved["config"]["max_episode_steps"] == 20 and saved["prompt_style"] == 2
    assert [r.split(",")[0] for r in (pre / "curve.csv").read_text().splitlines()] == [
        "step", "40", "60",
    ]  # fmt: skip
    with pytest.raises(SystemExit) as exit_info:  # was a 24-line state_dict size mismatch
        main(["finetune", "--checkpoint", str(pre), "--env", "LampReachTarget-v0", "--logdir",
              str(fin), "--set", "net_arch=64,64", "--no-progress"])  # fmt: skip
    assert exit_info.value.code == 2 and not fin.exists()
    assert "net_arch is the pretraining's ((32, 32))" in capsys.readouterr().err
    assert main(["finetune", "--checkpoint", str(pre), "--env", "LampReachTarget-v0",
                 "--steps", "40", "--logdir", str(fin), "--tune-instruction", "2",
                 "--no-progress"]) == 0  # fmt: skip
    saved = json.loads((fin / "config.json").read_text())
    assert saved["pretrained"] == str(pre) and saved["config"]["alpha"] == 0.5
    assert saved["instruction"] in lamp_envs.instructions("LampReachTarget-v0")[:2]
    out = capsys.readouterr().out
    assert "last evaluation" in out
    assert f"conditioning on {saved['instruction']!r}, the best zero-shot of" in out
    figure = tmp_path / "curves.png"
    assert main(["plot", str(pre), str(fin), "--out", str(figure)]) == 0
    assert figure.stat().st_size > 10_000
    with pytest.raises(SystemExit):
        main(["plot", str(tmp_path), "--out", str(figure)])
    assert "holds no run's curves" in capsys.readouterr().err


def test_cli_refuses_unknown_fields_and_values(tmp_path, capsys):
    for bad, message in [
        (["--set", "no_such_field=1"], "has no field 'no_such_field'"),
        (["--set", "batch_size=big"], "batch_size must be int"),
        (["--preset", "huge"], "unknown feature-SAC preset"),
        (["--steps", "-5"], "--steps: must be positive, got -5"),
        (["--max-episode-steps", "-1"], "--max-episode-steps: must be positive, got -1"),
        (["--device", "nosuch"], "'nosuch' is not a torch device"),
        (["--device", "cuda:99"], "cuda:99: this machine has"),
        (["--seed", "-1"], "--seed: must be >= 0, got -1"),  # was gymnasium's traceback
        (["--set", "gamma=1.5"], "gamma must be in (0, 1]"),
        # these used to start a run: a traceback in it, or an infinite temperature
        (["--device", "meta"], "meta: lamp runs on cpu, cuda, mps devices only"),
        (["--set", "ent_coef=inf"], "ent_coef must be positive, 'auto' or 'auto_INIT'"),
        (["--set", "learning_rate=nan"], "learning_rate must be a finite number, got 'nan'"),
    ]:
        with pytest.raises(SystemExit) as exit_info:
            main(["train", "--env", "LampReachTarget-v0", "--logdir", str(tmp_path), *bad])
        assert exit_info.value.code == 2
        assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    ("given", "message"),
    [  # the empty one became the task's first instruction, the tuning was skipped: silently
        (["--instruction", " "], "--instruction is empty"),
        (["--instruction", "reach it", "--tune-instruction", "3"],
         "give --instruction or --tune-instruction, not both"),
        (["--tune-instruction", "9"],
         "--tune-instruction 9: LampReachTarget-v0 has 4 instructions"),
    ],
)  # fmt: skip
@pytest.mark.parametrize("agent", ["feature-sac", "mwm"])
def test_finetune_instruction_options_that_would_be_dropped(agent, given, message, tmp_path,
                                                            capsys):  # fmt: skip
    argv = ["finetune", "--agent", agent, "--checkpoint", str(tmp_path / "pre"), "--env",
            "LampReachTarget-v0", "--logdir", str(tmp_path / "ft"), *given]  # fmt: skip
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err and not (tmp_path / "ft").exists()


def test_a_bad_prompt_style_is_refused_before_the_logdir_is_made(tmp_path, capsys):
    # it used to be refused after config.json was written, with a hint to use --agent mwm
    # (which refuses it too)
    with pytest.raises(SystemExit) as exit_info:
        main(["pretrain", "--preset", "tiny", "--prompt-style", "9", "--logdir", f"{tmp_path}/p"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--prompt-style: unknown prompt style 9; valid: 1, 2, 3, 4, 5, 6" in err
    assert "--agent mwm" not in err and not (tmp_path / "p").exists()


def test_a_second_process_on_a_logdir_is_refused(tmp_path, capsys):
    logdir = tmp_path / "run"
    command = [sys.executable, "-m", "lamp_agents.cli", "train", "--env", "LampReachTarget-v0",
               "--steps", "100000", "--logdir", str(logdir), "--no-progress"]  # fmt: skip
    first = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        limit = deadline(60)
        while not (logdir / "config.json").exists():
            assert first.poll() is None and time.monotonic() < limit
            time.sleep(0.1)
        saved = (logdir / "config.json").read_text()
        with pytest.raises(SystemExit) as exit_info:
            main(["train", "--env", "LampPushButton-v0", "--steps", "50", "--logdir", str(logdir)])
        assert exit_info.value.code == 2
        assert "another lamp process is using" in capsys.readouterr().err
        assert (logdir / "config.json").read_text() == saved  # the first run's, untouched
    finally:
        first.kill()
        first.wait()
    (tmp_path / "file").write_text("")
    with pytest.raises(SystemExit):
        main(["train", "--env", "LampReachTarget-v0", "--logdir", str(tmp_path / "file")])
    assert "is a file, not a folder" in capsys.readouterr().err


def open_simulators() -> int:
    import pybullet

    return sum(pybullet.getConnectionInfo(i)["isConnected"] for i in range(256))


def test_a_run_closes_its_evaluation_envs(tmp_path, models):
    before = open_simulators()
    config = get_config("tiny", max_episode_steps=10, eval_envs=2)
    run = train.train_from_scratch("LampReachTarget-v0", tmp_path, 20, config, progress=False)
    agent = run.agent
    assert open_simulators() == before + 1  # the agent's own training env, still usable
    agent.learn(5)
