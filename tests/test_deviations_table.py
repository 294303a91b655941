"""The deviations table (papers/kuo2023_eed/deviations.md) and the code agree: every ``# Deviation:
ID`` comment names a row of the table, row ids are unique, and every file a row points at exists."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TABLE = ROOT / "papers" / "kuo2023_eed" / "deviations.md"


def _rows() -> list[tuple[str, str]]:
    rows = []
    for line in TABLE.read_text().splitlines():
        m = re.match(r"^\| ([A-Z]\d+) \| [^|]+ \| (.+?) \|", line)
        if m:
            rows.append((m.group(1), m.group(2)))
    return rows


def test_row_ids_are_unique():
    ids = [r[0] for r in _rows()]
    assert len(ids) > 30
    assert sorted({i for i in ids if ids.count(i) > 1}) == []


def test_every_deviation_comment_in_the_code_has_a_row():
    ids = {r[0] for r in _rows()}
    cited = {}
    for folder in ("eed", "hardware", "viz"):
        for f in (ROOT / folder).rglob("*.py"):
            for m in re.finditer(r"Deviation: ([A-Z]\d+)", f.read_text()):
                cited.setdefault(m.group(1), f.relative_to(ROOT).as_posix())
    assert len(cited) > 10
    assert {k: v for k, v in cited.items() if k not in ids} == {}


def test_every_file_a_row_points_at_exists():
    missing = []
    for rid, where in _rows():
        for path in re.findall(r"`([\w./-]+\.(?:py|md))(?:::[\w.]+)?`", where):
            if not (ROOT / path).exists():
                missing.append((rid, path))
    assert missing == []
