"""LampPretrain-v0: random objects, randomized looks, its info, bad input and no leaks."""

import os
from pathlib import Path

import gymnasium as gym
import numpy as np
import pybullet
import pytest
import trimesh

import lamp_envs  # noqa: F401
from lamp_envs.objects import OBJECT_CLASSES


@pytest.fixture(scope="module")
def env():
    env = gym.make("LampPretrain-v0")
    yield env
    env.close()


def test_reward_zero_and_info(env):
    obs, info = env.reset(seed=0)
    assert len(info["objects"]) == 3 and set(info["objects"]) <= set(OBJECT_CLASSES)
    assert len(set(info["object_keys"])) == 3
    assert -1 <= info["environment"] < 96
    for _ in range(5):
        obs, reward, _, _, info = env.step(env.action_space.sample())
        assert reward == 0.0
        assert 0.0 <= info["eval_reward"] <= 4.0


def test_objects_and_textures_change_between_episodes(env):
    scenes, fronts, looks = set(), [], set()
    for seed in range(12):
        obs, info = env.reset(seed=seed)
        scenes.add(tuple(info["object_keys"]))
        looks.add(info["environment"])
        fronts.append(obs["image_front"])
    assert len(scenes) >= 10
    assert len(looks) >= 6 and all(-1 <= k < 96 for k in looks)
    # The background (top rows: the wall behind the robot) changes with the look.
    backgrounds = {front[:6].tobytes() for front in fronts}
    assert len(backgrounds) >= 6


def test_looks_stay_within_96_environments_and_default_is_kept_20_percent():
    env = gym.make("LampPretrain-v0").unwrapped
    sampler = env.task.looks
    rng = np.random.default_rng(0)
    indices = [sampler.sample(rng)[0] for _ in range(4000)]
    assert set(indices) <= set(range(-1, 96))
    assert len(set(indices)) == 97
    assert abs(np.mean(np.array(indices) == -1) - 0.2) < 0.03
    env.close()


def test_grasp_raises_eval_reward(env):
    expert = lamp_envs.make_expert(env)
    obs, info = env.reset(seed=3)
    start = info["eval_reward"]
    for _ in range(150):
        obs, _, _, _, info = env.step(expert(obs))
        if info["is_success"]:
            break
    assert info["is_success"] and info["eval_reward"] > 3.0 > start


def test_object_classes_can_be_chosen():
    env = gym.make("LampPretrain-v0", object_classes=["mug", "knife"], n_objects=2)
    for seed in range(4):
        _, info = env.reset(seed=seed)
        assert set(info["objects"]) <= {"mug", "knife"}
    env.close()


def test_unknown_class_names_the_valid_ones():
    with pytest.raises(ValueError, match="telephone"):
        gym.make("LampPretrain-v0", object_classes=["dragon"])


@pytest.mark.parametrize(
    ("setting", "message"),
    [  # 2.5 objects used to fail at the first reset; "mug" was read as classes m, u, g
        ({"n_objects": 2.5}, "n_objects must be an integer from 1 to 6, got 2.5"),
        ({"n_objects": 0}, "n_objects must be an integer from 1 to 6, got 0"),
        ({"object_classes": "mug"}, "object_classes must be a list of names, got 'mug'"),
        (  # it used to pass make and fail at the first reset
            {"object_classes": ["mug"], "instances_per_class": 2},
            "n_objects 3 exceeds the object library's 2 instances: add classes or "
            "instances_per_class",
        ),
    ],
)
def test_scene_settings_that_cannot_make_sense_are_refused(setting, message):
    with pytest.raises(ValueError, match=f"^{message}$"):
        gym.make("LampPretrain-v0", **setting)


def test_a_refused_setting_leaves_no_simulator_connected():
    import pybullet

    def connected() -> list[int]:
        return [c for c in range(16) if pybullet.getConnectionInfo(c)["isConnected"]]

    before = connected()
    with pytest.raises(ValueError):
        gym.make("LampPretrain-v0", n_objects=0)
    with pytest.raises(TypeError):
        gym.make("LampReachTarget-v0", no_such_setting=1)
    assert connected() == before


