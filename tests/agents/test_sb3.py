"""SB3 agents on the lamp envs: language and RND wrappers, the pretraining mix, finetuning.

Kept tiny (36 px images, at most a few hundred steps, one torch thread): under 30 s in all.
"""

import warnings

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.env_util import make_vec_env

import lamp_envs  # noqa: F401
from lamp_agents.sb3 import (
    LanguageRewardVecWrapper,
    RNDRewardWrapper,
    check_spaces,
    finetune,
    load_for_finetuning,
    make_instructed_venv,
    make_pretrain_venv,
    ppo,
)
from lamp_agents.sb3.evaluation import evaluate
from lamp_rewards import LANG_KEY, load_reward_model

SIZE = 36  # the smallest size both SB3's NatureCNN and RND's convnets take
TINY_PPO = {"n_steps": 16, "batch_size": 16, "n_epochs": 1}

warnings.filterwarnings("ignore", category=UserWarning)


@pytest.fixture(scope="module")
def model():
    return load_reward_model(bf16=False)  # bf16 autocast is slower on CPUs without AMX


def reach_venv(n_envs=2, max_episode_steps=None, seed=0):
    kwargs = {"image_size": SIZE}
    if max_episode_steps is not None:
        kwargs["max_episode_steps"] = max_episode_steps
    return make_vec_env("LampReachTarget-v0", n_envs=n_envs, seed=seed, env_kwargs=kwargs)


@pytest.fixture(scope="module")
def pretrained(model, tmp_path_factory):
    """A PPO briefly pretrained on the LAMP mix, saved; (path, venv, model)."""
    venv = make_pretrain_venv(n_envs=1, image_size=SIZE, model=model, seed=0)
    agent = PPO("MultiInputPolicy", venv, seed=0, **TINY_PPO)
    agent.learn(64)
    path = tmp_path_factory.mktemp("pretrained") / "ppo_lamp.zip"
    agent.save(path)
    return path, agent


# A finetune_critic that is not one of the three, refused by name.
UNKNOWN_LINEAR = "unknown finetune_critic 'linear'; valid: probe, bodies, fresh"


# --- the language wrapper -----------------------------------------------------------------


def test_language_wrapper_with_ppo_and_auto_reset(model):
    venv = LanguageRewardVecWrapper(
        reach_venv(max_episode_steps=10), model=model, prompts=["reach the red target"], seed=0
    )
    assert venv.observation_space[LANG_KEY].shape == (model.text_dim,)
    obs = venv.reset()
    assert obs[LANG_KEY].shape == (2, model.text_dim) and obs[LANG_KEY].dtype == np.float32
    assert venv.reset_infos[0]["instruction"] == "reach the red target"
    for _ in range(10):
        obs, rewards, dones, infos = venv.step(np.zeros((2, 4), np.float32))
        assert np.allclose(rewards, [info["vlm_reward"] for info in infos])
    assert dones.all()  # the 10-step limit: the terminal obs carries the old episode's embedding
    assert set(infos[0]["terminal_observation"]) == set(obs)
    agent = PPO("MultiInputPolicy", venv, seed=0, **TINY_PPO)
    agent.learn(128)
    assert agent.num_timesteps >= 128


def test_language_reward_matches_whole_episode_scoring(model):
    """The batched per-step rewards equal the model's own score of the stored episode."""
    venv = LanguageRewardVecWrapper(
        reach_venv(n_envs=2), model=model, prompts=["reach it", "touch it"], seed=1
    )
    obs = venv.reset()
    frames = [[obs["image_front"][i]] for i in range(2)]
    got = [[], []]
    for _ in range(4):
        obs, rewards, _, infos = venv.step(np.full((2, 4), 0.5, np.float32))
        for i in range(2):
            frames[i].append(obs["image_front"][i])
            got[i].append(rewards[i])
    for i in range(2):
        want = model.score_episode(np.stack(frames[i]), infos[i]["instruction"])[1:]
        assert np.allclose(got[i], want, atol=1e-4)


def test_pretrain_instructions_follow_each_episodes_objects(model):
    """Objects come from the base VecEnv's reset_infos, also after SB3's auto-resets."""
    venv = make_pretrain_venv(
        n_envs=2, image_size=SIZE, model=model, prompt_style=1, env_kwargs={"max_episode_steps": 2}
    )
    language = venv.venv  # RND on top of the language wrapper

    def check() -> None:
        for i, instruction in enumerate(language.instructions):
            assert language.reset_infos[i]["instruction"] == instruction
            objects = language.reset_infos[i]["objects"]
            assert any(name in instruction.lower() for name in objects)

    venv.reset()
    check()
    first = language.instructions
    for _ in range(2):
        _, _, dones, infos = venv.step(np.zeros((2, 4), np.float32))
    assert dones.all() and [info["instruction"] for info in infos] == first
    check()


