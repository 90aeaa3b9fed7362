"""Every link into a heading of the docs (``file.md#anchor`` or ``#anchor``) names a heading
that exists, as GitHub renders its anchors (so a renamed section cannot leave a dead link)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", ROOT / "examples" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\]\(([^)\s#]*)#([^)\s]+)\)")


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens.

    >>> slug("165 seeds at `none`: the count that was to decide")
    '165-seeds-at-none-the-count-that-was-to-decide'
    >>> slug("6.7 A simulator beside the rig")
    '67-a-simulator-beside-the-rig'
    """
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    """The anchors of a page's headings (outside code blocks; a repeated one gets -1, -2)."""
    out: set[str] = set()
    seen: dict[str, int] = {}
    fenced = False
    for line in page.read_text().split("\n"):
        if line.startswith("```"):
            fenced = not fenced
            continue
        m = None if fenced else re.match(r"#{1,6} (.*)", line)
        if m:
            s = slug(m.group(1))
            n = seen.get(s, 0)
            out.add(s if n == 0 else f"{s}-{n}")
            seen[s] = n + 1
    return out


def test_the_slug_of_a_repeated_heading_is_numbered(tmp_path):
    page = tmp_path / "p.md"
    page.write_text("# A\n## Set-up\n```\n# not a heading\n```\n## Set-up\n")
    assert anchors(page) == {"a", "set-up", "set-up-1"}


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_link_to_a_heading_finds_it(page):
    dead = []
    for target, anchor in LINK.findall(page.read_text()):
        where = page if not target else (page.parent / target).resolve()
        if where.suffix != ".md":
            continue  # a link into a file that is not a page (an HTML report)
        if not where.is_file() or anchor not in anchors(where):
            dead.append(f"{target}#{anchor}")
    assert not dead, f"{page.name} links to headings that do not exist: {dead}"
