"""scripts/gather_runs.py and the summary's comparisons of arm variants."""

import importlib.util
import json
from pathlib import Path

import pytest

from lamp_agents.experiment.stats import comparisons, summarize

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "gather_runs.py"


def load_script():
    spec = importlib.util.spec_from_file_location("gather_runs", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def write_run(folder: Path, successes: list[float]) -> Path:
    folder.mkdir(parents=True)
    lines = ["step,success_rate,return,eval_return,seconds"]
    lines += [f"{1000 * (i + 1)},{s},{s - 10},0,{60.0 * (i + 1)}" for i, s in enumerate(successes)]
    (folder / "curve.csv").write_text("\n".join(lines) + "\n")
    return folder


def test_variants_are_compared_with_scratch_and_their_base_arm():
    arms = ["scratch", "p2e", "lamp", "lamp@fresh", "vlm@probe"]
    assert comparisons(arms) == [
        ("lamp", "scratch"), ("lamp", "p2e"), ("lamp@fresh", "scratch"), ("lamp@fresh", "lamp"),
        ("vlm@probe", "scratch"),
    ]  # fmt: skip


def test_gathered_runs_summarize_like_an_experiment(tmp_path):
    gather = load_script().gather
    runs = []
    for seed in (0, 1, 2):
        runs.append(("scratch", write_run(tmp_path / f"scratch_seed{seed}", [0.0, 0.1])))
        runs.append(("lamp@fresh", write_run(tmp_path / f"fresh_seed{seed}", [0.5, 1.0])))
    out = tmp_path / "gathered"
    assert gather(out, "LampReachTarget-v0", runs) == 6
    assert gather(out, "LampReachTarget-v0", runs) == 0  # already recorded
    summary = summarize(out, reps=50)
    assert summary["arms"]["lamp@fresh"]["iqm_success_auc"] == 0.75
    assert summary["arms"]["scratch"]["final_success_mean"] == pytest.approx(0.1)
    assert summary["probability_of_improvement"]["lamp@fresh>scratch"]["p"] == 1.0
    done = (out / "runs_done.csv").read_text().splitlines()
    assert done[1] == "scratch,LampReachTarget-v0,0,2000,120.0"
    assert json.loads((out / "summary.json").read_text())["tasks"] == ["LampReachTarget-v0"]


def test_until_compares_runs_at_a_common_budget(tmp_path):
    gather = load_script().gather
    short = write_run(tmp_path / "short_seed0", [0.2, 0.4])
    long = write_run(tmp_path / "long_seed1", [0.2, 0.4, 1.0, 1.0])
    out = tmp_path / "gathered"
    assert gather(out, "LampPickUpCup-v0", [("scratch", short), ("scratch", long)], until=2000) == 2
    results = (out / "results.csv").read_text().splitlines()
    assert [row.split(",")[3] for row in results[1:]] == ["1000", "2000", "1000", "2000"]
    done = (out / "runs_done.csv").read_text().splitlines()
    assert done[2] == "scratch,LampPickUpCup-v0,1,2000,120.0"
    fresh = write_run(tmp_path / "fresh_seed2", [])  # started, not yet evaluated: left for later
    assert gather(out, "LampPickUpCup-v0", [("scratch", fresh)]) == 0
    with pytest.raises(ValueError, match="no evaluation at or before step 500"):
        gather(tmp_path / "other", "LampPickUpCup-v0", [("scratch", long)], until=500)