# --- RND and the pretraining mix ----------------------------------------------------------


def test_rnd_bonus_shrinks_on_repeated_observations():
    venv = RNDRewardWrapper(reach_venv(n_envs=2), learning_rate=1e-3, seed=0)
    batch = venv.reset()
    before = venv.bonus(batch)
    for _ in range(30):
        venv.update(batch)
    after = venv.bonus(batch)
    assert before.shape == (2,) and np.all(after < 0.5 * before)


def test_rnd_refuses_small_images():
    venv = make_vec_env("LampReachTarget-v0", n_envs=1, env_kwargs={"image_size": 32})
    with pytest.raises(ValueError, match="at least 36x36"):
        RNDRewardWrapper(venv)


@pytest.mark.parametrize(
    ("setting", "message"),
    [  # each was accepted (a never-training or empty RND, a NaN reward) or a torch traceback
        ({"update_every": -1}, "update_every must be an integer >= 0, got -1"),
        ({"embedding_dim": 0}, "embedding_dim must be a positive integer, got 0"),
        ({"hidden_dim": -1}, "hidden_dim must be a positive integer, got -1"),
        ({"scale": float("nan")}, "scale must be finite, got nan"),
    ],
)
def test_rnd_refuses_sizes_and_scales_that_cannot_make_sense(setting, message):
    with pytest.raises(ValueError, match=f"^{message}$"):
        RNDRewardWrapper(reach_venv(n_envs=1), **setting)


def test_venvs_of_no_envs_are_refused(model):
    # SB3's make_vec_env failed with "IndexError: list index out of range"
    with pytest.raises(ValueError, match="^n_envs must be a positive integer, got 0$"):
        make_instructed_venv("LampReachTarget-v0", model, n_envs=0)
    with pytest.raises(ValueError, match="^n_envs must be a positive integer, got -2$"):
        make_pretrain_venv(n_envs=-2, model=model)


def test_mix_reward_is_alpha_rnd_plus_one_minus_alpha_lamp(model):
    venv = make_pretrain_venv(
        n_envs=2, alpha=0.9, image_size=SIZE, model=model, rnd_kwargs={"normalize_bonus": False}
    )
    venv.reset()
    for _ in range(3):
        _, rewards, _, infos = venv.step(np.zeros((2, 4), np.float32))
        want = [0.9 * info["rnd_bonus"] + 0.1 * info["vlm_reward"] for info in infos]
        assert np.allclose(rewards, want, rtol=1e-5, atol=1e-6)


def test_ppo_pretrains_on_the_mix(pretrained):
    _, agent = pretrained
    assert agent.num_timesteps >= 64
    assert LANG_KEY in agent.observation_space.spaces


def test_sac_on_a_wrapped_env(model):
    venv = LanguageRewardVecWrapper(
        reach_venv(n_envs=1, max_episode_steps=20), model=model, prompts=["reach the red target"]
    )
    venv = RNDRewardWrapper(venv, reward_mode="add", scale=0.5)
    agent = SAC(
        "MultiInputPolicy", venv, buffer_size=300, learning_starts=40, batch_size=16, seed=0
    )
    agent.learn(60)
    assert agent.replay_buffer.size() == 60
    # Episodes that ended (every 20 steps) stored a next observation with its own embedding.
    assert np.all(agent.replay_buffer.next_observations[LANG_KEY][:60] != 0)


# --- finetuning ---------------------------------------------------------------------------


def test_finetune_starts_from_the_pretrained_policy(pretrained, model):
    path, agent = pretrained
    venv = make_instructed_venv("LampReachTarget-v0", model, env_kwargs={"image_size": SIZE})
    obs = venv.reset()
    (instruction,) = venv.get_attr("instruction")
    assert instruction == lamp_envs.TASKS["reach_target"].instructions[0]
    np.testing.assert_array_equal(obs[LANG_KEY][0], model.encode_text([instruction])[0].numpy())
    loaded = load_for_finetuning(path, venv)
    want, _ = agent.predict(obs, deterministic=True)
    got, _ = loaded.predict(obs, deterministic=True)
    assert np.allclose(got, want)


def test_linear_probe_critic_keeps_the_critic_body(pretrained, model):
    path, agent = pretrained
    body = {k: v.clone() for k, v in agent.policy.mlp_extractor.value_net.state_dict().items()}
    head = {k: v.clone() for k, v in agent.policy.value_net.state_dict().items()}
    tuned = finetune(
        path,
        "LampReachTarget-v0",
        total_timesteps=16,
        finetune_critic="probe",
        model=model,
        **TINY_PPO,
    )
    assert tuned.num_timesteps >= 16
    for key, value in tuned.policy.mlp_extractor.value_net.state_dict().items():
        assert torch.equal(value, body[key])
    assert any(
        not torch.equal(value, head[key])
        for key, value in tuned.policy.value_net.state_dict().items()
    )


