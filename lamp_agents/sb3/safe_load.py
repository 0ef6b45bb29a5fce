"""Reading SB3 model files (``model.zip``) without running code from them.

``SAC.load`` / ``PPO.load`` rebuild the agent from the zip's ``data`` entry, whose non-JSON
values (spaces, schedules, classes) are cloudpickled: reading a file runs whatever code it
carries. Here the agent is built fresh, by the caller (its config and env), and only the
networks' and optimizers' ``state_dict`` files are read, with ``torch.load(weights_only=True)``,
which refuses anything but tensors and plain containers. Of ``data``, only plain JSON values
are read; its pickled entries are never deserialised (the spaces are read from the readable
text SB3 writes beside each pickle). Every SB3 file, old or new, loads this way, or is refused
with a ``ValueError`` that says why.
"""

from __future__ import annotations

import inspect
import io
import json
import pickle
import re
import zipfile
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Any, NamedTuple, TypeVar

import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.save_util import recursive_getattr
from stable_baselines3.common.vec_env import VecEnv

Agent = TypeVar("Agent", bound=BaseAlgorithm)
PICKLED = ":serialized:"  # SB3's key of a cloudpickled value in ``data``
VARIABLES = "pytorch_variables"  # tensors that are not modules' state (SAC's log_ent_coef)
# One Box as gymnasium writes it: Box(low, high, (shape), dtype); bounds hold no commas.
BOX = re.compile(r"Box\([^,]+, [^,]+, \((?P<shape>[\d, ]*)\), (?P<dtype>\w+)\)")
KEYED_BOX = re.compile(rf"'(?P<key>[^']+)': (?P<box>{BOX.pattern})")


class BoxShape(NamedTuple):
    """What a network's layers depend on of a Box space."""

    shape: tuple[int, ...]
    dtype: str


def box_shape(space: spaces.Space) -> BoxShape:
    if not isinstance(space, spaces.Box):
        raise ValueError(f"only Box spaces (and Dicts of them) are read, got {space}")
    return BoxShape(tuple(space.shape), str(space.dtype))


def space_shapes(space: spaces.Space) -> dict[str, BoxShape]:
    """A space's Boxes by key (``""`` for a plain Box)."""
    if isinstance(space, spaces.Dict):
        return {key: box_shape(s) for key, s in space.spaces.items()}
    return {"": box_shape(space)}


@dataclass(frozen=True)
class SavedModel:
    """An SB3 model file as read safely: its plain JSON ``data`` values, its modules' and
    optimizers' state dicts, and its other tensors."""

    path: Path
    data: dict[str, Any]  # pickled values as SB3's readable description of them
    params: dict[str, dict[str, Any]]
    variables: dict[str, torch.Tensor]

    def plain(self, name: str) -> Any:
        """A ``data`` value that is plain JSON; a ValueError if it is absent or pickled."""
        if name not in self.data:
            raise ValueError(f"{self.path} records no {name!r}")
        value = self.data[name]
        if isinstance(value, dict) and PICKLED in value:
            raise ValueError(
                f"{self.path}'s {name!r} is a pickled object, which lamp never unpickles "
                "(it could run code)"
            )
        return value

    def space_shapes(self, name: str) -> dict[str, BoxShape]:
        """The Boxes of the saved ``observation_space`` / ``action_space``, by key."""
        entry = self.data.get(name)
        if not isinstance(entry, dict) or PICKLED not in entry:
            raise ValueError(f"{self.path} records no {name}")
        kind = str(entry.get(":type:", ""))
        if kind.endswith(".Dict'>"):
            found = {
                m["key"]: _box_text(m["box"]) for m in KEYED_BOX.finditer(str(entry["spaces"]))
            }
            if found:
                return found
        elif kind.endswith(".Box'>") and isinstance(entry.get("_shape"), list):
            return {"": BoxShape(tuple(entry["_shape"]), str(entry["dtype"]))}
        raise ValueError(f"{self.path}'s {name} is not a Box or a Dict of Boxes ({kind})")


