"""The README and the documentation pages: every file they link exists (a figure named but never
committed shows as a broken image), the README stays short, and its results table is the one
its data renders."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from lamp_agents.experiment.stats import summary_table

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"\]\(([^)\s]+)\)")  # [text](target) and ![alt](target)
PAGES = sorted((ROOT / "docs").rglob("*.md"))


def local_targets(markdown: str) -> list[str]:
    """Link targets that name a path in the repository: not a URL, not an in-page anchor."""
    targets = [match.group(1).split("#")[0] for match in LINK.finditer(markdown)]
    return [t for t in targets if t and "://" not in t and not t.startswith("mailto:")]


def test_local_targets_finds_paths_and_skips_urls_and_anchors():
    text = "![a](docs/x.png) [b](#use) [c](https://example.org/y.png) [d](examples/e.py#L3)"
    assert local_targets(text) == ["docs/x.png", "examples/e.py"]


def test_every_file_the_readme_links_exists():
    targets = local_targets((ROOT / "README.md").read_text())
    assert any(t.endswith(".png") for t in targets)  # the README shows figures
    missing = [t for t in targets if not (ROOT / t).exists()]
    assert not missing, f"README.md links files that are not in the repository: {missing}"


@pytest.mark.parametrize("page", PAGES, ids=[str(p.relative_to(ROOT)) for p in PAGES])
def test_every_file_a_docs_page_links_exists(page):
    missing = [t for t in local_targets(page.read_text()) if not (page.parent / t).exists()]
    assert not missing, f"{page.relative_to(ROOT)} links files that do not exist: {missing}"


def test_the_docs_have_pages_for_every_part():
    names = {str(p.relative_to(ROOT / "docs")) for p in PAGES}
    assert {"index.md", "envs.md", "rewards.md", "experiment.md", "cli.md", "development.md",
            "agents/feature-sac.md", "agents/mwm.md", "agents/sb3.md",
            "results/index.md"} <= names  # fmt: skip


def test_the_readme_is_short_and_names_no_machine():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    assert not re.search(r"AVX|AMX|EPYC|2-core|lent", text)


def test_the_readmes_results_table_is_the_grasp_grids_summary():
    summary = json.loads((ROOT / "docs/results/grasp_experiment_10k/summary.json").read_text())
    arms = summary_table(summary).split("\n\n")[0]
    assert arms in (ROOT / "README.md").read_text()
