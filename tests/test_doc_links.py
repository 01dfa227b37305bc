"""The user-facing documents: every relative link leads to a file of the repository (and its
anchor to a heading there), and no text speaks of the project's issue numbers."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", ROOT / "results" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
USER_TEXT = [*DOCS, ROOT / "scenarios.yaml", *sorted((ROOT / "examples").glob("*.py"))]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
MENTION = re.compile(r"\b(results/README\.md|README\.md|docs/[\w.-]+\.md)(#[\w-]+)?")
"""A document named in a comment or in prose, with an optional anchor."""


def slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    lines = path.read_text().splitlines()
    return {slug(ln.lstrip("#")) for ln in lines if re.match(r"#{1,6} ", ln)}


def _check(target: str, base: Path) -> str | None:
    """Why ``target`` (relative to the folder ``base``) does not resolve, or None."""
    name, _, anchor = target.partition("#")
    path = (base / name).resolve() if name else None
    if path is not None and not path.exists():
        return "no such file"
    if anchor and (path is None or path.suffix == ".md") and anchor not in anchors(path or base):
        return f"no heading #{anchor}"
    return None


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_link_resolves(doc):
    bad = []
    for target in LINK.findall(doc.read_text()):
        if re.match(r"[a-z]+:", target):  # http(s), mailto: not checked offline
            continue
        base = doc if target.startswith("#") else doc.parent
        why = _check(target, base)
        if why:
            bad.append(f"{target}: {why}")
    assert not bad, bad


def test_documents_named_in_comments_exist():
    bad = []
    for path in (ROOT / "scenarios.yaml", *sorted((ROOT / "examples").glob("*.py"))):
        for name, anchor in MENTION.findall(path.read_text()):
            why = _check(name + anchor, ROOT)
            if why:
                bad.append(f"{path.name}: {name}{anchor}: {why}")
    assert not bad, bad


def test_no_issue_numbers_in_user_facing_text():
    found = []
    for path in USER_TEXT:
        for k, line in enumerate(path.read_text().splitlines(), 1):
            if re.search(r"\bissues? \d+|\bissues?/\d+", line, re.IGNORECASE):
                found.append(f"{path.relative_to(ROOT)}:{k}: {line.strip()}")
    assert not found, found


def test_slug_as_github_makes_it():
    assert slug("A realistic control loop") == "a-realistic-control-loop"
    assert slug("The same four tests in SUMO (`perl-sumo paper --plant sumo`)") == (
        "the-same-four-tests-in-sumo-perl-sumo-paper---plant-sumo"
    )
