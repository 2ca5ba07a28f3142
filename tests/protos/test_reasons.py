"""The reason tags: every one the code raises or counts is in REASONS, and PROTOCOL.md's table
is REASONS, row for row."""
import glob
import os
import re

from protos.messages import REASONS

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")
CODE = ("actor", "common", "learner", "protos", "serving", "doomfleet", "doomfleet_client")


def tags_in_code() -> set:
    tags = set()
    for folder in CODE:
        for path in glob.glob(os.path.join(ROOT, folder, "**", "*.py"), recursive=True):
            text = open(path).read()
            tags |= set(re.findall(r'ProtocolError\(\s*"([a-z_]+)"', text))
            tags |= set(re.findall(r'\brejected\(\s*"([a-z_]+)"', text))
    return tags


def test_every_tag_the_code_uses_is_listed():
    missing = tags_in_code() - set(REASONS)
    assert not missing, f"reason tags used but not in protos/messages.py REASONS: {sorted(missing)}"


def test_every_listed_tag_is_used():
    unused = set(REASONS) - tags_in_code()
    assert not unused, f"REASONS lists tags nothing raises: {sorted(unused)}"


def test_the_document_table_is_the_reasons_table():
    text = open(os.path.join(ROOT, "protos", "PROTOCOL.md")).read()
    table = text[text.index("## Reason tags"):]
    table = table[:table.index("\n## ", 5)]
    rows = re.findall(r"^\| `([a-z_]+)` \| (.+) \| (.+) \|$", table, re.M)
    assert [(t, c, w) for t, c, w in rows] == [(t, c, w) for t, (c, w) in REASONS.items()]
