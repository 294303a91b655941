"""``eed reproduce --executor ray`` on a real local Ray instance (issue 9: sweeps scale out on an
existing engine). Runs where the ``ray`` extra is installed, as in CI (``.ci/run`` asks
``scripts/test.sh`` for it); elsewhere it skips, saying how to install it."""

from __future__ import annotations

import csv
import importlib.util
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                                reason="Ray is not installed (pip install -e '.[ray]')")

EED = "import sys; from eed.cli import main; sys.exit(main())"


def _reproduce(out, timeout=600):
    cmd = [sys.executable, "-c", EED, "reproduce", "fig7", "--executor", "ray", "--attempts", "2",
           "--samples", "10", "--checkpoints", "10", "--variants", "nopmpc", "--workers", "2",
           "--out", str(out)]
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0")
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)


def test_a_small_sweep_runs_on_a_local_ray_instance_and_is_not_rerun(tmp_path):
    out = tmp_path / "fig7"
    first = _reproduce(out)
    assert first.returncode == 0, first.stderr[-3000:]
    assert "Started a local Ray instance" in first.stderr  # the attempts went to Ray, not a local pool
    assert "[eed reproduce] fig7: attempts 2/2: nopmpc/seed_" in first.stderr  # progress as they finish
    with open(out / "fig7.csv") as f:
        rows = list(csv.DictReader(f))
    assert sorted((r["variant"], r["seed"], r["finished"]) for r in rows) == [("nopmpc", "0", "True"),
                                                                             ("nopmpc", "1", "True")]
    summaries = [out / "runs" / "nopmpc" / f"seed_{k}" / "summary.json" for k in (0, 1)]
    stamps = [s.stat().st_mtime_ns for s in summaries]
    # resumable: a second run finds both attempts finished and does not learn them again
    second = _reproduce(out)
    assert second.returncode == 0, second.stderr[-3000:]
    assert [s.stat().st_mtime_ns for s in summaries] == stamps
