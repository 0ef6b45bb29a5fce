"""SB3 model files are read with no code run from them: a pickled payload in ``data`` never
runs (through ``lamp finetune``, the experiment's PPO path and the Python API), and a state
dict holding more than tensors is refused, saying why."""

from __future__ import annotations

import base64
import json
import warnings
import zipfile
from pathlib import Path

import cloudpickle
import pytest
import torch
from stable_baselines3 import PPO

from lamp_agents.cli import main
from lamp_agents.feature_sac import train
from lamp_agents.feature_sac.config import get_config
from lamp_agents.sb3 import finetune, load_for_finetuning, make_instructed_venv
from lamp_agents.sb3.safe_load import BoxShape, load_into, read_model
from lamp_envs import PRETRAIN_ENV_ID
from lamp_rewards import load_reward_model

warnings.filterwarnings("ignore", category=UserWarning)
TINY_PPO = {"n_steps": 16, "batch_size": 16, "n_epochs": 1}


class Payload:
    """Unpickling this writes ``marker``: a stand-in for any code a model file could run."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return exec, (f"open({str(self.marker)!r}, 'w').write('ran')",)


def plant_payload(model_zip: Path, marker: Path) -> None:
    """Put the payload where SB3's loader unpickles: a new ``data`` entry and in place of the
    pickled observation space."""
    pickled = {":serialized:": base64.b64encode(cloudpickle.dumps(Payload(marker))).decode()}
    with zipfile.ZipFile(model_zip) as archive:
        files = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(files["data"])
    data["observation_space"][":serialized:"] = pickled[":serialized:"]
    data["extra"] = pickled
    files["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(model_zip, "w") as archive:
        for name, content in files.items():
            archive.writestr(name, content)


def replace_entry(model_zip: Path, name: str, value: object) -> None:
    with zipfile.ZipFile(model_zip) as archive:
        files = {n: archive.read(n) for n in archive.namelist()}
    path = model_zip.with_suffix(".entry")
    torch.save(value, path)
    files[name] = path.read_bytes()
    with zipfile.ZipFile(model_zip, "w") as archive:
        for entry, content in files.items():
            archive.writestr(entry, content)


@pytest.fixture(scope="module")
def model():
    return load_reward_model(bf16=False)


@pytest.fixture
def ppo_zip(model, tmp_path):
    venv = make_instructed_venv("LampReachTarget-v0", model, env_kwargs={"image_size": 36})
    agent = PPO("MultiInputPolicy", venv, seed=0, **TINY_PPO)
    agent.save(tmp_path / "model.zip")
    return tmp_path / "model.zip", agent


def test_a_ppo_file_payload_does_not_run(ppo_zip, model, tmp_path):
    path, agent = ppo_zip
    marker = tmp_path / "marker"
    plant_payload(path, marker)
    venv = make_instructed_venv("LampReachTarget-v0", model, env_kwargs={"image_size": 36})
    loaded = load_for_finetuning(path, venv, **TINY_PPO)
    assert not marker.exists()
    saved = agent.policy.state_dict()
    for key, value in loaded.policy.state_dict().items():
        assert torch.equal(value, saved[key]), key
    assert (loaded.n_steps, loaded.gamma, loaded.n_epochs) == (16, agent.gamma, 1)
    finetune(path, "LampReachTarget-v0", total_timesteps=16, model=model, **TINY_PPO)
    assert not marker.exists()
    with pytest.raises(ValueError, match="not a Gymnasium space"):
        PPO.load(path)  # SB3's own loader runs the payload (then finds no space)
    assert marker.read_text() == "ran"


def test_a_state_dict_holding_an_object_is_refused(ppo_zip, tmp_path):
    path, _ = ppo_zip
    marker = tmp_path / "marker"
    replace_entry(path, "policy.pth", {"weight": Payload(marker)})
    with pytest.raises(ValueError, match=r"its policy\.pth holds more than tensors"):
        read_model(path)
    assert not marker.exists()
    with zipfile.ZipFile(path) as archive:
        files = {n: archive.read(n) for n in archive.namelist()}
    with zipfile.ZipFile(path, "w") as archive:
        for name, content in files.items():
            archive.writestr(name, content[:40] if name == "policy.pth" else content)
    with pytest.raises(ValueError, match=r"model\.zip's policy\.pth is not readable"):
        read_model(path)


def test_files_that_are_not_models_or_do_not_fit_are_refused(ppo_zip, model, tmp_path):
    path, _ = ppo_zip
    saved = read_model(path)
    assert saved.space_shapes("observation_space") == {
        "image_front": BoxShape((3, 36, 36), "uint8"),
        "image_wrist": BoxShape((3, 36, 36), "uint8"),
        "lang_embedding": BoxShape((384,), "float32"),
        "state": BoxShape((10,), "float32"),
    }
    assert saved.plain("n_steps") == 16
    with pytest.raises(ValueError, match="'lr_schedule' is a pickled object"):
        saved.plain("lr_schedule")
    (tmp_path / "notes.zip").write_text("not a zip")
    with pytest.raises(ValueError, match="is not a readable SB3 model file"):
        read_model(tmp_path / "notes.zip")
    with zipfile.ZipFile(tmp_path / "other.zip", "w") as archive:
        archive.writestr("weights.pth", b"")
    with pytest.raises(ValueError, match=r"is not an SB3 model file \(no data or policy.pth"):
        read_model(tmp_path / "other.zip")
    venv = make_instructed_venv("LampReachTarget-v0", model, env_kwargs={"image_size": 36})
    wider = PPO("MultiInputPolicy", venv, policy_kwargs={"net_arch": [8]}, **TINY_PPO)
    with pytest.raises(ValueError, match="does not fit this PPO"):
        load_into(wider, path)


def test_a_ppo_whose_policy_kwargs_are_pickled_needs_them_given(model, tmp_path):
    venv = make_instructed_venv("LampReachTarget-v0", model, env_kwargs={"image_size": 36})
    kwargs = {"activation_fn": torch.nn.ReLU, "net_arch": [8]}  # a class: SB3 pickles them
    PPO("MultiInputPolicy", venv, policy_kwargs=kwargs, **TINY_PPO).save(tmp_path / "m.zip")
    with pytest.raises(ValueError, match="'policy_kwargs' is a pickled object, which lamp never"):
        load_for_finetuning(tmp_path / "m.zip", venv)
    loaded = load_for_finetuning(tmp_path / "m.zip", venv, policy_kwargs=kwargs)
    assert loaded.policy.activation_fn is torch.nn.ReLU


def test_lamp_finetune_runs_no_payload_of_a_pretraining(tmp_path, capsys):
    tiny = get_config("tiny", max_episode_steps=10, learning_starts=1)
    pre = tmp_path / "pre"
    pretrained = train.pretrain(PRETRAIN_ENV_ID, pre, 2, tiny, eval_every=10_000, progress=False)
    pretrained = pretrained.agent
    marker = tmp_path / "marker"
    plant_payload(pre / train.MODEL_FILE, marker)
    args = ["finetune", "--checkpoint", str(pre), "--env", "LampReachTarget-v0", "--steps", "2"]
    assert main([*args, "--logdir", str(tmp_path / "ft"), "--no-progress"]) == 0
    assert not marker.exists()
    assert (tmp_path / "ft" / train.MODEL_FILE).is_file()
    saved = pretrained.policy.actor.state_dict()
    models = train.Models(tiny)
    venv = train.make_task_venv("LampReachTarget-v0", tiny, models, 0)
    loaded = load_into(train.new_agent(tiny, venv, 0), pre / train.MODEL_FILE)
    for key, value in loaded.policy.actor.state_dict().items():
        assert torch.equal(value, saved[key]), key
    assert torch.equal(loaded.log_ent_coef, pretrained.log_ent_coef)
    replace_entry(pre / train.MODEL_FILE, "policy.pth", {"weight": Payload(marker)})
    with pytest.raises(SystemExit) as error:
        main([*args, "--logdir", str(tmp_path / "ft2"), "--no-progress"])
    assert error.value.code == 2 and not marker.exists()
    assert "its policy.pth holds more than tensors" in capsys.readouterr().err
    assert not (tmp_path / "ft2").exists()  # refused before the logdir was made


def test_the_python_finetune_refuses_a_bad_model_file_before_making_its_logdir(tmp_path):
    tiny = get_config("tiny", max_episode_steps=10, learning_starts=1)
    pre = tmp_path / "pre"
    train.pretrain(PRETRAIN_ENV_ID, pre, 2, tiny, eval_every=10_000, progress=False)
    replace_entry(pre / train.MODEL_FILE, "policy.pth", {"weight": Payload(tmp_path / "marker")})
    with pytest.raises(ValueError, match="holds more than tensors"):
        train.finetune("LampReachTarget-v0", tmp_path / "ft", 2, pre, progress=False)
    assert not (tmp_path / "ft").exists() and not (tmp_path / "marker").exists()
