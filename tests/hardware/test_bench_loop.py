"""``eed bench loop`` runs end to end and reports what the issue asks (a smoke run, few steps)."""

import json
import subprocess
import sys

import pytest


@pytest.mark.smoke
def test_bench_loop_prints_the_documented_json():
    pytest.importorskip("eed.learning.agent")
    out = subprocess.run([sys.executable, "-m", "eed.cli", "bench", "loop", "--steps", "60",
                          "--warm-samples", "3", "--json"], capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    doc = json.loads(out.stdout.strip().splitlines()[-1])
    for key in ("median_ms", "p99_ms", "deadline_misses", "steps", "stages"):
        assert key in doc
    assert doc["steps"] == 60
    assert 0.0 < doc["median_ms"] <= doc["p99_ms"] <= doc["max_ms"]
    assert 0 <= doc["deadline_misses"] <= 60
    assert any(s.startswith("ahead_pmpc") for s in doc["stages"])
    assert doc["models"] == ["DS", "SS"] and doc["planned_steps"] > 0
    assert doc["threads"]["OPENBLAS_NUM_THREADS"] == "1"


@pytest.mark.smoke
def test_bench_loop_can_send_the_command_before_the_plan():
    """--send-before-plan: the command leaves before the ahead pMPC, so the read -> command time is
    shorter than the whole cycle, which still contains the plan."""
    pytest.importorskip("eed.learning.agent")
    out = subprocess.run([sys.executable, "-m", "eed.cli", "bench", "loop", "--steps", "60",
                          "--warm-samples", "3", "--json", "--send-before-plan"],
                         capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    doc = json.loads(out.stdout.strip().splitlines()[-1])
    assert doc["steps"] == 60 and doc["order"].startswith("command sent before")
    assert doc["planned_steps"] > 0 and doc["stage_ms"]["plan"]["median"] >= 0.0
    assert doc["median_ms"] < doc["stage_ms"]["cycle"]["median"]
    assert doc["realtime"] is None
