"""The run contract every agent keeps (``lamp train|pretrain|finetune``, any ``--agent``, and
the experiment's runs): what a run's logdir holds and what re-running a command there does.

A run's logdir holds::

    config.json   the run's settings, one schema for every agent (:func:`run_record`)
    curve.csv     one row per greedy evaluation (:data:`CURVE_COLUMNS`, :class:`CurveLog`)
    done.json     written when the run has ended: its env steps and last evaluation
    the agent's checkpoint, written at every evaluation (and by MWM more often): feature-SAC
    ``model.zip`` and ``replay.npz`` (and a pretraining's novelty model, ``env_state.pt``); PPO
    ``model.zip``; MWM ``checkpoint.pt`` and ``replay/``
    (and its training log ``metrics.csv``)

Re-running the command that made a logdir does nothing where ``done.json`` is there, and
otherwise resumes from the checkpoint (a killed run); the same logdir with other settings is
refused with an :class:`OtherRun` (a ``ValueError``) naming each setting that differs
(:func:`open_run`). Only the device and the package version may change between attempts, and
the budget may grow: the same command with a larger ``--steps`` goes on from the run's last
checkpoint to the new budget, finished or not (:func:`extend`).
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import lamp_envs
from lamp_agents.common.devices import check_device
from lamp_agents.common.files import append_rows, read_rows, write_rows, write_text
from lamp_agents.common.locks import LOCK_FILE, hold_logdir
from lamp_envs.checks import check_choice
from lamp_envs.seeds import check_run_seed
from lamp_rewards import RewardModel, load_reward_model

log = logging.getLogger("lamp.runs")  # resuming and extending runs; the CLI prints its INFO

SCHEMA = "lamp-run/2"
CONFIG_FILE = "config.json"
CURVE_FILE = "curve.csv"
DONE_FILE = "done.json"
CURVE_COLUMNS = ("step", "success_rate", "return", "eval_return", "seconds")
EVAL_EVERY = 5_000  # env steps between two evaluations (every run also evaluates at its end)
MAY_DIFFER = ("device", "version")  # a resumed attempt may run elsewhere, or after an update
KINDS = ("scratch", "pretrain", "finetune")
COMMANDS = {"scratch": "train", "pretrain": "pretrain", "finetune": "finetune"}  # the CLI's


def package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("lamp-rl")
    except PackageNotFoundError:  # a source tree that is not installed
        return "unknown"


def preset_name(config: Any, presets: Mapping[str, Any]) -> str:
    """The preset ``config`` was made from: the one it differs from in the fewest fields."""

    def differing(preset: Any) -> int:
        return sum(getattr(config, f.name) != getattr(preset, f.name) for f in fields(config))

    return min(presets, key=lambda name: differing(presets[name]))


def run_record(
    agent: str, kind: str, config: Any, presets: Mapping[str, Any], *, env_id: str, steps: int,
    eval_every: int, seed: int, device: str, **settings: Any,
) -> dict[str, Any]:  # fmt: skip
    """A run's ``config.json``: the agent, the kind of run, the preset and the whole config, the
    budget, the seed, the device, the package version, and the run's own ``settings`` (reward
    model, prompt style, instruction, pretraining logdir). A bad budget, seed or device (one this
    machine lacks) is refused here, before any logdir is made."""
    check_choice("kind", kind, KINDS)
    for name, value in (("steps", steps), ("eval_every", eval_every)):
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return {
        "schema": SCHEMA, "agent": agent, "kind": kind, "env_id": env_id,
        "preset": preset_name(config, presets), "steps": steps, "eval_every": eval_every,
        "seed": check_run_seed(seed), **settings, "device": check_device(device),
        "version": package_version(),
        "config": json.loads(json.dumps(asdict(config))),
    }  # fmt: skip


def read_record(logdir: str | Path) -> dict[str, Any] | None:
    """A logdir's ``config.json``, or None where it has none."""
    path = Path(logdir) / CONFIG_FILE
    if not path.is_file():
        return None
    saved = json.loads(path.read_text())
    if not isinstance(saved, dict):
        raise ValueError(f"{path} is not a lamp run's config.json")
    return saved


