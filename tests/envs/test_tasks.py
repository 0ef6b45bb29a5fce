"""Every downstream task: language, scripted expert, shaped reward, random baseline, layout seeding.

Rollouts render 16x16 images: the experts read privileged state and the physics is the same at any
image size, so small images only make the tests faster. (The env checkers run at full size in
``test_env.py``.)
"""

import inspect

import gymnasium as gym
import numpy as np
import pytest

import lamp_envs
from lamp_envs.demo import expert_episode
from lamp_envs.tasks.phone_on_base import PhoneOnBase
from lamp_envs.tasks.pick_up_cup import PickUpCup
from lamp_envs.tasks.push_button import PushButton
from lamp_envs.tasks.put_rubbish_in_bin import PutRubbishInBin
from lamp_envs.tasks.reach_target import ReachTarget

DOWNSTREAM = lamp_envs.TASK_ENV_IDS
SMALL = 16


@pytest.fixture(scope="module", params=DOWNSTREAM)
def env(request):
    env = gym.make(request.param, image_size=SMALL)
    yield env
    env.close()


def layout(env) -> np.ndarray:
    """Every body's base pose and every joint position."""
    bullet = env.unwrapped.sim.bullet
    values = []
    for body in range(bullet.getNumBodies()):
        position, orientation = bullet.getBasePositionAndOrientation(body)
        values += [*position, *orientation]
        values += [bullet.getJointState(body, j)[0] for j in range(bullet.getNumJoints(body))]
    return np.array(values)


def test_all_eight_downstream_tasks_are_registered():
    assert len(DOWNSTREAM) == 8


def test_task_has_language(env):
    task = env.unwrapped.task
    assert task.description and len(task.instructions) >= 3
    assert all(isinstance(text, str) and text for text in task.instructions)


def test_expert_succeeds(env):
    successes = sum(expert_episode(env, seed, until_success=True)[0] for seed in range(8))
    assert successes >= 7


def test_shaped_reward_rises_over_expert_episode(env):
    expert = lamp_envs.make_expert(env)
    obs, info = env.reset(seed=100)
    start = env.unwrapped.task.shaped_reward()
    assert not info["is_success"]
    truncated = False
    while not truncated:
        obs, reward, _, truncated, info = env.step(expert(obs))
    assert info["is_success"]
    assert reward > start + 0.05


def test_random_actions_rarely_succeed(env):
    env.action_space.seed(0)
    successes = 0
    for seed in range(5):
        env.reset(seed=seed)
        truncated = False
        while not truncated:
            _, _, _, truncated, info = env.step(env.action_space.sample())
        successes += info["is_success"]
    assert successes <= 2


def test_reset_seed_fixes_layout(env):
    env.reset(seed=7)
    first = layout(env)
    env.step(env.action_space.sample())
    env.reset(seed=7)
    np.testing.assert_allclose(layout(env), first, atol=1e-6)
    env.reset(seed=8)
    assert not np.allclose(layout(env), first, atol=1e-3)


def test_resets_create_no_bodies(env):
    env.reset(seed=0)
    bodies = env.unwrapped.sim.bullet.getNumBodies()
    for seed in range(20):
        env.reset(seed=seed)
    assert env.unwrapped.sim.bullet.getNumBodies() == bodies


def test_pretrain_expert_picks_up_an_object():
    env = gym.make("LampPretrain-v0", image_size=SMALL)
    successes = sum(expert_episode(env, seed, until_success=True)[0] for seed in range(8))
    assert successes >= 7
    env.close()


@pytest.mark.slow
@pytest.mark.parametrize("env_id", lamp_envs.ENV_IDS)
def test_expert_succeeds_in_90_percent_of_50_episodes(env_id):
    env = gym.make(env_id, image_size=SMALL)
    successes = sum(expert_episode(env, seed, until_success=True)[0] for seed in range(50))
    assert successes >= 45
    env.close()


# --- the shaped rewards as functions of named quantities -----------------------------------


def test_shaped_reward_is_its_function_of_the_named_terms(env):
    task = env.unwrapped.task
    env.reset(seed=5)
    terms = task.reward_terms()
    assert set(terms) == set(inspect.signature(task.reward).parameters)
    assert all(np.isfinite(v) for v in terms.values())
    assert task.shaped_reward() == pytest.approx(task.reward(**task.reward_terms()))


def test_reach_and_push_rewards_fall_with_distance_and_push_pays_for_depth():
    assert ReachTarget.reward(tip_to_target=0.05) > ReachTarget.reward(tip_to_target=0.2)
    assert PushButton.reward(tip_to_button=0.0, depression=0.004) == 0.0
    assert PushButton.reward(tip_to_button=0.0, depression=0.0) == pytest.approx(-0.03)
    assert PushButton.reward(0.1, 0.002) < PushButton.reward(0.1, 0.003)


def test_staged_rewards_rank_every_later_stage_above_every_earlier_one():
    far, near = 1.5, 0.0
    reach = [PickUpCup.reward(0.0, d, far) for d in (far, near)]
    carry = [PickUpCup.reward(1.0, near, d) for d in (far, near)]
    assert reach[0] < reach[1] <= 1.0 < carry[0] < carry[1] <= 2.0
    off_base = PhoneOnBase.reward(0.0, 1.0, near, near)
    held, released = (PhoneOnBase.reward(1.0, grasped, far, far) for grasped in (1.0, 0.0))
    assert off_base < held < released
    stages = [
        PutRubbishInBin.reward(0.0, 0.0, near, far, far, 0.0),  # reaching
        PutRubbishInBin.reward(0.0, 1.0, near, near, far, 0.0),  # lifting
        PutRubbishInBin.reward(0.0, 1.0, near, far, near, 1.0),  # carrying to the bin
        PutRubbishInBin.reward(1.0, 0.0, far, far, far, 1.0),  # in the bin
    ]
    assert stages == sorted(stages) and len(set(stages)) == 4


def _press_on_top(env, seed: int, steps: int = 25) -> list[tuple[bool, bool]]:
    """Close the gripper above the red cup and push down onto its top: per step, (both
    fingers touch the cup, the task counts it grasped)."""
    env.reset(seed=seed)
    task = env.unwrapped.task
    robot, sim = task.robot, task.sim
    top = sim.position(task.item) + (0.0, 0.0, 0.04)
    states = []
    for _ in range(steps):
        delta = np.clip((top - task.tip()) / robot.max_delta, -1, 1)
        delta[2] = -1.0 if np.linalg.norm((top - task.tip())[:2]) < 0.01 else delta[2]
        env.step(np.array([*delta, -1.0], dtype=np.float32))
        touching = all(sim.in_contact(robot.body, task.item, link_a=f) for f in (9, 10))
        states.append((touching, task.grasped(task.item)))
    return states


def test_fingertips_pressed_on_top_of_a_body_are_no_grasp():
    """Closed fingertips pushed onto the cup's top both touch it, yet hold nothing: the grasp
    test asks for a squeeze from both sides (the expert's grasps pass, above)."""
    env = gym.make("LampPickUpCup-v0", image_size=SMALL)
    try:
        states = [s for seed in range(3) for s in _press_on_top(env, seed)]
    finally:
        env.close()
    assert sum(touching for touching, _ in states) >= 10  # the press does reach the top
    assert not any(grasped for _, grasped in states)
