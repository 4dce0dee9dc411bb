"""The README and docs/: short enough to read, every link resolves, and they speak of the product."""
import re
import unicodedata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\]\(([^)\s]+)\)")


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    s = heading.strip().lower()
    s = "".join(c for c in s if c in " -_" or unicodedata.category(c)[0] in "LN")
    return s.replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)
    return {_slug(m.group(1)) for m in re.finditer(r"^#+\s+(.*)$", text, re.M)}


def test_the_readme_is_short_and_starts_with_the_two_commands():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 400
    blocks = re.findall(r"```\n(.*?)```", text, re.S)
    assert blocks[0].strip() == "bash .ci/setup && .venv/bin/skinviz render hand -o hand.png"
    assert blocks[1].strip() == "bash .ci/setup && .venv/bin/python -m pytest"
    for doc in ("cli", "app", "algorithm", "formats", "performance"):
        assert f"(docs/{doc}.md)" in text


def test_ci_runs_the_readmes_test_command():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    command = re.findall(r"```\n(.*?)```", text, re.S)[1].strip()
    assert command in (ROOT / ".ci" / "run").read_text(encoding="utf-8")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_link_resolves(page):
    text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)
    for target in LINK.findall(text):
        if re.match(r"[a-z]+:", target):
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        assert dest.exists(), f"{page.name}: link to a missing file {target}"
        if anchor and dest.suffix == ".md":
            assert anchor in _anchors(dest), f"{page.name}: link to a missing heading {target}"


DIARY = [
    (re.compile(r"\bissues? #?\d+", re.I), "an issue number"),
    (re.compile(r"\b20\d\d-\d\d-\d\d\b"), "a date"),
    (re.compile(r"tried and left out|this session|the session before|last session", re.I), "a work log"),
]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_the_pages_speak_of_the_product(page):
    text = page.read_text(encoding="utf-8")
    for pat, what in DIARY:
        m = pat.search(text)
        assert m is None, f"{page.name} has {what}: {m.group(0)!r}"


def test_the_code_speaks_of_the_product():
    pat = re.compile(r"\bissues? #?\d+|tried and left out", re.I)
    kinds = {".py", ".c", ".h", ".glsl", ".toml", ".json", ".md", ".j2", ".html"}
    found = []
    for folder in ("skinviz", "widgets", "tests", "data"):
        for f in (ROOT / folder).rglob("*"):
            if f.suffix in kinds and f != Path(__file__):
                for n, line in enumerate(f.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
                    if pat.search(line):
                        found.append(f"{f.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not found, "\n".join(found)