def reward_settings(record: Mapping[str, Any]) -> dict[str, Any]:
    """The reward model (and its checkpoint) a run's record names, which embedded its
    instruction: what a finetuning of it records and embeds with. Records without one are
    the built-in model's."""
    return {"reward_model": record.get("reward_model", "builtin"),
            "reward_checkpoint": record.get("reward_checkpoint")}  # fmt: skip


def recorded_reward_model(record: Mapping[str, Any], device: str = "cpu") -> RewardModel:
    """:func:`reward_settings`' model, loaded (for a finetuning or a diagnosis of the run)."""
    return load_reward_model(*reward_settings(record).values(), device=device)


def _flat(record: Mapping[str, Any]) -> dict[str, Any]:
    flat = {k: v for k, v in record.items() if k != "config" and k not in MAY_DIFFER}
    return flat | {f"config.{k}": v for k, v in record.get("config", {}).items()}


class OtherRun(ValueError):
    """The logdir holds another run than the one asked for (other settings, an older lamp's run,
    or files of no run), which this one cannot resume."""


def check_same(logdir: Path, saved: Mapping[str, Any], given: Mapping[str, Any]) -> None:
    """An :class:`OtherRun` naming every setting in which ``given`` differs from the saved
    run's."""
    if saved.get("schema") != SCHEMA:
        raise OtherRun(
            f"{logdir} holds a run of an older lamp (its config.json is not {SCHEMA}), which "
            "cannot be resumed: give this run another --logdir"
        )
    if saved.get("kind") != given.get("kind"):
        raise OtherRun(
            f"{logdir} holds a {saved.get('kind')} run, not a {given.get('kind')} one (lamp "
            f"{COMMANDS.get(saved.get('kind'), '?')} wrote it): give this run another --logdir"
        )
    ours, theirs = _flat(given), _flat(saved)

    def saved_as(key: str) -> str:  # a field this lamp has and the saved run's lamp had not
        return f"saved {theirs[key]!r}" if key in theirs else "not saved (an older lamp's run)"

    longer = isinstance(theirs.get("steps"), int) and ours.get("steps", 0) > theirs["steps"]
    differ = [f"{k}: {saved_as(k)}, given {ours.get(k)!r}"
              for k in sorted(set(ours) | set(theirs))
              if ours.get(k) != theirs.get(k) and not (k == "steps" and longer)]  # fmt: skip
    if differ:
        extend_hint = " (a larger --steps extends it only with every other setting its own)"
        raise OtherRun(
            f"{logdir} holds a run with other settings ({'; '.join(differ)}): re-run it with "
            f"its own settings{extend_hint if longer else ''}, or give another --logdir"
        )


def read_done(logdir: str | Path) -> dict[str, Any] | None:
    """What ``done.json`` says of a finished run (env steps, last evaluation), or None."""
    path = Path(logdir) / DONE_FILE
    return json.loads(path.read_text()) if path.is_file() else None


@dataclass
class RunResult:
    """What a run (started, resumed, or found finished) reports; ``agent`` is the trained
    agent, None where the run had finished before this call."""

    logdir: Path
    env_steps: int
    last_eval: dict[str, float] | None
    agent: Any = None


@dataclass
class OpenRun:
    """A held run logdir: its record, and whether an earlier attempt is to be resumed or
    had finished."""

    logdir: Path
    record: dict[str, Any]
    resumed: bool
    done: dict[str, Any] | None

    def finished(self) -> RunResult:
        """The result of the run that had finished before this call."""
        assert self.done is not None
        return RunResult(self.logdir, int(self.done["env_steps"]), self.done["last_eval"])

    def finish(self, env_steps: int, last_eval: dict[str, float] | None, agent: Any) -> RunResult:
        """Mark the run ended (``done.json``) and return its result."""
        done = {"env_steps": env_steps, "last_eval": last_eval}
        write_text(self.logdir / DONE_FILE, json.dumps(done, indent=2))
        return RunResult(self.logdir, env_steps, last_eval, agent)


def check_task(env_id: str) -> None:
    """A ValueError unless ``env_id`` is one of the downstream tasks a run trains on."""
    if env_id not in lamp_envs.TASK_ENV_IDS:
        tasks = ", ".join(lamp_envs.TASK_ENV_IDS)
        raise ValueError(f"{env_id!r} is not a lamp downstream task; valid: {tasks}")


