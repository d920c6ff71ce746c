"""The README stays what a user reads in five minutes, and no link in the docs points nowhere.

Issue 18, item 3: the README opens with ``make run`` and ``make test``, stays short, and
every page of ``docs/`` is linked from it and from ``docs/architecture.md``; every relative
link of ``README.md`` and ``docs/*.md`` (anchors included) names a file, and a heading, that
exists.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
DOCS = REPO / "docs"
PAGES = sorted(DOCS.glob("*.md"))
#: The README's length limit (its target is about 150 lines).
README_MAX_LINES = 200

_FENCE = re.compile(r"^(```|~~~)")
_INLINE_CODE = re.compile(r"`+[^`]*`+")
#: ``[text](target)`` and ``![alt](target)``; the target ends at a space (a title follows) or ``)``.
_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
#: ``[label]: target`` reference definitions.
_REF = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s|$)")
_SCHEME = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")
_SHELLS = {"sh", "bash", "shell", "console", "zsh"}


def _prose_lines(text: str, *, drop_code: bool = True) -> list[str]:
    """The lines outside fenced code blocks, inline code removed (a link in code is no link)."""
    lines, fenced = [], False
    for line in text.splitlines():
        if _FENCE.match(line.strip()):
            fenced = not fenced
            continue
        if not fenced:
            lines.append(_INLINE_CODE.sub("", line) if drop_code else line)
    return lines


def links(text: str) -> list[str]:
    """Every link target of a markdown text, in order (inline links, images, definitions)."""
    found: list[str] = []
    for line in _prose_lines(text):
        found.extend(_LINK.findall(line))
        ref = _REF.match(line)
        if ref:
            found.append(ref.group(1))
    return found


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*_]|<[^>]+>", "", heading.strip().lower())
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)  # a link in a heading keeps its text
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """The anchors of a markdown file's headings (repeated headings get ``-1``, ``-2``, ...)."""
    seen: dict[str, int] = {}
    out: set[str] = set()
    for line in _prose_lines(path.read_text(encoding="utf-8"), drop_code=False):
        match = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not match:
            continue
        base = slug(match.group(1))
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return out


def broken_links(path: Path) -> list[str]:
    """The relative links of ``path`` whose file (or heading) does not exist, with the reason."""
    bad: list[str] = []
    for target in links(path.read_text(encoding="utf-8")):
        if _SCHEME.match(target) or target.startswith("//"):
            continue  # http(s), mailto: not checked here (no network)
        file_part, _, anchor = target.partition("#")
        dest = (path.parent / file_part).resolve() if file_part else path
        if not dest.exists():
            bad.append(f"{target}: no file {dest}")
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            bad.append(f"{target}: no heading #{anchor} in {dest.name}")
    return bad


def shell_commands(text: str) -> list[str]:
    """The commands of the fenced shell blocks, in order (comments and blank lines dropped)."""
    commands: list[str] = []
    lang: str | None = None
    for line in text.splitlines():
        fence = _FENCE.match(line.strip())
        if fence:
            lang = None if lang is not None else line.strip()[3:].strip().lower()
            continue
        if lang in _SHELLS:
            command = line.split(" #", 1)[0].strip()
            if command and not command.startswith("#"):
                commands.append(re.sub(r"\s+", " ", command))
    return commands


@pytest.mark.parametrize("path", [README, *PAGES], ids=lambda p: p.relative_to(REPO).as_posix())
def test_every_relative_link_resolves(path: Path) -> None:
    assert broken_links(path) == []


def test_the_checker_finds_a_broken_link(tmp_path: Path) -> None:
    (tmp_path / "there.md").write_text("# A heading, with `code`\n", encoding="utf-8")
    page = tmp_path / "page.md"
    page.write_text(
        "[ok](there.md) [ok](there.md#a-heading-with-code) ![img](missing.png)\n"
        "[gone](nowhere.md) [no heading](there.md#other) [web](https://example.org/x.md)\n"
        "`[in code](nowhere.md)`\n```md\n[fenced](nowhere.md)\n```\n[ref]: also-missing.md\n",
        encoding="utf-8",
    )
    bad = broken_links(page)
    want = ["missing.png", "nowhere.md", "there.md#other", "also-missing.md"]
    assert [b.split(":")[0] for b in bad] == want


def test_the_readme_is_short() -> None:
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) < README_MAX_LINES, f"README.md has {len(lines)} lines; move details into docs/"


def test_the_readme_opens_with_make_run_and_make_test() -> None:
    text = README.read_text(encoding="utf-8")
    first_fence = next(line.strip() for line in text.splitlines() if _FENCE.match(line.strip()))
    assert first_fence[3:].strip().lower() in _SHELLS, "the README's first code block is not the shell one"
    assert shell_commands(text)[:2] == ["make run", "make test"]


def test_make_run_and_make_test_are_targets_of_the_makefile() -> None:
    makefile = (REPO / "Makefile").read_text(encoding="utf-8")
    for target in ("run", "test"):
        assert re.search(rf"^{target}:", makefile, re.M), target


def test_every_docs_page_is_linked_from_the_readme_and_the_architecture() -> None:
    readme = {(REPO / t.partition("#")[0]).resolve() for t in links(README.read_text(encoding="utf-8"))}
    arch_path = DOCS / "architecture.md"
    arch = {(DOCS / t.partition("#")[0]).resolve() for t in links(arch_path.read_text(encoding="utf-8"))}
    assert len(PAGES) >= 10  # the pages the README's details moved into
    for page in PAGES:
        assert page.resolve() in readme, f"README.md does not link {page.name}"
        if page != arch_path:
            assert page.resolve() in arch, f"docs/architecture.md does not link {page.name}"
