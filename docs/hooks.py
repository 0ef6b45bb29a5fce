"""mkdocs hooks of the documentation site (``hooks:`` in mkdocs.yml): results tables rendered
from their files, and the Sphinx roles of the docstrings shown as plain code."""

from __future__ import annotations

import re
from typing import Any

from lamp_agents.experiment.report import on_page_markdown  # noqa: F401  (a hook)

ROLE = re.compile(r":(?:py:)?(?:mod|class|func|meth|data|attr|exc|obj):<code>(~?)([^<]*)</code>")


def _plain(match: re.Match[str]) -> str:
    name = match[2].rsplit(".", 1)[-1] if match[1] else match[2]  # ~a.b.C shows as C
    return f"<code>{name}</code>"


def on_page_content(html: str, **_: Any) -> str:
    """``:class:`~a.b.C``` in a docstring reaches the page as ``:class:<code>~a.b.C</code>``."""
    return ROLE.sub(_plain, html)
