"""Checks the documents' relative links: every one in README.md, CHANGELOG.md and docs/**/*.md
must name an existing file, and an #anchor into a .md file one of its headings (GitHub's
slugs). Links inside code blocks and absolute URLs are skipped.

    python docs/check_links.py          # exit status 1 and a line per broken link
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"```.*?```", re.S)


def slug(heading: str) -> str:
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def anchors(md: Path) -> set[str]:
    text = FENCE.sub("", md.read_text(encoding="utf-8"))
    return {slug(line.lstrip("#")) for line in text.splitlines() if line.startswith("#")}


def broken_links(root: Path = ROOT) -> list[str]:
    files = [root / "README.md", root / "CHANGELOG.md", *sorted((root / "docs").rglob("*.md"))]
    problems = []
    for f in files:
        if not f.is_file():
            continue
        for target in LINK.findall(FENCE.sub("", f.read_text(encoding="utf-8"))):
            if re.match(r"[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
                continue
            path, _, fragment = target.partition("#")
            dest = (f.parent / path).resolve() if path else f
            where = f.relative_to(root)
            if not dest.is_file():
                problems.append(f"{where}: {target}: no such file")
            elif fragment and dest.suffix == ".md" and fragment not in anchors(dest):
                problems.append(f"{where}: {target}: no such heading in {dest.name}")
    return problems


if __name__ == "__main__":
    found = broken_links()
    for line in found:
        print(line)
    print(f"{len(found)} broken links")
    sys.exit(1 if found else 0)
