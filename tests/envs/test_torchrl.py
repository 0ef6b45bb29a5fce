"""TorchRL runs the envs through its own Gymnasium wrapper (the optional ``torchrl`` extra)."""

import pytest

torchrl = pytest.importorskip("torchrl")

from torchrl.envs import GymEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import lamp_envs  # noqa: E402, F401


def test_torchrl_gym_env_checks_its_specs_and_carries_is_success():
    env = GymEnv("LampReachTarget-v0")
    env.auto_register_info_dict()  # needs numpy scalars in info (Python bools failed)
    check_env_specs(env)
    rollout = env.rollout(5)
    assert rollout["next", "is_success"].shape[0] == 5
    assert {"image_front", "image_wrist", "observation"} <= set(rollout.keys())
    env.close()