def check_pretrain_env(env_id: str, agent: str) -> None:
    """A ValueError unless ``env_id`` is the pretraining env, the only one ``agent`` (its
    name in the message) pretrains on."""
    if env_id != lamp_envs.PRETRAIN_ENV_ID:
        raise ValueError(f"{agent} pretrains on {lamp_envs.PRETRAIN_ENV_ID} only, not {env_id!r}")


def check_pretrained(pretrained: str | Path, agent: str) -> dict[str, Any]:
    """The record of a finished pretraining of ``agent`` in the logdir ``pretrained``, or a
    clear error (a file, another agent's run, an unfinished or a task run)."""
    pretrained = Path(pretrained)
    if pretrained.is_file():
        hint = f": give {pretrained.parent}" if read_record(pretrained.parent) else ""
        raise ValueError(f"--checkpoint takes a pretraining's logdir (the folder lamp pretrain "
                         f"wrote), not the file {pretrained}{hint}")  # fmt: skip
    saved = read_record(pretrained)
    if saved is None:
        raise FileNotFoundError(f"{pretrained} holds no lamp run (no {CONFIG_FILE})")
    if saved.get("agent") != agent:
        raise ValueError(f"{pretrained} is a {saved.get('agent')} run, not a {agent} pretraining "
                         f"(finetune it with --agent {saved.get('agent')})")  # fmt: skip
    if saved.get("kind") != "pretrain":
        raise ValueError(f"{pretrained} is a {saved.get('kind')} run, not a pretraining")
    if read_done(pretrained) is None:
        raise FileNotFoundError(f"{pretrained} has no {DONE_FILE}: its pretraining did not end")
    return saved


def finetune_instruction(
    logdir: str | Path,
    env_id: str,
    instruction: str | None,
    tune_instruction: int,
    tune: Callable[[], str],
) -> str:
    """What a finetuning conditions on: ``instruction`` if given; else a resumed run's own
    choice; else, for ``tune_instruction`` > 1, ``tune()`` (the best zero-shot of the task's
    first N); else the task's first instruction."""
    earlier = read_record(logdir) if Path(logdir).is_dir() else None
    if instruction is None and earlier is not None:
        instruction = earlier.get("instruction")
    if instruction is None and tune_instruction > 1:
        instruction = tune()
        log.info(f"conditioning on {instruction!r}, the best zero-shot of {env_id}'s first "
                 f"{tune_instruction} instructions")  # fmt: skip
    return instruction or lamp_envs.instructions(env_id)[0]


@contextmanager
def open_run(logdir: str | Path, record: dict[str, Any]) -> Iterator[OpenRun]:
    """Hold ``logdir`` (one process at a time), then: a new run's record is written; an earlier
    attempt with the same settings is resumed (``resumed``) or, ended, reported (``done``);
    one with the same settings and a smaller budget is extended to this one's (:func:`extend`);
    one with other settings is refused by name (:func:`check_same`), as are files of no run,
    with an :class:`OtherRun`."""
    existed = Path(logdir).exists()
    with hold_logdir(logdir) as logdir:
        saved = read_record(logdir)
        if saved is None:
            if any(path.name != LOCK_FILE for path in logdir.iterdir()):
                raise OtherRun(f"{logdir} holds files but no {CONFIG_FILE} (not a lamp run, "
                               "or an older lamp's): give this run another --logdir")  # fmt: skip
            write_text(logdir / CONFIG_FILE, json.dumps(record, indent=2))
            try:
                yield OpenRun(logdir, record, resumed=False, done=None)
            except Exception:
                _forget_unstarted(logdir, existed)
                raise
            return
        grows = _grows_budget(saved, record)
        if grows:
            log.info(f"extending {logdir} from {saved['steps']} to {record['steps']} env steps "
                     f"({_last_evaluation(logdir)})")  # fmt: skip
            saved = extend(logdir, saved, record["steps"])
        check_same(logdir, saved, record)
        done = read_done(logdir)
        if done is None and not grows:
            log.info(f"resuming {logdir} ({_last_evaluation(logdir)})")
        yield OpenRun(logdir, saved, resumed=True, done=done)


def _last_evaluation(logdir: Path) -> str:
    rows = read_curve(logdir)
    return f"its last evaluation at env step {rows[-1]['step']}" if rows else "no evaluation yet"


