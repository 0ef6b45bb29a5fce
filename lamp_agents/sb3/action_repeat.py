"""Action repeat: the agent acts every ``repeat`` control steps (DrQ-v2 and MWM's RLBench
config use 2).

Each agent step applies one action for ``repeat`` env steps and returns the last observation,
the sum of the rewards and the last info, but for the per-step scores in it (the pretraining
env's ``eval_reward``), which are summed as the rewards are; an episode that ends inside the
repeat ends there.
The task, its reward per env step, its success test and its 150-step episodes are unchanged:
an episode is ``150 / repeat`` agent steps, and budgets are counted in env steps.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

SUMMED_INFO = ("eval_reward",)  # info entries scored per env step, like the reward


class ActionRepeat(gym.Wrapper):
    """Repeat each action ``repeat`` times; rewards summed, ``info["env_steps"]`` the count."""

    def __init__(self, env: gym.Env, repeat: int) -> None:
        if not isinstance(repeat, int) or repeat < 1:
            raise ValueError(f"repeat must be a positive integer, got {repeat!r}")
        super().__init__(env)
        self.repeat = repeat

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        total, steps, scores = 0.0, 0, dict.fromkeys(SUMMED_INFO, 0.0)
        while steps < self.repeat:
            obs, reward, terminated, truncated, info = self.env.step(action)
            total, steps = total + float(reward), steps + 1
            for key in scores:
                scores[key] += float(info.get(key, 0.0))
            if terminated or truncated:
                break
        summed = {key: value for key, value in scores.items() if key in info}
        return obs, total, terminated, truncated, {**info, **summed, "env_steps": steps}


def repeat_wrapper(repeat: int) -> dict[str, Any]:
    """``make_vec_env`` arguments that wrap each sub-env in :class:`ActionRepeat` (none for 1)."""
    if repeat == 1:
        return {}
    return {"wrapper_class": ActionRepeat, "wrapper_kwargs": {"repeat": repeat}}


__all__ = ["ActionRepeat", "repeat_wrapper"]
