"""The paper path and its kept options behave exactly as recorded (``tests/learning/golden_runs.py``).

The committed runs in ``tests/data/golden`` were recorded before the learning package was
restructured; every step's phase, support leg, state, control, source and actuator commands must
come out bit for bit the same. The runs are repeated in a process with the floating point of
``scripts/portable.sh``, which makes AVX-512 and AVX2 machines compute alike; a machine whose
floating point still differs (``numerics_fingerprint``) cannot repeat them, and the test says so.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.learning.golden_runs import KEYS, RUNS

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "data" / "golden"


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    out = tmp_path_factory.mktemp("golden")
    # one BLAS thread, as the recording (and scripts/test.sh): threads change the order of the sums
    env = {**os.environ, "EED_PYTHON": sys.executable, "PYTHONPATH": str(ROOT),
           "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    done = subprocess.run(["bash", str(ROOT / "scripts" / "portable.sh"), sys.executable, "-m",
                           "tests.learning.golden_runs", str(out)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    recorded = (GOLDEN / "FINGERPRINT").read_text().strip()
    here = (out / "FINGERPRINT").read_text().strip()
    if here != recorded:
        pytest.skip(f"this CPU's floating point (fingerprint {here}) differs from the recording "
                    f"machine's ({recorded}) even under scripts/portable.sh: the runs cannot repeat "
                    "bit for bit here")
    return out


def test_every_golden_run_is_committed():
    assert sorted(p.stem for p in GOLDEN.glob("*.npz")) == sorted(RUNS)


@pytest.mark.parametrize("name", sorted(RUNS))
def test_run_repeats_bit_for_bit(fresh, name):
    want, got = np.load(GOLDEN / f"{name}.npz"), np.load(fresh / f"{name}.npz")
    assert len(want["trial"]) > 200
    for key in KEYS:
        a, b = want[key], got[key]
        assert a.shape == b.shape, f"{name}: {key} has {b.shape} steps, recorded {a.shape}"
        bad = np.flatnonzero(~np.all((a == b) | (np.isnan(a) & np.isnan(b)) if a.dtype.kind == "f"
                                     else a == b, axis=tuple(range(1, a.ndim))))
        assert bad.size == 0, (f"{name}: {key} differs first at step {bad[0]} (trial "
                               f"{want['trial'][bad[0]]}): {b[bad[0]]} != recorded {a[bad[0]]}")