def _box_text(text: str) -> BoxShape:
    match = BOX.fullmatch(text)
    assert match is not None  # KEYED_BOX found it
    shape = tuple(int(n) for n in match["shape"].replace(",", " ").split())
    return BoxShape(shape, match["dtype"])


def read_model(path: str | PathLike) -> SavedModel:
    """An SB3 ``.zip`` read with no code run from it (see the module docs); a ValueError names
    what is wrong with a file that is not one, or that holds more than tensors."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no SB3 model file at {path}")
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
            if "data" not in names or "policy.pth" not in names:
                raise ValueError(f"{path} is not an SB3 model file (no data or policy.pth in it)")
            data = json.loads(archive.read("data").decode())
            tensors = {
                name.removesuffix(".pth"): _weights(path, name, archive.read(name))
                for name in names
                if name.endswith(".pth")
            }
    except (zipfile.BadZipFile, json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"{path} is not a readable SB3 model file ({error})") from None
    variables = tensors.pop(VARIABLES, None) or tensors.pop("tensors", None) or {}
    return SavedModel(path, data, tensors, variables)


def _weights(path: Path, name: str, raw: bytes) -> Any:
    try:
        return torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as error:  # weights_only's refusal of any other object
        first = str(error).strip().splitlines()[0]
        raise ValueError(
            f"refused {path}: its {name} holds more than tensors, and reading it could run "
            f"code ({first})"
        ) from None
    except (RuntimeError, EOFError, ValueError) as error:  # a truncated or corrupt entry
        raise ValueError(f"{path}'s {name} is not readable: {error}") from None


def load_into(agent: Agent, saved: SavedModel | str | PathLike) -> Agent:
    """``agent`` (built fresh, of the file's sizes) with the saved weights, optimizer states
    and tensors of an SB3 file (its path, or :func:`read_model`'s reading of it); a ValueError
    if they do not fit it."""
    saved = saved if isinstance(saved, SavedModel) else read_model(saved)
    path = saved.path
    expected = set(agent._get_torch_save_params()[1])
    unknown = set(saved.variables) - expected
    try:
        if unknown:
            raise ValueError(f"tensors {sorted(unknown)} that this agent does not have")
        agent.set_parameters(saved.params, exact_match=True, device=agent.device)
        for name, value in saved.variables.items():
            target = recursive_getattr(agent, name)
            if not isinstance(value, torch.Tensor) or value.shape != target.shape:
                raise ValueError(f"{name} is {value!r}, not a tensor of shape {target.shape}")
            with torch.no_grad():
                target.copy_(value)
    except (ValueError, RuntimeError, KeyError) as error:
        raise ValueError(
            f"{path} does not fit this {type(agent).__name__} (the networks are built from "
            f"the run's config and env, and must match the saved ones): {error}"
        ) from None
    return agent


def load_ppo(path: str | PathLike, venv: VecEnv, device: str = "cpu", **ppo_kwargs: Any) -> PPO:
    """The PPO saved at ``path`` on ``venv``, read safely: ``policy_kwargs`` and the
    hyperparameters saved as plain JSON are kept, ``ppo_kwargs`` override them; settings SB3
    pickled (schedules such as ``clip_range``) take PPO's defaults unless given."""
    saved = read_model(path)
    accepted = set(inspect.signature(PPO.__init__).parameters) - {
        "self", "policy", "env", "device", "seed", "verbose", "_init_setup_model",
    }  # fmt: skip
    kwargs = {
        name: value
        for name, value in saved.data.items()
        if name in accepted and not (isinstance(value, dict) and PICKLED in value)
    }
    if "policy_kwargs" not in ppo_kwargs:
        saved.plain("policy_kwargs")  # a pickled one (custom classes) is refused, saying why
    kwargs.update(ppo_kwargs)
    observations = venv.observation_space
    if isinstance(observations, spaces.Dict):
        policy = "MultiInputPolicy"
    else:
        policy = "CnnPolicy" if is_image_space(observations) else "MlpPolicy"
    return load_into(PPO(policy, venv, device=device, **kwargs), saved)


__all__ = ["BoxShape", "SavedModel", "load_into", "load_ppo", "read_model", "space_shapes"]
