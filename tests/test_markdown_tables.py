"""Every markdown table of the docs has, in each row, as many cells as its header: a bare ``|`` in a
cell's text (``|c|``, ``m|g|h``) splits the cell and shifts the row when rendered (escape it: ``\\|``)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted([ROOT / "README.md", *(ROOT / "papers").rglob("*.md"), *(ROOT / "tutorials").glob("*.md"),
               *(ROOT / "hardware").glob("*.md")])
RULE = re.compile(r"^\|(\s*:?-+:?\s*\|)+\s*$")


def cells(line: str) -> int:
    return len(re.findall(r"(?<!\\)\|", line))


def bad_rows(text: str) -> list[tuple[int, int, int]]:
    """(line number, cells, header cells) of each row whose count differs from its table's header."""
    lines, bad, header = text.split("\n"), [], None
    for i, line in enumerate(lines):
        if line.startswith("|") and i + 1 < len(lines) and RULE.match(lines[i + 1]):
            header = cells(line)
        elif line.startswith("|") and header is not None and not RULE.match(line):
            if cells(line) != header:
                bad.append((i + 1, cells(line), header))
        elif not line.startswith("|"):
            header = None
    return bad


def test_the_check_sees_a_bare_bar():
    table = "| a | b |\n|---|---|\n| m|g|h | 1 |\n| m\\|g\\|h | 1 |\n"
    assert bad_rows(table) == [(3, 5, 3)]


@pytest.mark.parametrize("path", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_table_row_has_its_header_s_cells(path):
    assert bad_rows(path.read_text()) == []
