"""Why an MWM run does or does not learn: five checks of a trained task run (``lamp diagnose``).

On expert episodes of the run's task, on layouts no training or evaluation episode used
(seeds from :data:`HELD_OUT_SEED`), with the run's instruction:

1. **reward head**: its prediction against the env's reward at every posterior state (and, to
   tell a head that cannot fit from one that never saw such states, the same on the run's own
   last episodes from its replay);
2. **value**: the critic along the episode (times the actor's reward scale, so it is in reward
   units) against the real discounted return-to-go (the expert's, so a higher bar than the
   agent's own policy; what matters is whether the critic ranks states alike);
3. **imagination**: from each posterior state, the world model rolled ``imag_horizon`` steps
   open-loop on the expert's real actions; the sum of imagined rewards against the real sum;

and over training, from the run's replay (prefill excluded):

4. **actions**: the share of action components within 0.05 of the bounds ±1 (a collapsed
   policy sits there) and their histogram, per quarter of the run's episodes;
5. **representation**: how much of the reward the run's representations carry, whatever its
   heads learned: a nonlinear probe (:func:`probe_r2`) fitted from each (proprio alone, the
   tokens the world model reads: the frozen MAE's, or with ``encoder=builtin`` the frame
   tower's features, and the world model's latent) to the env reward on the run's last
   ``PROBE_EPISODES`` episodes but the last ``PROBE_HELD_OUT``, scored (R^2) on those, beside
   the reward head's R^2 there. A probe no better on the latent than on proprio says the model
   does not see what the reward depends on.

Correlations near 1 and small errors say the model and the critic see the task; a reward head
that tracks the reward with a value that does not points at the actor-critic, and so on.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

import lamp_envs
from lamp_agents.common.files import write_text
from lamp_agents.common.runs import read_record, recorded_reward_model
from lamp_agents.mwm.agent import MWMAgent
from lamp_agents.mwm.checkpoint import checkpoint_config, load_into, read_checkpoint
from lamp_agents.mwm.config import MWMConfig
from lamp_agents.mwm.envs import lamp_spaces, make_env
from lamp_agents.mwm.replay import EpisodeRecorder, Replay, saved_episodes
from lamp_agents.mwm.world_model import RSSM
from lamp_envs.seeds import HELD_OUT_SEED, held_out_seed
from lamp_rewards import RewardModel

SATURATED = 0.95  # |action| above this counts as at the bound
HISTOGRAM_BINS = 20
PROBE_EPISODES = 60  # the run's last episodes that the probes see
PROBE_HELD_OUT = 10  # of those, the last ones score the probes; the ones before fit them
REPRESENTATIONS = ("proprio", "tokens", "latent")  # older diagnosis.json files: "mae_tokens"
PROBE_PENALTIES = (1e-4, 1e-3, 1e-2, 1e-1, 1.0)  # ridge penalties per sample the probe tries
PROBE_EVERY = 3  # the probes see every 3rd step of an episode (memory at the paper's size)


@dataclass
class Diagnosis:
    """The five checks' figures (see the module docs); ``curves`` holds the series the figure
    draws (the first expert episode, the imagination pairs, the action histograms)."""

    env_id: str
    env_steps: int
    expert_episodes: int
    expert_success: float
    reward_rmse: float
    reward_std: float  # of the real reward: what an RMSE compares with
    reward_correlation: float
    own_reward_rmse: float  # the same three on the run's own last episodes
    own_reward_std: float
    own_reward_correlation: float
    value_correlation: float
    value_to_return: float  # mean critic value (reward units) / mean real return-to-go
    imagined_correlation: float
    imagined_rmse: float
    imagined_std: float  # of the real H-step reward sums
    action_saturation: list[float]  # per quarter of training
    probe_r2: dict[str, float]  # held-out R^2 of the reward from each representation (check 5)
    curves: dict[str, Any]

    def rows(self) -> list[tuple[str, str]]:
        """(check, result) pairs, the lines of :meth:`table`."""
        return [
            ("expert episodes (held-out layouts), success", f"{self.expert_episodes}, "
             f"{self.expert_success:.2f}"),
            ("reward head: RMSE / std of reward, correlation",
             f"{self.reward_rmse:.3f} / {self.reward_std:.3f}, {self.reward_correlation:.2f}"),
            ("reward head on the run's own last episodes: the same",
             f"{self.own_reward_rmse:.3f} / {self.own_reward_std:.3f}, "
             f"{self.own_reward_correlation:.2f}"),
            ("critic vs real return-to-go: correlation, scale ratio",
             f"{self.value_correlation:.2f}, {self.value_to_return:.2f}"),
            ("imagined vs real H-step reward sums: RMSE / std, correlation",
             f"{self.imagined_rmse:.3f} / {self.imagined_std:.3f}, "
             f"{self.imagined_correlation:.2f}"),
            ("actions at +-1, per quarter of training",
             " ".join(f"{s:.2f}" for s in self.action_saturation)),
            ("reward from (held-out R^2): " + ", ".join(self.probe_r2),
             ", ".join(f"{r2:.2f}" for r2 in self.probe_r2.values())),
        ]  # fmt: skip

    def table(self) -> str:
        rows = self.rows()
        width = max(len(name) for name, _ in rows)
        return "\n".join(f"{name:<{width}}  {value}" for name, value in rows)


def _correlation(a: np.ndarray, b: np.ndarray) -> float:
    if a.std() < 1e-8 or b.std() < 1e-8:
        return float("nan")  # a constant series correlates with nothing
    return float(np.corrcoef(a, b)[0, 1])


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


def return_to_go(reward: np.ndarray, discount: float) -> np.ndarray:
    """``G_t = sum_k discount^k r_{t+1+k}`` within the episode: what a state's value predicts
    (``reward[t]`` is the reward of arriving at state t, as in the replay)."""
    out = np.zeros(len(reward), np.float64)
    for t in range(len(reward) - 2, -1, -1):
        out[t] = reward[t + 1] + discount * out[t + 1]
    return out


def expert_episodes(
    env_id: str,
    model: RewardModel,
    config: MWMConfig,
    instruction: str,
    episodes: int,
) -> list[dict[str, np.ndarray]]:
    """``episodes`` scripted-expert episodes in the replay's layout, on held-out layouts (at
    ``config``'s image size and episode length)."""
    env = make_env(env_id, model, config, instruction=instruction)
    expert, recorder, out = lamp_envs.make_expert(env), EpisodeRecorder(), []
    try:
        for index in range(episodes):
            obs, info = env.reset(seed=held_out_seed(index))
            recorder.reset(obs, info)
            episode = None
            while episode is None:
                action = np.asarray(expert(obs), np.float32)
                obs, reward, terminated, truncated, info = env.step(action)
                episode = recorder.step(action, obs, reward, terminated, truncated, info)
            out.append(episode)
    finally:
        env.close()
    return out


