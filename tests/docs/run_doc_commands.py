#!/usr/bin/env python3
"""Runs the fenced commands of README.md and docs/*.md that are marked
runnable, on the built tree, each within a time bound; fails on any that
exits non-zero or runs out of time.

A block is runnable when its opening fence is exactly ```sh runnable, or
```sh runnable timeout=SECONDS for one that needs longer than the default
(120 s). The rest (commands that install, need root on the host, or start a
server for a person to use) are examples a reader runs by hand.

Each block runs as written, with bash -euo pipefail, in a directory that
looks like the repository's root (the sources' top-level entries
linked in, build/ linked to the build tree), one directory a page, so that
a page's blocks run in order on the files its earlier blocks wrote (as a
reader following it does); inside a network namespace of
its own with only a loopback interface: its servers' ports (50051, 9464,
8080, DDS) cannot meet another test's or a person's, and whatever it leaves
running is stopped when it ends (its process group is killed).

    run_doc_commands.py --source DIR --build DIR --work DIR [--list]
"""
import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import time

FENCE = re.compile(r"^```sh runnable(?: timeout=(\d+))?\s*$")
DEFAULT_TIMEOUT_S = 120


def blocks(path):
    """(first line number, timeout, text) of every runnable block of `path`."""
    found = []
    lines = open(path, encoding="utf-8").read().splitlines()
    i = 0
    while i < len(lines):
        match = FENCE.match(lines[i])
        if match:
            start = i + 1
            j = start
            while j < len(lines) and not lines[j].startswith("```"):
                j += 1
            found.append((start + 1, int(match.group(1) or DEFAULT_TIMEOUT_S), "\n".join(lines[start:j]) + "\n"))
            i = j
        i += 1
    return found


def namespace_prefix():
    """The command that puts a block into a network namespace of its own."""
    for prefix in (["unshare", "-n"], ["unshare", "-rn"]):
        probe = subprocess.run(prefix + ["ip", "link", "set", "lo", "up"], capture_output=True)
        if probe.returncode == 0:
            return prefix
    return None


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--source", required=True)
    parser.add_argument("--build", required=True)
    parser.add_argument("--work", required=True)
    parser.add_argument("--list", action="store_true")
    args = parser.parse_args()
    source = os.path.abspath(args.source)
    files = [os.path.join(source, "README.md")]
    docs = os.path.join(source, "docs")
    files += sorted(os.path.join(docs, f) for f in os.listdir(docs) if f.endswith(".md"))
    todo = [(os.path.relpath(f, source), line, timeout, text) for f in files for line, timeout, text in blocks(f)]
    if args.list:
        for name, line, timeout, text in todo:
            print(f"--- {name}:{line} (timeout {timeout} s)\n{text}")
        return 0
    if not todo:
        print("no runnable blocks found: the marker or the search is broken")
        return 1
    prefix = namespace_prefix()
    if prefix is None:
        print("cannot make a network namespace (unshare -n); the blocks would share the host's ports")
        return 77
    shutil.rmtree(args.work, ignore_errors=True)
    failures = []
    for index, (name, line, timeout, text) in enumerate(todo):
        where = os.path.join(args.work, name.replace("/", "_"))
        if not os.path.isdir(where):
            os.makedirs(where)
            for entry in os.listdir(source):
                if entry not in ("build", ".git"):
                    os.symlink(os.path.join(source, entry), os.path.join(where, entry))
            os.symlink(os.path.abspath(args.build), os.path.join(where, "build"))
        script = os.path.join(where, f"block-{line}.sh")
        with open(script, "w", encoding="utf-8") as f:
            f.write(text)
        command = prefix + ["bash", "-c", 'ip link set lo up && exec bash -euo pipefail "$0"', script]
        started = time.monotonic()
        with open(os.path.join(where, f"output-{line}.txt"), "wb") as out:
            process = subprocess.Popen(command, cwd=where, stdout=out, stderr=subprocess.STDOUT,
                                       stdin=subprocess.DEVNULL, start_new_session=True)
            try:
                status = process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                status = f"timeout after {timeout} s"
            finally:
                try:  # whatever the block left running in the background
                    os.killpg(process.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                process.wait()
        elapsed = time.monotonic() - started
        output = open(os.path.join(where, f"output-{line}.txt"), encoding="utf-8", errors="replace").read()
        verdict = "ok" if status == 0 else f"FAILED ({status})"
        print(f"{name}:{line}: {verdict}, {elapsed:.1f} s")
        if status != 0:
            failures.append(f"{name}:{line}")
            print("  block:\n" + "".join(f"    {l}\n" for l in text.splitlines()))
            print("  output (last 40 lines):\n" + "".join(f"    {l}\n" for l in output.splitlines()[-40:]))
    print(f"{len(todo)} runnable blocks, {len(failures)} failed" + (": " + ", ".join(failures) if failures else ""))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
