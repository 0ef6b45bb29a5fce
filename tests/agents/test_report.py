"""Results pages' tables rendered from result files (``lamp_agents.experiment.report``): a folder
of run logdirs, CSV files, text, and the mkdocs hook."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from lamp_agents.common.files import append_rows
from lamp_agents.common.runs import CURVE_COLUMNS, CURVE_FILE
from lamp_agents.experiment.report import main, on_page_markdown, render

# Two settings of one field, two seeds each: final success 0.25 / 0.75 and 0.0 / 0.5.
FINALS = {(3e-4, 0): 0.25, (3e-4, 1): 0.75, (1e-3, 0): 0.0, (1e-3, 1): 0.5}


def write_runs(folder: Path) -> None:
    """Run logdirs as feature-SAC writes them: config.json and curve.csv."""
    for (lr, seed), final in FINALS.items():
        run = folder / f"lr{lr}_seed{seed}"
        run.mkdir(parents=True)
        saved = {"agent": "feature-sac", "env_id": "LampPickUpCup-v0", "seed": seed,
                 "config": {"learning_rate": lr, "batch_size": 256}}  # fmt: skip
        (run / "config.json").write_text(json.dumps(saved))
        curve = [{"step": 1000, "success_rate": 0.1, "return": -20.25, "eval_return": 0.0,
                  "seconds": 1.0},
                 {"step": 2000, "success_rate": final, "return": 12.5 + seed, "eval_return": 0.0,
                  "seconds": 2.0}]  # fmt: skip
        append_rows(run / CURVE_FILE, CURVE_COLUMNS, curve)


def test_a_folder_of_runs_gives_a_row_per_run_and_a_row_per_setting(tmp_path):
    write_runs(tmp_path)
    page = render(tmp_path)
    header = [cell.strip() for cell in page.splitlines()[2].split("|")[1:-1]]
    assert header[:3] == ["run", "learning_rate", "seed"]  # only the settings that differ
    assert "batch_size" not in page and "env_id" not in page
    assert "| lr0.0003_seed1 | 0.0003 | 1 | 0.10 (-20.2) | 0.75 (13.5) |" in page
    # Per setting over its seeds: mean final success, its interval, min–max.
    assert "| 0.0003 | 2 | 0.50 [0.25, 0.75] | 0.25–0.75 |" in page
    assert "| 0.001 | 2 | 0.25 [0.00, 0.50] | 0.00–0.50 |" in page


def test_a_long_csv_is_pivoted_and_text_is_a_code_block(tmp_path):
    rows = [{"agent": a, "step": s, "return": r} for a, s, r in
            [("dv3", 600, -47.91181), ("mwm", 600, -40.9), ("dv3", 1200, -59.4)]]  # fmt: skip
    append_rows(tmp_path / "returns.csv", ("agent", "step", "return"), rows)
    page = render(tmp_path / "returns.csv")
    assert "| step | dv3 | mwm |" in page
    assert "| 600 | -47.91 | -40.9 |" in page and "| 1200 | -59.4 | – |" in page
    (tmp_path / "out.txt").write_text("variant  9.5 cm\n")
    assert render(tmp_path / "out.txt") == "```text\nvariant  9.5 cm\n```\n"


def test_the_hook_replaces_directives_relative_to_the_page(tmp_path):
    write_runs(tmp_path / "study")
    page = tmp_path / "study.md"
    source = "# Study\n\n<!-- lamp-report study runs -->\n\nAfter.\n"
    out = on_page_markdown(source, SimpleNamespace(file=SimpleNamespace(abs_src_path=page)))
    assert out.startswith("# Study\n\nGreedy success rate") and out.endswith("\nAfter.\n")
    assert "| 0.001 | 2 | 0.25 [0.00, 0.50] | 0.00–0.50 |" in out
    # Indented (inside a collapsed block), the tables are indented alike; fenced, left alone.
    block = '??? info "Runs"\n\n    <!-- lamp-report study -->\n'
    out = on_page_markdown(block, SimpleNamespace(file=SimpleNamespace(abs_src_path=page)))
    assert "\n    | 0.001 | 2 | 0.25 [0.00, 0.50] | 0.00–0.50 |\n" in out
    fenced = "```text\n<!-- lamp-report nowhere -->\n```\n"
    assert (
        on_page_markdown(fenced, SimpleNamespace(file=SimpleNamespace(abs_src_path=page))) == fenced
    )


def test_missing_or_unrenderable_paths_are_refused(tmp_path, capsys):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        render(tmp_path / "nothing")
    with pytest.raises(FileNotFoundError, match="holds no results"):
        render(tmp_path)
    write_runs(tmp_path / "runs")
    assert main([str(tmp_path / "runs"), "--only", "runs"]) == 0
    assert "| lr0.001_seed0 |" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_info:  # the command line: a usage error, no traceback
        main([str(tmp_path / "nothing")])
    assert exit_info.value.code == 2 and "does not exist" in capsys.readouterr().err
