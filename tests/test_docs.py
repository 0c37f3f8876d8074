"""The user-facing docs: no project history in them, and every relative link points at a file that exists.

README and docs speak to users: no issue numbers, commit hashes or development history (git keeps that).
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", ROOT / "CONTRIBUTING.md", *sorted((ROOT / "docs").glob("*.md"))]

HISTORY = re.compile(r"issue [0-9]+|commit [0-9a-f]{7}|this round", re.IGNORECASE)
#: ``](target)`` or ``](target "title")`` of a markdown link or image
LINK = re.compile(r"\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
FENCE = re.compile(r"^\s*(```|~~~)")


def _lines(path: Path) -> list[str]:
    return path.read_text(encoding="utf-8").splitlines()


def test_the_docs_are_found() -> None:
    missing = [str(p.relative_to(ROOT)) for p in DOCS if not p.is_file()]
    assert not missing, f"missing: {missing}"
    assert len(DOCS) > 5


def test_no_issue_numbers_commit_hashes_or_rounds() -> None:
    hits = [
        f"{path.relative_to(ROOT)}:{n}: {m.group(0)!r} in: {line.strip()}"
        for path in DOCS
        for n, line in enumerate(_lines(path), start=1)
        for m in HISTORY.finditer(line)
    ]
    assert not hits, "project history in the user docs (git keeps it):\n" + "\n".join(hits)


def relative_links(path: Path) -> list[tuple[int, str]]:
    """(line number, target) of every relative link outside fenced code blocks."""
    out: list[tuple[int, str]] = []
    in_code = False
    for n, line in enumerate(_lines(path), start=1):
        if FENCE.match(line):
            in_code = not in_code
            continue
        if in_code:
            continue
        for m in LINK.finditer(line):
            target = m.group(1)
            if re.match(r"(?i)(https?|mailto):", target) or target.startswith("#"):
                continue
            out.append((n, target))
    return out


def test_relative_links_point_at_files_that_exist() -> None:
    broken = [
        f"{path.relative_to(ROOT)}:{n}: {target}"
        for path in DOCS
        for n, target in relative_links(path)
        if not (path.parent / target.split("#", 1)[0]).exists()
    ]
    assert not broken, "links to files that do not exist:\n" + "\n".join(broken)


def test_the_link_checker_sees_links() -> None:
    # the checker itself: the README links the docs, an image and CONTRIBUTING.md
    targets = {t for _, t in relative_links(ROOT / "README.md")}
    assert {"CONTRIBUTING.md", "docs/architecture.md", "docs/img/ui.png"} <= targets
    assert not any(t.startswith(("http", "#")) for t in targets)