def _forget_unstarted(logdir: Path, existed: bool) -> None:
    """After a new run failed before writing anything but its record (a reward model that
    will not load, say): remove the record, and the folder where this run made it, so that the
    corrected command starts afresh instead of being refused as another run's."""
    if {path.name for path in logdir.iterdir()} - {CONFIG_FILE, LOCK_FILE}:
        return
    (logdir / CONFIG_FILE).unlink(missing_ok=True)
    if not existed:
        (logdir / LOCK_FILE).unlink(missing_ok=True)
        logdir.rmdir()


def _grows_budget(saved: Mapping[str, Any], given: Mapping[str, Any]) -> bool:
    """Whether ``given`` is the saved run with a larger budget and nothing else changed."""
    if not isinstance(saved.get("steps"), int) or given["steps"] <= saved["steps"]:
        return False
    return _flat(saved | {"steps": given["steps"]}) == _flat(given)


def extend(logdir: Path, saved: Mapping[str, Any], steps: int) -> dict[str, Any]:
    """The saved run's record with its budget raised to ``steps``, written to ``config.json``,
    and its ``done.json`` removed, so that the run goes on from its last checkpoint."""
    (logdir / DONE_FILE).unlink(missing_ok=True)  # first: a kill between the two grows it again
    grown = dict(saved) | {"steps": steps}
    write_text(logdir / CONFIG_FILE, json.dumps(grown, indent=2))
    return grown


def run_once(
    logdir: str | Path, record: dict[str, Any], start: Callable[[OpenRun], RunResult]
) -> RunResult:
    """Every agent's run, started or resumed by ``start`` in the held ``logdir``
    (:func:`open_run`); a run that had finished is reported without calling it."""
    with open_run(logdir, record) as run:
        return run.finished() if run.done is not None else start(run)


class CurveLog:
    """The one writer of ``curve.csv``: one row per evaluation. Opening it to resume at
    ``resume_step`` drops the rows of evaluations past it (made after the checkpoint a killed
    run resumes from), and its ``seconds`` go on from the last row kept."""

    def __init__(self, logdir: Path, resume_step: int = 0) -> None:
        self.path = logdir / CURVE_FILE
        rows = [r for r in read_curve(logdir) if int(r["step"]) <= resume_step]
        self.offset = float(rows[-1]["seconds"]) if rows else 0.0
        self.last_step = int(rows[-1]["step"]) if rows else -1
        write_rows(self.path, CURVE_COLUMNS, rows)
        self.start = time.monotonic()

    def write(self, step: int, scores: Mapping[str, float]) -> dict[str, Any]:
        """Append the evaluation at env step ``step`` (``success_rate``, ``return`` and, where
        the env has one, ``eval_return``, else left empty); returns the row."""
        row = {"step": step, "success_rate": scores["success_rate"], "return": scores["return"],
               "eval_return": scores.get("eval_return", ""),
               "seconds": round(self.offset + time.monotonic() - self.start, 3)}  # fmt: skip
        append_rows(self.path, CURVE_COLUMNS, [row])
        self.last_step = step
        return row


def read_curve(logdir: str | Path) -> list[dict[str, str]]:
    """The rows of a run's ``curve.csv`` (none where it has none)."""
    return read_rows(Path(logdir) / CURVE_FILE)


def evaluation_at(logdir: str | Path, step: int) -> dict[str, float] | None:
    """The scores of the evaluation ``curve.csv`` holds at env step ``step``, if any (without
    ``eval_return`` where the row leaves it empty: a task's)."""
    rows = [r for r in read_curve(logdir) if int(r["step"]) == step]
    return {k: float(rows[-1][k]) for k in CURVE_COLUMNS[1:4] if rows[-1][k]} if rows else None


__all__ = [
    "CONFIG_FILE",
    "CURVE_COLUMNS",
    "CURVE_FILE",
    "DONE_FILE",
    "EVAL_EVERY",
    "SCHEMA",
    "CurveLog",
    "OpenRun",
    "OtherRun",
    "RunResult",
    "check_pretrained",
    "check_pretrain_env",
    "check_task",
    "check_same",
    "evaluation_at",
    "finetune_instruction",
    "open_run",
    "package_version",
    "preset_name",
    "read_curve",
    "read_done",
    "read_record",
    "run_once",
    "run_record",
]