@torch.no_grad()
def _episode_checks(agent: MWMAgent, episode: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Posterior states of one episode, then the reward head, the critic and open-loop
    imagination on them."""
    c, wm, ac = agent.config, agent.world_model, agent.actor_critic
    length = len(episode["reward"])
    whole = Replay(None)  # the whole episode as one [1, T + 1] sequence, laid out as in training
    whole.add(episode)
    data = agent.to_torch(whole.sample(1, length))
    tokens = agent.tokens(data["images"], data["mae_state"])
    with agent.autocast():
        post, _ = wm.posterior(tokens, data["action"].float(), data["is_first"].bool())
        feat = RSSM.feat(post)[0]
        lang = agent.instruction_embedding(data)
        inputs = ac.inputs(feat, None if lang is None else lang[0])
        value = ac.critic(inputs).squeeze(-1).float() * ac.reward_norm.mag
        predicted = wm.reward(feat)
        # open loop: from state t, the real actions t+1..t+H through the prior
        horizon = min(c.imag_horizon, length - 1)
        starts = length - horizon
        state = {k: v[0, :starts] for k, v in post.items()}
        actions = data["action"][0].float()
        imagined = torch.zeros(starts, device=agent.device)
        for k in range(1, horizon + 1):
            state = wm.rssm.img_step(state, actions[k : k + starts])
            imagined += wm.reward(RSSM.feat(state))
    reward = episode["reward"].astype(np.float64)
    real = np.array([reward[t + 1 : t + 1 + horizon].sum() for t in range(starts)])
    return {
        "proprio": data["proprio"][0].cpu().numpy(),
        "tokens": tokens[0].flatten(1).cpu().numpy(),
        "latent": feat.float().cpu().numpy(),
        "reward": reward,
        "predicted_reward": predicted.cpu().numpy().astype(np.float64),
        "value": value.cpu().numpy().astype(np.float64),
        "return_to_go": return_to_go(reward, c.discount),
        "imagined_sum": imagined.cpu().numpy().astype(np.float64),
        "real_sum": real,
    }


def recent_episodes(replay_dir: Path, count: int) -> list[dict[str, np.ndarray]]:
    """The run's last ``count`` episodes, as the replay stores them."""
    episodes = []
    for *_, path in saved_episodes(replay_dir)[-count:]:
        with np.load(path, allow_pickle=False) as data:
            episode = {key: data[key] for key in data.files}
        episode.pop("instruction", None)  # the text; its embedding is what the agent sees
        episodes.append(episode)
    return episodes


def _rewards(checks: list[dict[str, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """The real and the predicted rewards of checked episodes, entry 0 (the reset, where no
    reward was received) left out."""
    real = np.concatenate([c["reward"][1:] for c in checks])
    return real, np.concatenate([c["predicted_reward"][1:] for c in checks])


def probe_r2(
    fit_x: np.ndarray, fit_y: np.ndarray, test_x: np.ndarray, test_y: np.ndarray,
    width: int = 1024, seeds: int = 2,
) -> float:  # fmt: skip
    """Held-out R^2 of a nonlinear probe from ``x`` to ``y``: how much of ``y`` the
    representation ``x`` carries. The probe is ridge regression on ``width`` random ReLU
    features of the standardised inputs (closed form, so seconds even for thousands of input
    dims), its penalty chosen on the last fifth of the fit set, the mean over ``seeds`` draws."""
    mean, std = fit_x.mean(0), fit_x.std(0) + 1e-6
    fit, test = (fit_x - mean) / std, (test_x - mean) / std
    split = len(fit) * 4 // 5
    scores = []
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        weight = rng.normal(0, 1 / np.sqrt(fit.shape[1]), (fit.shape[1], width))
        bias = rng.uniform(-1, 1, width)
        fit_h, test_h = (np.c_[np.maximum(x @ weight + bias, 0), np.ones(len(x))]
                         for x in (fit, test))  # fmt: skip
        validation = {
            penalty: _r2(fit_h[split:] @ _ridge(fit_h[:split], fit_y[:split], penalty),
                         fit_y[split:])
            for penalty in PROBE_PENALTIES
        }  # fmt: skip
        penalty = max(validation, key=validation.get)
        scores.append(_r2(test_h @ _ridge(fit_h, fit_y, penalty), test_y))
    return float(np.mean(scores))


def _ridge(inputs: np.ndarray, target: np.ndarray, penalty: float) -> np.ndarray:
    """Least-squares weights with ``penalty`` per sample on their squared norm."""
    gram = inputs.T @ inputs + penalty * len(inputs) * np.eye(inputs.shape[1])
    return np.linalg.solve(gram, inputs.T @ target)


def _r2(predicted: np.ndarray, real: np.ndarray) -> float:
    return float(1 - np.mean((predicted - real) ** 2) / max(real.var(), 1e-12))


def representation_probes(checks: list[dict[str, np.ndarray]]) -> dict[str, float]:
    """Check 5 on the checked episodes of a run, in order: the last ``PROBE_HELD_OUT`` (at
    least one) score, the ones before fit. Entry 0 of each episode (the reset) is left out."""
    held_out = min(PROBE_HELD_OUT, len(checks) // 2)
    if held_out < 1:
        return {}
    frames = lambda c, key: c[key][1::PROBE_EVERY]  # noqa: E731
    part = lambda chosen, key: np.concatenate([frames(c, key) for c in chosen])  # noqa: E731
    fit, test = checks[:-held_out], checks[-held_out:]
    fit_y, test_y = part(fit, "reward"), part(test, "reward")
    out = {"reward head": _r2(part(test, "predicted_reward"), test_y)}
    for key in REPRESENTATIONS:
        out[key] = probe_r2(part(fit, key), fit_y, part(test, key), test_y)
    return out


def action_saturation(replay_dir: Path, prefill: int, parts: int = 4) -> tuple[list, list]:
    """Per ``parts`` consecutive slices of the run's episodes (random prefill steps dropped):
    the share of action components with ``|a| > SATURATED``, and their histogram."""
    actions, seen = [], 0
    for *_, path in saved_episodes(replay_dir):
        with np.load(path) as episode:
            action = episode["action"][1:]  # entry 0 is the reset's placeholder
        keep = action[max(prefill - seen, 0) :]
        seen += len(action)
        if len(keep):
            actions.append(keep)
    if not actions:
        return [], []
    shares, histograms = [], []
    edges = np.linspace(-1, 1, HISTOGRAM_BINS + 1)
    for chunk in np.array_split(np.arange(len(actions)), min(parts, len(actions))):
        values = np.concatenate([actions[i] for i in chunk]).ravel()
        shares.append(float(np.mean(np.abs(values) > SATURATED)))
        histograms.append((np.histogram(values, edges)[0] / len(values)).tolist())
    return shares, histograms


def diagnose(
    logdir: str | Path,
    episodes: int = 5,
    reward_model: RewardModel | None = None,
    device: str = "cpu",
    max_episode_steps: int | None = None,
) -> Diagnosis:
    """The checks of the task run (``lamp train`` or ``lamp finetune``, MWM) in ``logdir``."""
    logdir = Path(logdir)
    state = read_checkpoint(logdir / "checkpoint.pt")
    if state.get("kind") not in ("scratch", "finetune"):
        raise ValueError(f"{logdir} is not an MWM task run (lamp train / finetune --agent mwm)")
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    config = checkpoint_config(state)
    if max_episode_steps is not None:
        config = replace(config, max_episode_steps=max_episode_steps)
    if reward_model is None:  # the one the run embedded its instruction with
        reward_model = recorded_reward_model(read_record(logdir) or {}, device)
    env_id, instruction = state["env_id"], state["instruction"]
    recorded = expert_episodes(env_id, reward_model, config, instruction, episodes)
    lang_dim = recorded[0][config.lang_key].shape[-1]
    proprio_dim = recorded[0][config.state_key].shape[-1]
    action_dim = recorded[0]["action"].shape[-1]
    agent = MWMAgent(config, *lamp_spaces(config, lang_dim, proprio_dim, action_dim),
                     "reward", device)  # fmt: skip
    load_into(agent, state, parts=agent.model_parts(), optimizers=False)
    agent.eval()
    replay = logdir / "replay"
    recent = recent_episodes(replay, max(PROBE_EPISODES, episodes))
    with torch.random.fork_rng():  # the posterior's samples: the same figures on every call
        torch.manual_seed(0)
        checks = [_episode_checks(agent, episode) for episode in recorded]
        history = [_episode_checks(agent, e) for e in recent]
    joined = {key: np.concatenate([c[key] for c in checks]) for key in checks[0]}
    real_reward, head_reward = _rewards(checks)
    own_real, own_head = _rewards(history[-episodes:])
    shares, histograms = action_saturation(replay, config.prefill)
    return Diagnosis(
        env_id=env_id,
        env_steps=int(state["env_steps"]),
        expert_episodes=episodes,
        expert_success=float(np.mean([e["success"].any() for e in recorded])),
        reward_rmse=_rmse(head_reward, real_reward),
        reward_std=float(real_reward.std()),
        reward_correlation=_correlation(head_reward, real_reward),
        own_reward_rmse=_rmse(own_head, own_real),
        own_reward_std=float(own_real.std()),
        own_reward_correlation=_correlation(own_head, own_real),
        value_correlation=_correlation(joined["value"], joined["return_to_go"]),
        value_to_return=float(joined["value"].mean() / joined["return_to_go"].mean()),
        imagined_correlation=_correlation(joined["imagined_sum"], joined["real_sum"]),
        imagined_rmse=_rmse(joined["imagined_sum"], joined["real_sum"]),
        imagined_std=float(joined["real_sum"].std()),
        action_saturation=shares,
        probe_r2=representation_probes(history[-PROBE_EPISODES:]),
        curves={
            "episode": {k: v.tolist() for k, v in checks[0].items() if k not in REPRESENTATIONS},
            "imagined_sum": joined["imagined_sum"].tolist(),
            "real_sum": joined["real_sum"].tolist(),
            "action_histograms": histograms,
        },
    )


def save(diagnosis: Diagnosis, out: str | Path) -> list[Path]:
    """``diagnosis.json`` and ``diagnosis.png`` (the five checks' panels) in folder ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    data = asdict(diagnosis)
    write_text(out / "diagnosis.json", json.dumps(data, indent=1) + "\n")
    episode = diagnosis.curves["episode"]
    fig, axes = plt.subplots(1, 5, figsize=(22, 4))
    axes[0].plot(episode["reward"], label="env reward")
    axes[0].plot(episode["predicted_reward"], label="reward head")
    axes[0].set(title="1. reward, first expert episode", xlabel="step")
    axes[1].plot(episode["return_to_go"], label="real return-to-go")
    axes[1].plot(episode["value"], label="critic (reward units)")
    axes[1].set(title="2. value, first expert episode", xlabel="step")
    axes[2].scatter(diagnosis.curves["real_sum"], diagnosis.curves["imagined_sum"], s=4)
    axes[2].set(title="3. H-step reward sums", xlabel="real", ylabel="imagined (open loop)")
    lows = np.linspace(-1, 1, HISTOGRAM_BINS + 1)[:-1] + 1 / HISTOGRAM_BINS
    for index, histogram in enumerate(diagnosis.curves["action_histograms"]):
        axes[3].plot(lows, histogram, label=f"quarter {index + 1}")
    axes[3].set(title="4. action components over training", xlabel="action", ylabel="share")
    probes = diagnosis.probe_r2
    axes[4].bar(range(len(probes)), list(probes.values()))
    axes[4].set_xticks(range(len(probes)), list(probes), fontsize=8)
    axes[4].axhline(0, color="k", linewidth=0.5)
    axes[4].set(title="5. reward from each representation", ylabel="held-out R^2")
    for ax in (axes[0], axes[1], axes[3]):
        ax.legend(fontsize=8)
    fig.suptitle(f"{diagnosis.env_id}, MWM after {diagnosis.env_steps} env steps")
    fig.tight_layout()
    fig.savefig(out / "diagnosis.png", dpi=100)
    plt.close(fig)
    return [out / "diagnosis.json", out / "diagnosis.png"]


__all__ = [
    "HELD_OUT_SEED",
    "Diagnosis",
    "action_saturation",
    "diagnose",
    "probe_r2",
    "representation_probes",
    "return_to_go",
    "save",
]