def test_six_objects_always_keep_their_clearance():
    """A crowded layout is drawn again rather than keeping a spot too close to another."""
    from lamp_envs.tasks.pretrain import CLEARANCE

    env = gym.make("LampPretrain-v0", image_size=16, n_objects=6, randomize_textures=False)
    task = env.unwrapped.task
    for seed in range(400):  # the old draw left about 1 in 80 six-object layouts crowded
        layout = task._layout(np.random.default_rng(seed))
        spots = np.array([xy for xy, _ in layout])
        gaps = np.linalg.norm(spots[:, None] - spots[None], axis=-1) + np.eye(6)
        assert len(layout) == 6 and gaps.min() >= CLEARANCE
    env.close()


@pytest.mark.parametrize("folder", ["missing", "empty"])
def test_bad_texture_or_mesh_folder(tmp_path, folder):
    path = tmp_path / folder
    if folder == "empty":
        path.mkdir()
    with pytest.raises(ValueError, match=r"\.png|\.jpg"):
        gym.make("LampPretrain-v0", texture_dir=path)
    with pytest.raises(ValueError, match="model_normalized.obj"):
        gym.make("LampPretrain-v0", shapenet_dir=path)


def test_a_truncated_texture_fails_when_the_env_is_made(tmp_path):
    """It used to pass ``make`` and fail at the first reset that drew it (the 47th, once)."""
    from PIL import Image

    good = tmp_path / "good.png"
    Image.fromarray(np.full((64, 64, 3), 90, np.uint8)).save(good)
    noise = np.random.default_rng(0).integers(0, 255, (64, 64, 3), dtype=np.uint8)
    Image.fromarray(noise).save(tmp_path / "bad.png")
    data = (tmp_path / "bad.png").read_bytes()
    (tmp_path / "bad.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="cannot read image bad.png"):
        gym.make("LampPretrain-v0", texture_dir=tmp_path)


def test_shapenet_folder_adds_objects(tmp_path):
    model = tmp_path / "03797390" / "abc" / "models"
    model.mkdir(parents=True)
    trimesh.creation.cylinder(radius=0.4, height=1.0, sections=10).export(
        model / "model_normalized.obj"
    )
    env = gym.make("LampPretrain-v0", shapenet_dir=tmp_path, object_classes=["mug"], n_objects=1,
                   instances_per_class=1)
    keys = {env.reset(seed=seed)[1]["object_keys"][0] for seed in range(10)}
    assert any(key.startswith("shapenet/") for key in keys)
    env.close()


def _resident_megabytes() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


@pytest.mark.parametrize("resets", [300, pytest.param(3000, marks=pytest.mark.slow)])
def test_resets_leak_no_bodies_shapes_or_memory(resets):
    env = gym.make("LampPretrain-v0").unwrapped
    env.reset(seed=0)
    scene_bodies = env.sim.bullet.getNumBodies() - env.task.n_objects
    instances = len(env.task.library.instances())
    first_probe = env.sim.bullet.createCollisionShape(pybullet.GEOM_SPHERE, radius=0.01)
    for seed in range(1, 200):  # most instances have been used by now
        env.reset(seed=seed)
    memory = _resident_megabytes()
    for seed in range(200, 200 + resets):
        env.reset(seed=seed)
    # One body and one collision shape per library instance at most, however many resets.
    assert env.sim.bullet.getNumBodies() <= scene_bodies + instances
    last_probe = env.sim.bullet.createCollisionShape(pybullet.GEOM_SPHERE, radius=0.01)
    assert last_probe - first_probe <= instances + 1
    assert _resident_megabytes() - memory < 5.0
    env.close()


def test_making_and_closing_envs_leaves_no_python_objects_behind():
    """pybullet keeps the vertex lists a visual shape is built from: ~0.7 MiB per env leaked."""
    import gc
    import tracemalloc

    def cycle():
        env = gym.make("LampPretrain-v0")
        env.reset(seed=0)
        env.close()

    cycle()
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    for _ in range(4):
        cycle()
    gc.collect()
    grown = tracemalloc.take_snapshot().compare_to(before, "filename")
    tracemalloc.stop()
    # The objects' shapes (was 1.3 MiB here) and the room's boxes (was ~60 kB per env).
    ours = sum(
        s.size_diff for s in grown
        if Path(s.traceback[0].filename).parent.name == "objects"
        or s.traceback[0].filename.endswith("sim.py")
    )
    assert ours < 50_000, f"{ours / 2**20:.2f} MiB still allocated from lamp_envs' meshes"
