"""scripts/portable.sh and eed.reproduce.portable: the floating point of an AVX2 machine on any CPU."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed.reproduce.portable import NUMBA_CPU_NAME, portable_env, without_avx512

ROOT = Path(__file__).resolve().parents[2]
NAMES = ["avx2", "fma", "avx512f", "avx512vl", "avx512bw", "evex512", "avx10.1-512", "sse4.2", "avxvnni",
         "bmi2", "avx512-vp2intersect"]


@given(st.lists(st.tuples(st.sampled_from("+-"), st.sampled_from(NAMES)), max_size=12))
def test_without_avx512_turns_off_exactly_the_avx512_features(feats):
    text = ",".join(s + n for s, n in feats)
    out = [f for f in without_avx512(text).split(",") if f]
    assert [f[1:] for f in out] == [n for _, n in feats]          # the same features, in order
    for (sign, name), f in zip(feats, out):
        is_512 = name.startswith("avx512") or name in ("evex512", "avx10.1-512")
        # an independent reading of the rule: AVX-512-like off, the rest as given
        assert f == ("-" + name if is_512 else sign + name)


def test_without_avx512_rejects_a_feature_without_a_sign():
    with pytest.raises(ValueError, match="starts with"):
        without_avx512("+avx2,avx512f")


def test_portable_env_names_the_cpu_and_keeps_the_host_features_without_avx512():
    env = portable_env("+avx2,+fma,+avx512f,-sse4a")
    assert env["NUMBA_CPU_NAME"] == NUMBA_CPU_NAME == "znver3"
    assert env["NUMBA_CPU_FEATURES"] == "+avx2,+fma,-avx512f,-sse4a"
    assert "X86_V4" in env["NPY_DISABLE_CPU_FEATURES"].split()


def test_the_script_runs_a_command_with_avx512_off_in_numpy_and_numba(tmp_path):
    """Whatever the CPU: NumPy reports no AVX-512 dispatch and numba compiles for znver3 without it."""
    probe = ("import numpy\n"
             "from numpy._core._multiarray_umath import __cpu_features__ as f\n"
             "from numba.core import config\n"
             "print(f.get('X86_V4'), f.get('AVX512_ICL'), config.CPU_NAME,"
             " any(x.startswith('+avx512') for x in (config.CPU_FEATURES or '').split(',')),"
             " bool(config.CPU_FEATURES))\n")
    # the interpreter that runs the suite, in whatever environment (not only the repository's .venv)
    out = subprocess.run(["bash", str(ROOT / "scripts" / "portable.sh"), "python", "-c", probe],
                         capture_output=True, text=True, timeout=120,
                         env={"PATH": "/usr/bin:/bin", "NUMBA_CACHE_DIR": str(tmp_path), "HOME": str(tmp_path),
                              "EED_PYTHON": sys.executable})
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "False", "znver3", "False", "True"]
