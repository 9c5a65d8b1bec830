"""
The docs: every relative link resolves, and the user docs carry no project history.

* every ``[text](target)`` of ``README.md`` and ``docs/*.md`` that is not a URL names a
  file of the repository, and its ``#anchor``, if any, a heading of that file (GitHub's
  anchors: lower case, punctuation dropped, spaces to hyphens);
* the README is a front page (at most 250 lines);
* the user docs name no issue and no commit: the history is ``CHANGELOG.rst``'s.

(The parameter tables of ``docs/nodes.md`` are checked against the declarations by
``test/ros/test_params.py``.)
"""
from __future__ import annotations

import glob
import os
import re

import pytest

from helpers import REPO

PAGES = [os.path.join(REPO, "README.md")] + sorted(glob.glob(os.path.join(REPO, "docs", "*.md")))
LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)|!\[[^\]]*\]\(([^)\s]+)\)")
COMMIT = re.compile(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}\b")


def prose(path: str) -> str:
    """Return the page without its fenced code blocks and inline code."""
    text = open(path, encoding="utf-8").read()
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    return re.sub(r"`[^`\n]*`", "", text)


def anchors(path: str) -> set:
    """Return the anchor (as GitHub makes it) of every heading of a Markdown file."""
    text = re.sub(r"```.*?```", "", open(path, encoding="utf-8").read(), flags=re.S)
    out = set()
    for heading in re.findall(r"^#{1,6} (.+)$", text, flags=re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")
        out.add(slug)
    return out


def links(path: str):
    text = open(path, encoding="utf-8").read()
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    for m in LINK.finditer(text):
        target = m.group(1) or m.group(2)
        if not re.match(r"[a-z]+:", target):
            yield target


@pytest.mark.parametrize("page", PAGES, ids=lambda p: os.path.relpath(p, REPO))
def test_every_relative_link_resolves(page):
    for target in links(page):
        file, _, anchor = target.partition("#")
        dest = os.path.normpath(os.path.join(os.path.dirname(page), file)) if file else page
        assert os.path.exists(dest), f"{os.path.relpath(page, REPO)}: no file {target}"
        assert os.path.realpath(dest).startswith(REPO), f"{target} leaves the repository"
        if anchor:
            assert dest.endswith(".md"), target
            assert anchor in anchors(dest), f"{os.path.relpath(page, REPO)}: no heading #{anchor}"


def test_the_readme_is_a_front_page():
    with open(PAGES[0], encoding="utf-8") as fh:
        assert len(fh.read().splitlines()) <= 250
    for page in PAGES[1:]:
        assert f"docs/{os.path.basename(page)}" in open(PAGES[0], encoding="utf-8").read(), page


@pytest.mark.parametrize("page", PAGES, ids=lambda p: os.path.relpath(p, REPO))
def test_the_user_docs_carry_no_project_history(page):
    text = prose(page)
    assert not re.findall(r"\b[Ii]ssue\s*#?\d+", text), page
    assert not re.findall(r"#\d{1,4}\b", text), page
    assert not COMMIT.findall(text), (page, COMMIT.findall(text)[:5])
