"""Checks that would catch a broken manual: README.md stays a manual of at most 400 lines that
starts with the two commands, every relative link in README.md, ARCHITECTURE.md and
docs/results/*.md points at a file or folder in the tree, every docs/results page is reachable
from the README and names a command that produced it. Standard library only (no build needed).
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
RESULTS = ROOT / "docs" / "results"
MAX_README_LINES = 400

# [text](target) and ![alt](target), with an optional "title"; text may span lines.
_LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_FENCE = re.compile(r"^```.*?^```", re.S | re.M)
_CODE_SPAN = re.compile(r"`[^`\n]*`")
# A command as the pages write it: in a code span or block, one of the tools that makes figures.
_COMMAND = re.compile(r"uw-recon|python|cargo (run|bench|test|build)|\.ci/run|scripts/|benches/")


def _prose(text: str) -> str:
    """The text without code blocks and code spans (links are never inside code)."""
    return _CODE_SPAN.sub("", _FENCE.sub("", text))


def relative_links(md: Path) -> list[str]:
    """The relative link targets of a Markdown file, without #fragments (external links and
    same-page anchors left out)."""
    out = []
    for target in _LINK.findall(_prose(md.read_text(encoding="utf-8"))):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I) or target.startswith("#"):
            continue
        out.append(target.split("#", 1)[0])
    return out


def broken_links(md: Path) -> list[str]:
    """`file: target` for each relative link of `md` that names nothing in the tree."""
    return [
        f"{md.relative_to(ROOT)}: {t}" for t in relative_links(md) if not (md.parent / t).exists()
    ]


def _documents() -> list[Path]:
    return [README, ROOT / "ARCHITECTURE.md", *sorted(RESULTS.glob("*.md"))]


def test_readme_is_at_most_400_lines() -> None:
    # Property: the README is a manual of at most 400 lines; the measured history lives in
    # docs/results/. Tolerance: none.
    n = len(README.read_text(encoding="utf-8").splitlines())
    assert n <= MAX_README_LINES, f"README.md has {n} lines (at most {MAX_README_LINES})"


def test_readme_starts_with_the_two_commands() -> None:
    # Property: the first code block's first two commands are the demo and the test command,
    # and both scripts exist and are executable.
    block = _FENCE.search(README.read_text(encoding="utf-8"))
    assert block is not None, "README.md has no code block"
    lines = [ln.split("#", 1)[0].strip() for ln in block.group(0).splitlines()[1:-1]]
    commands = [ln for ln in lines if ln]
    assert commands[:2] == ["./scripts/demo.sh", "./scripts/test.sh"], commands[:2]
    for script in ("scripts/demo.sh", "scripts/test.sh"):
        p = ROOT / script
        assert p.is_file() and p.stat().st_mode & 0o111, f"{script} missing or not executable"


def test_every_relative_link_points_at_a_file() -> None:
    # Property: no relative link or image in the README, ARCHITECTURE.md or the results pages
    # is broken (a moved page or picture fails here). Tolerance: none.
    broken = [b for md in _documents() for b in broken_links(md)]
    assert not broken, "broken links:\n" + "\n".join(broken)


def test_link_check_sees_a_broken_link(tmp_path: Path) -> None:
    # Property: the checker itself finds a missing target, in prose and across a line break,
    # and ignores links inside code, external links and anchors (so the test above can fail).
    md = tmp_path / "x.md"
    (tmp_path / "there.png").write_bytes(b"")
    md.write_text(
        "![a\nb](there.png) [ok](there.png#top) [gone](missing/page.md)\n"
        "`[code](nowhere.md)` [web](https://example.org/x) [anchor](#limits)\n"
        "```\n[block](nowhere2.md)\n```\n",
        encoding="utf-8",
    )
    assert relative_links(md) == ["there.png", "there.png", "missing/page.md"]
    assert [t for t in relative_links(md) if not (tmp_path / t).exists()] == ["missing/page.md"]


def test_results_pages_are_dated_reachable_and_name_their_commands() -> None:
    # Property: every docs/results page is named YYYY-MM-DD-topic.md, is reachable from the
    # README through links, and names at least one command in code (where its figures came from).
    pages = sorted(RESULTS.glob("*.md"))
    assert pages, "docs/results/ has no pages"
    seen: set[Path] = set()
    todo = [README.resolve()]
    while todo:
        md = todo.pop()
        if md in seen or md.suffix != ".md" or not md.is_file():
            continue
        seen.add(md)
        todo += [(md.parent / t).resolve() for t in relative_links(md)]
    for page in pages:
        name = page.relative_to(ROOT)
        assert re.fullmatch(r"\d{4}-\d{2}-\d{2}-[a-z0-9-]+\.md", page.name), f"{name}: not dated"
        assert page.resolve() in seen, f"{name}: no link leads to it from README.md"
        code = " ".join(_CODE_SPAN.findall(page.read_text(encoding="utf-8")))
        code += " ".join(_FENCE.findall(page.read_text(encoding="utf-8")))
        assert _COMMAND.search(code), f"{name}: names no command that produced its figures"


def test_readme_cites_no_private_path() -> None:
    # Property: the README points users only at what a clone has (no ../shared/ paths).
    text = README.read_text(encoding="utf-8")
    assert "../shared" not in text and "/work/" not in text
