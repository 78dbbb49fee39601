"""docs/method.md's map from run.py to the loss cites code by line: every cited line still holds
the name cited beside it, so the map cannot drift from the code unnoticed."""

import re
from pathlib import Path

ROOT = Path(__file__).parents[1]
# "`name` (line N)" or "(`name`, line N)", each read against the last file named before it.
CITE = re.compile(r"`([\w.]+)`\s*\(line (\d+)\)|\(`([\w.]+)`, line (\d+)\)")
FILE = re.compile(r"`((?:src/offzero|envs|experiments)/[\w/]+\.py)")


def citations(text: str):
    for item in re.split(r"\n(?=\d+\. )", text):
        for match in CITE.finditer(item):
            files = FILE.findall(item[: match.start()])
            if files:
                name = match.group(1) or match.group(3)
                yield files[-1], name, int(match.group(2) or match.group(4))


def test_method_md_line_citations_hold():
    found = list(citations((ROOT / "docs" / "method.md").read_text()))
    assert len(found) >= 5, found  # the search, the greedy path, its extension, the targets, the replay
    for path, name, line in found:
        text = (ROOT / path).read_text().splitlines()[line - 1]
        assert name.split(".")[-1] in text, f"docs/method.md cites {path}:{line} for {name}: {text!r}"
