"""papers/kuo2023_eed/scripts/plan_gradient_table.py: one probe per (run, H), resumed from its file,
and a table per method that leaves out runs with too few probed states."""

import json
from pathlib import Path

from tests.reproduce.paper_scripts import load_script


def _script():
    return load_script("plan_gradient_table")


def test_resumes_and_tabulates(tmp_path, monkeypatch, capsys):
    mod = _script()
    calls = []

    def fake(run, H):
        calls.append((run, H))
        return {"run": run, "method": Path(run).parent.name, "H": H,
                "states": 5 if run.endswith("2") else 100, "descent": 0.5 + 0.1 * H / 8 + 0.01 * int(run[-1])}

    monkeypatch.setattr(mod, "probe_line", fake)
    out = tmp_path / "pg.jsonl"
    runs = [f"runs/m/seed_{i}" for i in range(3)]
    assert mod.main(runs[:1] + ["--horizons", "3", "--out", str(out)]) == 0
    assert mod.main(runs + ["--horizons", "3,8", "--out", str(out)]) == 0
    # the first (run, H) was not probed again; every other pair once
    assert calls.count(("runs/m/seed_0", 3)) == 1 and len(calls) == 6
    assert len(out.read_text().splitlines()) == 6
    text = capsys.readouterr().out
    # seed 2 (5 states) is left out of the table; medians of seeds 0 and 1
    row3 = [ln for ln in text.splitlines() if ln.startswith("| m | 3 |")][-1]  # the second run's table
    assert "0.54, 0.55" in row3 and row3.endswith("| 0.54 |")
    lines = [json.loads(s) for s in out.read_text().splitlines()]
    assert {ln["H"] for ln in lines} == {3, 8}
