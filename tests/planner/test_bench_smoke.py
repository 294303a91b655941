"""Smoke tier: ``eed bench pmpc`` runs end to end at toy sizes and prints the documented JSON keys
(timings are not asserted here: speed targets are read from the benchmark, never from unit tests)."""

import argparse
import json

import pytest

from eed.bench import pmpc as bench


@pytest.mark.smoke
def test_bench_pmpc_prints_the_documented_json(fast_kernels, capsys):
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    args = parser.parse_args(["--json", "--no-reexec", "--M=8", "--N=300", "--repeats=10", "--plans=2",
                              "--sweep-M=4,8", "--refit-N=400", "--sample-sizes=200,400"])
    assert bench.run(args) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [r["state"] for r in doc["results"]] == ["energy", "tde2", "standard"]
    assert [r["D"] for r in doc["results"]] == [9, 13, 16]
    for row in doc["results"]:
        for key in ("U", "M", "H", "iteration_us", "plan_ms", "evaluations", "numpy_iteration_us", "speedup"):
            assert key in row
        assert row["iteration_us"] > 0 and row["numpy_iteration_us"] > 0 and row["evaluations"] >= 1
        assert abs(row["speedup"] - row["numpy_iteration_us"] / row["iteration_us"]) < 1e-9
    assert set(doc["samples"]) == {"200", "400"}
    assert doc["refit_s"]["N"] == 400 and doc["refit_s"]["cold"] > 0
    assert [r["M"] for r in doc["M_sweep"]] == [4, 8]


@pytest.mark.slow   # ~15 s: numba compiles the timing loop once per stage function (not cacheable)
@pytest.mark.smoke
def test_bench_pmpc_profile_prints_the_stage_split(fast_kernels, capsys):
    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    args = parser.parse_args(["--json", "--no-reexec", "--profile", "--quick", "--M=8", "--N=300"])
    assert bench.run(args) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [r["D"] for r in doc["profile"]] == [9, 13, 16]
    for row in doc["profile"]:
        stages = row["stages_per_step_us"]
        assert len(stages) == 15 and all(v > 0 for v in stages.values())
        assert set(row["groups_per_evaluation_us"]) == {"M^2 D", "M^2", "M D", "M D^2", "D^2 M", "D^2"}
        total = sum(row["groups_per_evaluation_us"].values())
        assert abs(total + row["remainder_us"] - row["kernel_us"]) < 1e-6 * row["kernel_us"]
        assert row["kernel_us"] > 0 and row["python_call_us"] > 0
    assert set(doc["layouts_us"]) == {str(D) for D in range(8, 18)}


def test_saved_model_cases_start_like_the_ahead_scheme(tmp_path):
    """``--model-files``: a saved TransitionModel is loaded and started from p(x_1) = f_M(N(x, 0), u)."""
    import numpy as np
    from tests.model.helpers import fitted_transition
    model = fitted_transition(D=3, U=2, M=6, seed=3)
    path = tmp_path / "m.npz"
    np.savez(path, **model.to_dict())
    cases, starts = bench._saved_model_cases([str(path)], 3, np.random.default_rng(0))
    (loaded, loss), (mu1, S1, U_seq) = cases[0], starts[0]
    assert (loaded.D, loaded.U, loss.D, loss.H) == (3, 2, 3, 3) and U_seq.shape == (3, 2)
    z = np.concatenate([mu1, U_seq[0]])
    assert np.all(np.isfinite(z)) and np.all(U_seq == U_seq[0])
    assert np.min(np.linalg.eigvalsh(S1)) > 0                   # the one-step prediction's covariance
    assert np.allclose(loaded.arrays.Omega, model.arrays.Omega)
