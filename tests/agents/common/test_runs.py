"""The run record and its checks (lamp_agents.common.runs), without running an agent."""

from __future__ import annotations

import json

import pytest

from lamp_agents.common.runs import OtherRun, open_run, run_once, run_record
from lamp_agents.feature_sac.config import PRESETS, get_config


def record(**settings):
    budget = {"env_id": "LampReachTarget-v0", "steps": 40, "eval_every": 20, "seed": 0,
              "device": "cpu"} | settings  # fmt: skip
    return run_record("feature-sac", "scratch", get_config("tiny"), PRESETS, **budget)


@pytest.mark.parametrize(
    ("setting", "message"),
    [({"seed": -1}, "seed"), ({"seed": 1.5}, "seed"), ({"device": "gpu"}, "not a torch device"),
     ({"steps": 0}, "steps must be a positive integer")],
)  # fmt: skip
def test_a_bad_seed_device_or_budget_is_refused_in_the_record(setting, message) -> None:
    with pytest.raises(ValueError, match=message):
        record(**setting)


def test_run_once_starts_a_new_run_and_reports_a_finished_one(tmp_path) -> None:
    calls = []

    def start(run):
        calls.append(run.resumed)
        return run.finish(40, {"success_rate": 1.0}, agent="trained")

    first = run_once(tmp_path / "run", record(), start)
    again = run_once(tmp_path / "run", record(), start)
    assert calls == [False]  # the finished run is not started again
    assert (first.agent, again.agent) == ("trained", None)
    assert again.env_steps == 40 and again.last_eval == {"success_rate": 1.0}


def test_a_field_the_saved_run_lacks_is_named_as_an_older_lamps(tmp_path) -> None:
    with open_run(tmp_path / "run", record()):
        pass
    path = tmp_path / "run" / "config.json"
    saved = json.loads(path.read_text())
    del saved["config"]["finetune_critic"]  # as a run saved before the field existed
    path.write_text(json.dumps(saved))
    with pytest.raises(OtherRun) as refusal, open_run(tmp_path / "run", record()):
        pass
    assert "config.finetune_critic: not saved (an older lamp's run), given 'fresh'" in str(
        refusal.value
    )
