#!/usr/bin/env python3
"""Fails when the user's guide or the sources cite issue numbers or dates.

A reader of the repository has no issue tracker and no calendar of its
sessions: a comment or a page says why (a criterion, a reason), and what
changed when belongs in CHANGELOG.md, dated figures in docs/performance.md.
Searched: README.md, docs/ (but docs/performance.md) and the sources
(src/ include/ server/ client/ idl/ proto/ tests/ deploy/, CMakeLists.txt).

    check_no_history.py SOURCE_DIR
"""
import os
import re
import sys

ROOTS = ["README.md", "CMakeLists.txt", "docs", "src", "include", "server", "client", "idl", "proto", "tests",
         "deploy"]
ALLOWED = {os.path.join("docs", "performance.md")}
SKIP_DIRS = {"node_modules", ".git"}
# Written so that this file does not match itself.
ISSUE = re.compile(r"\bissues?" + r"\s+#?\d+", re.IGNORECASE)
DATE = re.compile(r"\b20\d\d" + r"-[01]\d-[0-3]\d\b")


def files(source):
    for root in ROOTS:
        path = os.path.join(source, root)
        if os.path.isfile(path):
            yield root
        for directory, subdirs, names in os.walk(path):
            subdirs[:] = [d for d in subdirs if d not in SKIP_DIRS]
            for name in names:
                yield os.path.relpath(os.path.join(directory, name), source)


def main():
    source = sys.argv[1]
    hits = []
    for relative in files(source):
        if relative in ALLOWED:
            continue
        try:
            text = open(os.path.join(source, relative), encoding="utf-8").read()
        except (UnicodeDecodeError, OSError):
            continue  # images and other binary files
        for number, line in enumerate(text.splitlines(), 1):
            for pattern, what in ((ISSUE, "an issue number"), (DATE, "a date")):
                match = pattern.search(line)
                if match:
                    hits.append(f"{relative}:{number}: {what} ({match.group(0)!r}): {line.strip()[:120]}")
    for hit in hits:
        print(hit)
    print(f"{len(hits)} issue numbers or dates outside CHANGELOG.md and docs/performance.md")
    return 1 if hits else 0


if __name__ == "__main__":
    sys.exit(main())
