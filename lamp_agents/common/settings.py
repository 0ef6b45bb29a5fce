"""``--set FIELD=VALUE`` for any agent config dataclass: names checked against its fields,
values parsed by each field's type, a clear error for anything else.

    parse_assignments(MWMConfig, ["rssm_deter=512", "train_every=5", "model_optimizer.lr=1e-4"])
    -> {"rssm_deter": 512, "train_every": 5, "model_optimizer": OptimizerConfig(lr=1e-4, ...)}

Types understood: ``int``, ``float``, ``bool``, ``str``, ``X | None`` (``none``), ``str | float``
(a number if it reads as one), ``tuple[int, ...]`` / ``tuple[str, ...]`` (comma-separated,
empty for ``()``), and nested dataclasses (``field.subfield=value``).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any

from lamp_envs.checks import check_choice

_TRUE, _FALSE = {"1", "true", "yes", "on"}, {"0", "false", "no", "off"}
# What a pretrained critic (PPO: value function) becomes at finetuning, the ``finetune_critic``
# field of the agents that have one: "probe", the paper's linear probe (bodies frozen under fresh
# output layers); "bodies", bodies trained from their pretrained weights under fresh output
# layers (URLB); "fresh", re-initialised whole (Mastering URLB's critic reset, PEBBLE's reset).
FINETUNE_CRITICS = ("probe", "bodies", "fresh")


def check_finetune_critic(finetune_critic: object) -> None:
    """A ValueError unless ``finetune_critic`` is one of :data:`FINETUNE_CRITICS`."""
    check_choice("finetune_critic", finetune_critic, FINETUNE_CRITICS)


def _parse(text: str, kind: Any, name: str) -> Any:
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin in (typing.Union, types.UnionType):
        if type(None) in args and text.lower() in {"none", "null"}:
            return None
        errors = []
        # Numbers before strings, so "0.1" is a float for `str | float`.
        for option in sorted((a for a in args if a is not type(None)), key=lambda a: a is str):
            try:
                return _parse(text, option, name)
            except ValueError as error:
                errors.append(str(error))
        raise ValueError("; ".join(errors))
    if origin is tuple:
        item = args[0] if args else str
        parts = [p.strip() for p in text.split(",") if p.strip()]
        return tuple(_parse(p, item, name) for p in parts)
    if kind is bool:
        if text.lower() in _TRUE | _FALSE:
            return text.lower() in _TRUE
        raise ValueError(f"{name} must be true or false, got {text!r}")
    if kind in (int, float):
        try:
            value = kind(text)
        except ValueError:
            raise ValueError(f"{name} must be {kind.__name__}, got {text!r}") from None
        if not math.isfinite(value):
            raise ValueError(f"{name} must be a finite number, got {text!r}")
        return value
    if kind is str:
        return text
    raise ValueError(f"{name} has a type ({kind}) that cannot be set from the command line")


def parse_assignments(config_cls: type, assignments: Sequence[str]) -> dict[str, Any]:
    """``["field=value", ...]`` -> ``{field: typed value}``, ready for ``dataclasses.replace``
    on an instance of ``config_cls``; nested ``a.b=v`` replace ``b`` in the default of ``a``."""
    hints = typing.get_type_hints(config_cls)
    names = [f.name for f in dataclasses.fields(config_cls)]
    defaults = {f.name: f.default for f in dataclasses.fields(config_cls)}
    out: dict[str, Any] = {}
    nested: dict[str, list[str]] = {}
    given: dict[str, str] = {}
    for assignment in assignments:
        name, sep, value = assignment.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"--set takes FIELD=VALUE, got {assignment!r}")
        if name in given:  # the last would win silently
            raise ValueError(f"--set gives {name} twice ({given[name]!r}, {assignment!r})")
        given[name] = assignment
        head, dot, rest = name.partition(".")
        if head not in names:
            raise ValueError(
                f"{config_cls.__name__} has no field {head!r}; its fields: {', '.join(names)}"
            )
        if dot:
            if not dataclasses.is_dataclass(hints[head]):
                raise ValueError(f"{head} is not a nested config, so {name!r} cannot be set")
            nested.setdefault(head, []).append(f"{rest}={value}")
        else:
            out[head] = _parse(value.strip(), hints[head], head)
    for head, items in nested.items():
        base = out.get(head, defaults[head])
        out[head] = dataclasses.replace(base, **parse_assignments(hints[head], items))
    return out


def preset_config(agent: str, presets: Mapping[str, Any], preset: str, **overrides: Any) -> Any:
    """Preset ``preset`` of ``presets`` with fields replaced (every agent's ``get_config``); an
    unknown preset or field raises a ``ValueError`` that names the valid ones."""
    check_choice(f"{agent} preset", preset, sorted(presets))
    base = presets[preset]
    names = [f.name for f in dataclasses.fields(base)]
    unknown = sorted(set(overrides) - set(names))
    if unknown:
        raise ValueError(
            f"{type(base).__name__} has no field {unknown[0]!r}; its fields: {', '.join(names)}"
        )
    return dataclasses.replace(base, **overrides)


def check_finite(config: Any) -> None:
    """A ValueError naming the first float field of a dataclass that is NaN or infinite."""
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"{field.name} must be a finite number, got {value}")


def check_count(name: str, value: Any, least: int = 1) -> None:
    """A ValueError unless ``value`` is an integer ``>= least`` (a size, a count, a period)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < least:
        kind = "a positive integer" if least == 1 else f"an integer >= {least}"
        raise ValueError(f"{name} must be {kind}, got {value!r}")


def check_positive(config: Any, names: Sequence[str]) -> None:
    """A ValueError naming the first of ``names`` that is not a positive integer."""
    for name in names:
        check_count(name, getattr(config, name))


def finetuning_config(
    pretrained: Any, overrides: Mapping[str, Any], network_fields: Sequence[str]
) -> Any:
    """The pretraining's config with ``overrides`` replaced, for a finetuning: a ValueError where
    an override changes one of ``network_fields`` (those that shape the pretrained networks, or
    what their inputs mean), since a finetuning loads those networks as they are."""
    for name in network_fields:
        if name in overrides and overrides[name] != getattr(pretrained, name):
            raise ValueError(
                f"{name} is the pretraining's ({getattr(pretrained, name)!r}), not "
                f"{overrides[name]!r}: a finetuning loads the pretrained networks as they are"
            )
    return dataclasses.replace(pretrained, **overrides)


class SideBySideEvaluation:
    """For agent configs with ``eval_episodes`` and ``eval_envs`` (the episodes that run side by
    side): how many evaluation envs to build."""

    eval_episodes: int
    eval_envs: int

    @property
    def eval_sub_envs(self) -> int:
        """No more envs than there are episodes to run."""
        return min(self.eval_envs, self.eval_episodes)


__all__ = [
    "FINETUNE_CRITICS",
    "SideBySideEvaluation",
    "check_finetune_critic",
    "check_count",
    "check_finite",
    "check_positive",
    "finetuning_config",
    "parse_assignments",
]
