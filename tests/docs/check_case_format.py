#!/usr/bin/env python3
"""Fails when a field of a message of ccr.proto is not documented in
docs/case-format.md.

The rule (stated at the top of docs/case-format.md): every message has a
section whose heading is its name in backticks (## `Segment`), and a field
is documented when a table row in that section has the field's name in
backticks as its first cell (| `length_mm` | ...). A name merely mentioned
in prose does not count: a table row is where a reader looks a field up.

    check_case_format.py PROTO DOC
"""
import re
import sys


def proto_messages(text):
    """{message name: [field names]} of every (nested) message."""
    text = re.sub(r"//[^\n]*", "", text)
    messages = {}
    stack = []  # (kind, name) of the open blocks
    for token in re.finditer(r"\b(message|enum|service|oneof)\s+(\w+)\s*\{|\{|\}|([^;{}]+);", text):
        if token.group(1):
            stack.append((token.group(1), token.group(2)))
            if token.group(1) == "message":
                messages.setdefault(token.group(2), [])
        elif token.group(0) == "{":
            stack.append(("block", ""))
        elif token.group(0) == "}":
            if stack:
                stack.pop()
        else:
            statement = token.group(3).strip()
            owner = next((name for kind, name in reversed(stack) if kind == "message"), None)
            inner = stack[-1][0] if stack else None
            if owner is None or inner not in ("message", "oneof"):
                continue
            field = re.match(r"(?:optional\s+|repeated\s+)?(?:map\s*<[^>]*>|[\w.]+)\s+(\w+)\s*=\s*\d+", statement)
            if field:
                messages[owner].append(field.group(1))
    return messages


def doc_sections(text):
    """{message name: set of field names in the section's table rows}."""
    sections = {}
    current = None
    for line in text.splitlines():
        heading = re.match(r"#{2,4}\s+`(\w+)`\s*$", line)
        if heading:
            current = sections.setdefault(heading.group(1), set())
            continue
        if re.match(r"#{1,4}\s", line):
            current = None
            continue
        row = re.match(r"\|\s*`(\w+)`\s*\|", line)
        if row and current is not None:
            current.add(row.group(1))
    return sections


def main():
    proto_path, doc_path = sys.argv[1], sys.argv[2]
    proto_text = open(proto_path, encoding="utf-8").read()
    # The check must see a field added without a row: add one to a copy.
    probe = proto_text.replace("message Segment {", "message Segment {\n  double undocumented_probe_mm = 99;", 1)
    if "undocumented_probe_mm" not in proto_messages(probe).get("Segment", []):
        print("the parser did not see a field added to Segment; the check is broken")
        return 1
    messages = proto_messages(proto_text)
    sections = doc_sections(open(doc_path, encoding="utf-8").read())
    if len(messages) < 10:
        print(f"{proto_path}: only {len(messages)} messages parsed; the parser is broken")
        return 1
    missing = []
    for message, fields in messages.items():
        if message not in sections:
            missing.append(f"message {message}: no section headed `{message}`")
            continue
        for field in fields:
            if field not in sections[message]:
                missing.append(f"{message}.{field}: no table row in the section `{message}`")
    for line in missing:
        print(f"{doc_path}: {line}")
    fields = sum(len(f) for f in messages.values())
    print(f"{len(messages)} messages, {fields} fields; {len(missing)} undocumented")
    return 1 if missing else 0


if __name__ == "__main__":
    sys.exit(main())