def weights(module):
    return torch.cat([p.detach().flatten().clone() for p in module.parameters()])


@pytest.mark.parametrize("protocol", [None, "probe", "bodies", "fresh"])
def test_each_finetuning_protocol_resets_freezes_and_keeps_what_it_says(
    pretrained, model, protocol
):
    """feature-SAC's finetune_critic protocols on PPO's value function: the head fresh every
    way, the body frozen, trained or fresh; the actor and the shared CNN kept as pretrained."""
    path, agent = pretrained
    venv = make_instructed_venv("LampReachTarget-v0", model, env_kwargs={"image_size": SIZE})
    loaded = load_for_finetuning(path, venv, protocol, **TINY_PPO)
    old, new = agent.policy, loaded.policy

    def kept(part):
        return torch.equal(weights(new.get_submodule(part)), weights(old.get_submodule(part)))

    assert all(map(kept, ("features_extractor", "action_net", "mlp_extractor.policy_net")))
    body = "mlp_extractor.value_net"
    head_kept, body_kept = kept("value_net"), kept(body)
    expected = {None: (True, True), "probe": (False, True), "bodies": (False, True),
                "fresh": (False, False)}  # fmt: skip
    assert (head_kept, body_kept) == expected[protocol]
    frozen = not any(p.requires_grad for p in new.get_submodule(body).parameters())
    assert frozen == (protocol == "probe")
    moments = new.optimizer.state
    assert all(p in moments for p in new.action_net.parameters())
    assert all((p in moments) == (protocol is None) for p in new.value_net.parameters())


def test_the_older_probe_critic_keyword_still_probes(pretrained, model):
    path, _ = pretrained
    venv = make_instructed_venv("LampReachTarget-v0", model, env_kwargs={"image_size": SIZE})
    with pytest.warns(DeprecationWarning, match="probe_critic is now finetune_critic"):
        loaded = load_for_finetuning(path, venv, probe_critic=True, **TINY_PPO)
    assert not any(p.requires_grad for p in loaded.policy.mlp_extractor.value_net.parameters())
    with pytest.raises(ValueError, match=UNKNOWN_LINEAR):
        load_for_finetuning(path, venv, "linear", **TINY_PPO)
    assert ppo.get_config().finetune_critic == "probe"  # the ppo agent's: the paper's probe
    with pytest.raises(ValueError, match=UNKNOWN_LINEAR):
        ppo.get_config(finetune_critic="linear")


def test_mismatched_checkpoint_is_refused(pretrained):
    path, _ = pretrained
    with pytest.raises(ValueError, match="make_instructed_venv") as error:
        check_spaces(path, reach_venv(n_envs=1))
    assert "'lang_embedding': checkpoint (384,)" in str(error.value)
    with pytest.raises(ValueError, match="image_front"):
        finetune(path, "LampReachTarget-v0", total_timesteps=0, env_kwargs={"image_size": 48})


# --- evaluation ---------------------------------------------------------------------------


class StatePolicy:
    """A deterministic policy of the observation (SB3's ``predict``): each layout gives its own
    return, so evaluations over different layouts would disagree."""

    def predict(self, obs, deterministic=True):
        state = np.asarray(obs["state"], np.float32)
        return np.tanh(state[:, :4] * 3.0 - 0.5), None


@pytest.mark.parametrize("n_envs", [2, 3])
def test_evaluation_in_waves_of_envs_scores_the_same_layouts_as_one_env(n_envs):
    episodes = 5  # not a multiple of either: the last wave leaves sub-envs idle
    one = evaluate(StatePolicy(), reach_venv(1, max_episode_steps=6), episodes, seed_base=77)
    many = evaluate(StatePolicy(), reach_venv(n_envs, max_episode_steps=6), episodes, seed_base=77)
    assert many == pytest.approx(one, rel=1e-5)
    other = evaluate(StatePolicy(), reach_venv(n_envs, max_episode_steps=6), episodes, seed_base=78)
    assert other["return"] != pytest.approx(one["return"], rel=1e-5)  # the layouts matter


def test_evaluation_scores_eval_return_only_where_the_env_reports_one():
    task = evaluate(StatePolicy(), reach_venv(1, max_episode_steps=6), 2)
    assert sorted(task) == ["return", "success_rate"]  # a task has no eval_reward: not a 0
    pretraining = make_vec_env("LampPretrain-v0", n_envs=1, seed=0,
                               env_kwargs={"image_size": SIZE, "max_episode_steps": 6})  # fmt: skip
    assert "eval_return" in evaluate(StatePolicy(), pretraining, 2)


def test_evaluation_refuses_no_episodes():
    with pytest.raises(ValueError, match="episodes must be positive"):
        evaluate(StatePolicy(), reach_venv(1, max_episode_steps=6), 0)
