"""papers/kuo2023_eed/scripts/latency_focus.py: the five-method latency figure read from the sweeps' CSVs."""

import csv
from pathlib import Path

import pytest

from tests.reproduce.paper_scripts import load_script

FIELDS = ["variant", "seed", "success_at_120s", "source_at_120s", "success_at_480s", "source_at_480s",
          "command_latency_ms"]


def _script():
    return load_script("latency_focus")


def _csv(path: Path, rows: list[dict]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in FIELDS})
    return path


def test_cells_count_each_seed_once_and_only_what_learns_nothing_stands_in(tmp_path):
    focus = _script()
    # derived from each method's config: only No pMPC and u* + predictor fit no model
    assert [focus.learns(m) for m, _ in focus.FOCUS] == [False, False, True, True, True]
    short = _csv(tmp_path / "latency-120" / "latency.csv", [
        {"variant": "nopmpc-d15", "seed": 0, "success_at_120s": "False", "command_latency_ms": 15},
        {"variant": "nopmpc-d15", "seed": 1, "success_at_120s": "True", "command_latency_ms": 15},
        {"variant": "ours-d5", "seed": 0, "success_at_120s": "True", "command_latency_ms": 5},
        {"variant": "ours-pred-d15", "seed": 0, "success_at_120s": "True", "command_latency_ms": 15}])
    long = _csv(tmp_path / "latency" / "latency.csv", [
        # seed 0 of ours-d5 again (a 480 s run's models after 120 s): the 120 s run counts, not this
        {"variant": "ours-d5", "seed": 0, "success_at_120s": "False", "success_at_480s": "False",
         "command_latency_ms": 5},
        {"variant": "ours-d5", "seed": 1, "success_at_120s": "True", "success_at_480s": "", "command_latency_ms": 5},
        {"variant": "lframe-lswe-d25", "seed": 3, "success_at_120s": "True", "success_at_480s": "False",
         "command_latency_ms": 25}])
    cells = focus.read_cells([short, long])
    assert cells[("ours", 5.0, 120.0)] == {0: (True, "latency-120"), 1: (True, "latency")}
    assert cells[("ours", 5.0, 480.0)] == {0: (False, "latency")}  # seed 1 has no value at 480 s
    assert cells[("nopmpc", 15.0, 480.0)] == {0: (False, "latency-120, 120 s"), 1: (True, "latency-120, 120 s")}
    assert ("lframe-lswe", 25.0, 480.0) in cells and ("ours", 5.0, 0.0) not in cells
    assert not any(m == "ours-pred" for m, _, _ in cells)  # not one of the five
    rows = {(r["method"], r["latency_ms"], r["samples_s"]): r for r in focus.table(cells)}
    assert (rows[("nopmpc", 15.0, 480.0)]["walks"], rows[("nopmpc", 15.0, 480.0)]["seeds"]) == (1, 2)
    assert rows[("standard-pmpc", 0.0, 120.0)]["seeds"] == 0
    text = focus.markdown(list(rows.values()))
    assert "1/2 = 50 % [9, 91] †" in text and "† learns nothing" in text
    assert text.count("†") == 2  # the cell and its footnote, in the 480 s table only


def test_main_writes_the_figure_and_refuses_bad_input(tmp_path):
    focus = _script()
    good = _csv(tmp_path / "a" / "latency.csv", [
        {"variant": "lframe-lswe-d25", "seed": s, "success_at_120s": str(s % 2 == 0), "success_at_480s": "True",
         "command_latency_ms": 25} for s in range(10)])
    assert focus.main([str(good), "--out", str(tmp_path / "out")]) == 0
    assert all((tmp_path / "out" / f"latency_focus.{ext}").stat().st_size > 0 for ext in ("png", "csv", "md"))
    assert "5/10 = 50 %" in (tmp_path / "out" / "latency_focus.md").read_text()
    with pytest.raises(SystemExit):
        focus.main([str(tmp_path / "missing.csv"), "--out", str(tmp_path / "out")])
    bad = _csv(tmp_path / "b" / "latency.csv", [{"variant": "ours-d5", "seed": 0, "success_at_120s": "maybe"}])
    with pytest.raises(ValueError, match="not a success flag"):
        focus.read_cells([bad])
