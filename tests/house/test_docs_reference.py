"""The docs and the code speak of the project (topics and versions, e.g. v0.6), never of the work periods or the
tracker items that produced it: no Markdown, Python or shell file names a numbered work session or issue. The
history lives in docs/CHANGELOG.md, by version. Result files under results/archive/ are records as measured and
are not read."""

from __future__ import annotations

import os
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SKIP_TOP = {".venv", ".git", "runs", "data", "logs", "tmp", ".run"}
SKIP_UNDER = ("results/archive",)
SUFFIXES = {".md", ".py", ".sh"}
# The word, an optional plural, then a number after a space, "#" or "-"; not "zenoh sessions" or a path such as
# runs/escape_s16 (no word boundary before the name there). Examples: the first test below (this file is not read).
WORK_ITEM = re.compile(r"\b(?:session|issue)s?(?:\s+#?|-|#)?\d", re.IGNORECASE)


def _files() -> list[Path]:
    out = []
    for root, dirs, names in os.walk(REPO):
        rel = Path(root).relative_to(REPO)
        dirs[:] = [d for d in dirs if not (rel == Path(".") and d in SKIP_TOP)
                   and (rel / d).as_posix() not in SKIP_UNDER and d != "__pycache__"]
        out += [Path(root) / n for n in names if Path(n).suffix in SUFFIXES or n == "Makefile"]
    return sorted(p for p in out if p != Path(__file__).resolve())


def test_the_pattern_catches_what_it_is_meant_to() -> None:
    for text in ("Session 10: levers", "(session 16)", "Sessions 7-8", "the session-8 recipe", "issue 14 item 2",
                 "Issue 14.1", "issue #5"):
        assert WORK_ITEM.search(text), text
    for text in ("real zenoh sessions", "ZenohSessionConfig", "an issue with the data", "runs/escape_s16/",
                 "results/archive/escape_rules/", "v0.6"):
        assert not WORK_ITEM.search(text), text


def test_no_doc_or_code_file_names_a_work_session_or_an_issue_number() -> None:
    hits = []
    for path in _files():
        for n, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            m = WORK_ITEM.search(line)
            if m:
                hits.append(f"{path.relative_to(REPO)}:{n}: {line.strip()[:100]}")
    assert not hits, "name the topic or the version instead:\n" + "\n".join(hits)
