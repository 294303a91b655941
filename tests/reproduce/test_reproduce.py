"""eed reproduce: executors (local pool, Ray through a fake), resumable sweeps, checkpoint logic,
Table II arithmetic, and a real quick attempt analysed into Figs. 6 and 8."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from eed.learning.config import LearnConfig
from eed.reproduce import add_arguments, experiments as ex, figures, pipeline, tables
from eed.reproduce.executors import LocalExecutor, RayExecutor, make_executor


def parse(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_arguments(p)
    return p.parse_args(list(argv))


# --- executors ----------------------------------------------------------------------------------------


def test_local_pool_keeps_order_and_reports_failures():
    out = LocalExecutor(workers=2).map(math.sqrt, [(4.0,), (-1.0,), (9.0,)])
    assert [o["ok"] for o in out] == [True, False, True]
    assert out[0]["value"] == 2.0 and out[2]["value"] == 3.0
    assert "ValueError" in out[1]["error"]


def test_executor_arguments_are_checked():
    with pytest.raises(ValueError, match="workers"):
        LocalExecutor(workers=0)
    with pytest.raises(ValueError, match="local or ray"):
        make_executor("dask")


class FakeRay:
    """The small part of Ray's API the executor uses. A task runs when it is submitted; ``wait``
    hands back the pending reference that finishes first by ``durations`` (the order of a real
    cluster, where a short task overtakes a long one), and the fake counts the tasks in flight."""

    class Ref:
        def __init__(self, value, finish):
            self.value, self.finish = value, finish

    def __init__(self, durations=None):
        self.inits, self.submitted, self.options = [], 0, []
        self.durations = list(durations or [])
        self.in_flight = self.most_in_flight = 0
        self.clock = 0.0
        self.order = []

    def init(self, address=None, ignore_reinit_error=False):
        self.inits.append(address)

    def remote(self, fn):
        fake = self

        class Task:
            def options(self, **kw):
                fake.options.append(kw)
                return self

            def remote(self, *args):
                duration = fake.durations[fake.submitted] if fake.durations else 1.0
                fake.submitted += 1
                fake.in_flight += 1
                fake.most_in_flight = max(fake.most_in_flight, fake.in_flight)
                return FakeRay.Ref(fn(*args), fake.clock + duration)

        return Task()

    def wait(self, refs, num_returns=1):
        first = min(refs, key=lambda r: r.finish)
        self.clock = first.finish
        self.in_flight -= 1
        return [first], [r for r in refs if r is not first]

    def get(self, ref):
        self.order.append(ref.value.get("value"))
        return ref.value


def test_ray_executor_through_a_fake_cluster():
    fake = FakeRay()
    ex_ = RayExecutor("10.0.0.1:6379", workers=2, ray_module=fake)
    out = ex_.map(math.sqrt, [(16.0,), (-4.0,), (1.0,)])
    assert [o.get("value") for o in out] == [4.0, None, 1.0]
    assert not out[1]["ok"] and "ValueError" in out[1]["error"]
    assert fake.inits == ["10.0.0.1:6379"] and fake.submitted == 3
    assert fake.options[0] == {"num_cpus": 1.0}
    assert fake.most_in_flight == 2


def test_ray_executor_starts_a_task_as_soon_as_one_finishes():
    # task 0 is long: with 2 in flight, tasks 2 and 3 run beside it on the second slot, and the
    # outcomes still come back in the order of the arguments
    fake = FakeRay(durations=[10.0, 1.0, 1.0, 1.0])
    out = RayExecutor(None, workers=2, ray_module=fake).map(math.sqrt, [(0.0,), (1.0,), (4.0,), (9.0,)])
    assert [o["value"] for o in out] == [0.0, 1.0, 2.0, 3.0]
    assert fake.order == [1.0, 2.0, 3.0, 0.0] and fake.most_in_flight == 2
    seen = []
    RayExecutor(None, workers=2, ray_module=FakeRay(durations=[10.0, 1.0, 1.0, 1.0])).map(
        math.sqrt, [(0.0,), (1.0,), (4.0,), (9.0,)], on_done=lambda i, o: seen.append(i))
    assert seen == [1, 2, 3, 0]
    assert fake.clock == 10.0   # not 10 + 1: no wait for the whole first pair


def test_ray_executor_reports_a_lost_task_and_keeps_the_others():
    class LostFirst(FakeRay):
        def get(self, ref):
            if ref.value.get("value") == 4.0:
                raise RuntimeError("worker died")
            return super().get(ref)

    out = RayExecutor(None, workers=1, ray_module=LostFirst()).map(math.sqrt, [(16.0,), (9.0,)])
    assert not out[0]["ok"] and "worker died" in out[0]["error"]
    assert out[1] == {"ok": True, "value": 3.0}


def test_ray_missing_is_a_clear_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError, installed or not
    from eed.reproduce import run
    rc = run(parse("fig9", "--executor", "ray", "--address", "x:1", "--out", str(tmp_path), "--attempts", "1"))
    assert rc == 2
    assert "pip install" in capsys.readouterr().err


# --- checkpoints ----------------------------------------------------------------------------------------


def test_checkpoint_trial_and_trial_outcomes():
    metrics = [{"samples_s": 10.0, "success": False, "reason": "fall"},
               {"samples_s": 25.0, "success": True, "reason": "target"},
               {"samples_s": 30.0, "success": False, "reason": "fall"},
               {"samples_s": 5.0, "success": False, "reason": "budget"}]
    assert ex.cumulative_samples(metrics) == [10.0, 35.0, 65.0, 70.0]
    assert [ex.checkpoint_trial(metrics, d) for d in (5, 10, 11, 35, 66, 71)] == [0, 0, 1, 1, 3, None]
    # the trial after the one reaching d: 5 s -> trial 1 (target), 20 s -> trial 2 (fall),
    # 40 s -> trial 3 (cut by the budget: no outcome), 70 s -> none
    assert [figures.trial_outcome_after(metrics, d) for d in (5, 20, 40, 70)] == [True, False, None, None]


@given(st.lists(st.floats(0.0, 60.0), min_size=1, max_size=12), st.floats(0.01, 400.0))
def test_checkpoint_trial_is_the_first_to_reach_d(durations, d):
    metrics = [{"samples_s": s} for s in durations]
    cum = ex.cumulative_samples(metrics)
    k = ex.checkpoint_trial(metrics, d)
    if k is None:
        assert cum[-1] < d
    else:
        assert cum[k] >= d - 1e-9
        assert k == 0 or cum[k - 1] < d - 1e-9


def test_attempts_are_seed_major_and_set_the_variant():
    atts = ex.attempts(ex.FIG7, Path("R"), 2, 120.0)
    assert [(a.variant, a.seed) for a in atts] == [("ours", 0), ("nopmpc", 0), ("standard-pmpc", 0),
                                                   ("ours", 1), ("nopmpc", 1), ("standard-pmpc", 1)]
    assert [a.config.control_space for a in atts[:3]] == ["state-aware", "none", "full"]
    assert atts[4].run_dir == str(Path("R/nopmpc/seed_1")) and atts[4].config.samples_s == 120.0
    # the same config as `eed learn --control-space none --seed 1 --samples 120`
    assert atts[4].config == LearnConfig(control_space="none", seed=1, samples_s=120.0)
    f10 = ex.attempts(ex.FIG10, Path("R"), 1, 480.0)
    assert [a.config.speed for a in f10] == ["0.3", "0.7", "alternating"]
    assert {a.config.target_distance for a in f10} == {30.0}
    with pytest.raises(ValueError, match="attempts"):
        ex.attempts(ex.FIG7, Path("R"), 0, 120.0)


# --- resumable sweep with fake learning ----------------------------------------------------------------

CALLS = []


def fake_learn(run_dir: str, config_json: str) -> dict:
    """Writes a finished run: seeds 0 and 2 reach 20 m in trial 1 and in the closing evaluation."""
    CALLS.append(run_dir)
    cfg = LearnConfig.from_json(config_json)
    p = Path(run_dir)
    (p / "models").mkdir(parents=True, exist_ok=True)
    (p / "config.json").write_text(cfg.to_json())
    ok = cfg.seed % 2 == 0 and cfg.control_space == "state-aware"
    rows = [{"trial": 0, "samples_s": 30.0, "distance_m": 3.0, "success": False, "reason": "fall"},
            {"trial": 1, "samples_s": 40.0, "distance_m": 20.0 if ok else 4.0, "success": ok,
             "reason": "target" if ok else "fall"},
            {"trial": 2, "samples_s": 50.0, "distance_m": 7.0, "success": False, "reason": "budget"}]
    (p / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    np.savez(p / "models" / "trial_0000_ds.npz", a=np.zeros(1))
    summary = {"samples_s": 120.0, "wall_s": 1.0, "trials": rows,
               "evaluation": {"success": ok, "distance_m": 20.0 if ok else 2.0, "reason": "target" if ok else "fall"}}
    (p / "summary.json").write_text(json.dumps(summary))
    return summary


EVALS = []


def fake_evaluate(run_dir, trial, n, overrides_json, cache_name):
    EVALS.append((Path(run_dir).parent.name, Path(run_dir).name, trial, cache_name))
    return {"success": Path(run_dir).name == "seed_0", "distance_m": 1.0, "reason": "fall"}


def test_sweep_runs_each_attempt_once_and_counts_success(tmp_path):
    CALLS.clear()
    EVALS.clear()
    args = parse("fig7", "--attempts", "3", "--samples", "120", "--out", str(tmp_path), "--workers", "1",
                 "--checkpoints", "20,120")
    r1 = pipeline.run_target(args, "test", learn_fn=fake_learn, evaluate_fn=fake_evaluate)
    assert len(CALLS) == 9 and not r1["failed"]
    # 120 s = the last trial: the closing evaluation (seeds 0, 2 of ours); 20 s: trial 0's models
    assert r1["rates"]["ours"]["120"] == [2, 3]
    assert r1["rates"]["nopmpc"]["120"] == [0, 3]
    assert r1["rates"]["ours"]["20"] == [1, 3]  # fake_evaluate: only seed_0 walks
    assert sorted(e[3] for e in EVALS) == ["eval_trial0000"] * 9
    for f in r1["files"]:
        assert Path(f).stat().st_size > 0
    csv_lines = (tmp_path / "fig7.csv").read_text().splitlines()
    assert len(csv_lines) == 10 and csv_lines[0].startswith("experiment,variant,seed")
    md = (tmp_path / "fig7.md").read_text()
    assert "97.1 %" in md and "2/3 = 67 %" in md
    # second call: everything finished -> no learning at all
    r2 = pipeline.run_target(args, "test", learn_fn=fake_learn, evaluate_fn=fake_evaluate)
    assert len(CALLS) == 9 and r2["rates"] == r1["rates"]


def test_a_sweep_says_what_each_finished_attempt_found(tmp_path, capsys):
    args = parse("fig7", "--attempts", "2", "--samples", "120", "--out", str(tmp_path), "--workers", "1",
                 "--checkpoints", "120", "--variants", "ours")
    pipeline.run_target(args, "test", learn_fn=fake_learn, evaluate_fn=fake_evaluate)
    err = capsys.readouterr().err.splitlines()
    assert "[eed reproduce] fig7: 2 attempt(s) to run, 0 of 6 finished before" in err
    lines = [e for e in err if e.startswith("[eed reproduce] fig7: attempts ")]
    assert len(lines) == 2
    assert lines[0].startswith("[eed reproduce] fig7: attempts 1/2: ours/seed_0 walked 20.0 m, 1 s of wall time; ")
    assert lines[1].startswith("[eed reproduce] fig7: attempts 2/2: ours/seed_1 ended (fall) at 2.0 m, 1 s of wall")
    assert lines[1].endswith("about 0 s left")


def test_sweep_progress_counts_in_finishing_order_and_estimates_the_rest():
    import io
    now = [100.0]
    out = io.StringIO()
    progress = pipeline.SweepProgress("fig9: attempts", ["a/seed_0", "a/seed_1", "a/seed_2", "a/seed_3"],
                                      stream=out, clock=lambda: now[0])
    now[0] = 100.0 + 600.0
    progress(2, {"ok": True, "value": {"evaluation": {"success": True, "distance_m": 10.04}, "wall_s": 598.6}})
    now[0] = 100.0 + 4000.0
    progress(0, {"ok": False, "error": "Traceback ..."})
    progress(1, {"ok": True, "value": {"success": True, "success_rate": 0.4, "n": 5, "distance_m": 30.0}})
    lines = out.getvalue().splitlines()
    assert lines[0] == ("[eed reproduce] fig9: attempts 1/4: a/seed_2 walked 10.0 m, 599 s of wall time; "
                        "10 min 00 s so far, about 30 min 00 s left")
    assert lines[1] == ("[eed reproduce] fig9: attempts 2/4: a/seed_0 FAILED (its traceback follows at the end); "
                        "1 h 06 min so far, about 1 h 06 min left")
    assert lines[2].startswith("[eed reproduce] fig9: attempts 3/4: a/seed_1 walked 2/5 trials; ")


def test_local_pool_reports_each_outcome_as_it_finishes():
    seen = []
    out = LocalExecutor(workers=2).map(math.sqrt, [(4.0,), (-1.0,), (9.0,)], on_done=lambda i, o: seen.append(i))
    assert sorted(seen) == [0, 1, 2] and [o.get("value") for o in out] == [2.0, None, 3.0]
    seen.clear()
    LocalExecutor(workers=1).map(math.sqrt, [(4.0,), (9.0,)], on_done=lambda i, o: seen.append((i, o["value"])))
    assert seen == [(0, 2.0), (1, 3.0)]


def test_learn_task_skips_a_finished_run_and_refuses_another_config(tmp_path, monkeypatch):
    cfg = LearnConfig(seed=3, samples_s=120.0)
    run_dir = str(tmp_path / "ours" / "seed_3")
    fake_learn(run_dir, cfg.to_json())

    import eed.learning.mbrl as mbrl

    def boom(*a, **k):
        raise AssertionError("a finished attempt must not be re-run")

    monkeypatch.setattr(mbrl, "Learner", boom)
    assert ex.learn_task(run_dir, cfg.to_json())["samples_s"] == 120.0
    with pytest.raises(ValueError, match="another config"):
        ex.learn_task(run_dir, LearnConfig(seed=3, samples_s=240.0).to_json())


# --- Table II -------------------------------------------------------------------------------------------


def test_table2_speedups_beside_the_paper():
    bench = {"results": [{"state": "energy", "D": 9, "iteration_us": 100.0, "iteration_cpu_us": 90.0, "M": 100, "H": 3},
                         {"state": "tde2", "D": 13, "iteration_us": 150.0, "iteration_cpu_us": 120.0},
                         {"state": "standard", "D": 16, "iteration_us": 200.0, "iteration_cpu_us": 180.0}],
             "settings": {"N": 2000, "repeats": 200}, "load_average": 3.0}
    rows = tables.table2_rows(bench)
    assert [round(r["speedup_vs_16"], 3) for r in rows] == [2.0, 1.333, 1.0]
    assert [r["speedup_cpu_vs_16"] for r in rows] == [2.0, 1.5, 1.0]
    assert [r["paper_iteration_ms"] for r in rows] == [0.58, 0.83, 0.99]
    md = tables.table2_markdown(rows, bench, "eed reproduce table2")
    assert "| Ours | 9 | 0.58 ± 4.61 % | 0.100 | 0.090 | 1.71x | 2.00x | 2.00x |" in md


@pytest.mark.slow
def test_table2_runs_the_benchmark(tmp_path):
    r = pipeline.run_target(parse("table2", "--quick", "--out", str(tmp_path)), "test")
    assert [row["D"] for row in r["results"]] == [9, 13, 16]
    assert all(row["iteration_us"] > 0 for row in r["results"])
    assert json.loads((tmp_path / "table2.json").read_text())["results"][0]["state"] == "energy"


# --- a real (tiny) attempt ------------------------------------------------------------------------------


def test_real_quick_attempt_feeds_figs_6_and_8(tmp_path):
    """One real learning attempt (3 s of samples in trials of at most 1.5 s, 0.5 m target), its
    per-trial model evaluation (cached), and Figs. 6 and 8 drawn from its logs by the pipeline."""
    runs = tmp_path / "runs"
    cfg = LearnConfig(seed=0, samples_s=3.0, target_distance=0.5, max_trial_s=1.5)
    run_dir = str(runs / "ours" / "seed_0")
    summary = ex.learn_task(run_dir, cfg.to_json())
    assert 3.0 <= summary["samples_s"] <= 3.0 + 2 / 40  # the loop may end one step past the budget
    assert ex.is_finished(run_dir)
    metrics = ex.read_metrics(run_dir)
    assert len(metrics) >= 2 and sum(m["samples_s"] for m in metrics) == pytest.approx(summary["samples_s"])
    if ex.has_trial_models(run_dir, 0):
        e = ex.evaluate_task(run_dir, 0, 1, "{}", "eval_trial0000")
        assert e["trial"] == 0 and e["distance_m"] >= 0.0
        assert json.loads((Path(run_dir) / "reproduce" / "eval_trial0000.json").read_text()) == e
    common = ("--attempts", "1", "--samples", "3", "--runs", str(runs), "--analyse-only")
    r6 = pipeline.run_target(parse("fig6", *common, "--out", str(tmp_path / "f6")), "test")
    assert r6["attempts"] == {"planned": 1, "finished": 1}
    assert r6["stats"][0]["energy"] == "E_g" and r6["stats"][0]["steps"] > 0
    assert np.isfinite(r6["stats"][0]["rmse_J"]) and (tmp_path / "f6" / "fig6.png").stat().st_size > 10_000
    r8 = pipeline.run_target(parse("fig8", *common, "--out", str(tmp_path / "f8"), "--early", "1.5",
                                   "--late", "1.5"), "test")
    n_ss = 0
    for f in sorted((Path(run_dir) / "trials").glob("trial_*.npz")):
        with np.load(f) as z:
            n_ss += int(np.sum(z["log_phase"] == 1))
    errs = r8["errors"]
    # every SS step is early (<= 1.5 s) or late (>= 1.5 s); a step exactly at 1.5 s counts in both
    assert n_ss <= errs["early"].get("steps", 0) + errs["late"].get("steps", 0) <= n_ss + 1
    assert (tmp_path / "f8" / "fig8.png").stat().st_size > 10_000
    assert "from the 1 finished attempts of 1" in (tmp_path / "f8" / "fig8.md").read_text()


@pytest.mark.slow
def test_quick_fig7_end_to_end(tmp_path):
    from eed.cli import main
    assert main(["reproduce", "fig7", "--quick", "--workers", "2", "--out", str(tmp_path)]) == 0
    text = (tmp_path / "fig7.md").read_text()
    assert "No pMPC" in text and "/2 = " in text
    assert len((tmp_path / "fig7.csv").read_text().splitlines()) == 7


# --- issue 5's value sweep -------------------------------------------------------------------------------


def test_paired_difference_pairs_seeds_and_brackets_the_mean():
    from eed.reproduce.value import paired_difference

    ours = {0: 1.0, 1: 2 / 3, 2: 1.0, 3: 0.0}
    base = {0: 0.0, 1: 0.0, 2: 1 / 3, 9: 1.0}  # seed 3 / 9 unpaired: left out
    mean, lo, hi, n = paired_difference(ours, base)
    assert n == 3
    assert mean == pytest.approx((1.0 + 2 / 3 + 2 / 3) / 3)
    assert 2 / 3 - 1e-12 <= lo <= mean <= hi <= 1.0 + 1e-12
    assert paired_difference(ours, {})[3] == 0


def fake_value_evaluate(run_dir, trial, n, overrides_json, cache_name, seed_offset=10_000):
    """Two extra walks: both succeed for ours' even seeds, none otherwise."""
    EVALS.append((Path(run_dir).parent.name, Path(run_dir).name, trial, cache_name, n, seed_offset))
    ok = Path(run_dir).parent.name.startswith("ours") and Path(run_dir).name in ("seed_0", "seed_2")
    return {"success": ok, "distance_m": 1.0, "reason": "fall", "success_rate": float(ok),
            "distances_m": [1.0] * n}


def test_value_sweep_pairs_ours_with_no_pmpc_on_the_same_seeds(tmp_path):
    CALLS.clear()
    EVALS.clear()
    args = parse("value", "--attempts", "3", "--samples", "120", "--out", str(tmp_path), "--workers", "1")
    r = pipeline.run_target(args, "test", learn_fn=fake_learn, evaluate_fn=fake_value_evaluate)
    running = len(ex.VALUE_METHODS) - len(ex.VALUE_RETIRED)
    assert len(CALLS) == 3 * len(ex.VALUE_CONDITIONS) * running and not r["failed"]
    # each attempt: the closing evaluation (trial 10 000) plus two walks from trial 10 001
    assert {e[3:] for e in EVALS} == {("value_extra", 2, 10_001)}
    s = r["summary"]["v0.7"]
    # fake_learn: ours walks its closing evaluation on even seeds, No pMPC never
    assert s["rates"]["ours"] == {0: 1.0, 1: 0.0, 2: 1.0}
    assert s["rates"]["nopmpc"] == {0: 0.0, 1: 0.0, 2: 0.0}
    assert s["differences"]["ours"]["mean_pp"] == pytest.approx(200 / 3)
    assert s["differences"]["ours"]["seeds"] == 3
    md = (tmp_path / "value.md").read_text()
    assert "6/9 = 67 % (3 seeds)" in md and "+67" in md
    cfgs = {a.variant: a.config for a in ex.attempts(ex.VALUE, tmp_path, 1, 120.0)}
    assert cfgs["ours-rough15"].target_distance == 10.0 and cfgs["ours-rough15"].terrain == "rough15"
    assert "fixed-damp3" not in cfgs and cfgs["tde2ss-damp3"].spring_damping == 0.468
    retired = [v for v in ex.VALUE.variants if v.name == "fixed-damp3"]
    with pytest.raises(ValueError, match="retired options .L7.*99fe5bb"):
        ex.attempts(ex.VALUE, tmp_path, 1, 120.0, variants=tuple(retired))
    assert cfgs["nopmpc-v0.7"].control_space == "none" and cfgs["nopmpc-v0.7"].speed == "0.7"


def test_variants_option_runs_only_the_chosen_and_rejects_unknown(tmp_path):
    CALLS.clear()
    args = parse("value", "--attempts", "2", "--samples", "120", "--out", str(tmp_path), "--workers", "1",
                 "--variants", "nopmpc-rough15,ours-rough15")
    r = pipeline.run_target(args, "test", learn_fn=fake_learn, evaluate_fn=fake_value_evaluate)
    assert sorted(Path(c).parent.name for c in CALLS) == ["nopmpc-rough15"] * 2 + ["ours-rough15"] * 2
    assert r["attempts"] == {"planned": 2 * len([v for v in ex.VALUE.variants if not v.retired]), "finished": 4}
    bad = parse("value", "--out", str(tmp_path), "--variants", "ours-moon")
    with pytest.raises(ValueError, match="ours-moon"):
        pipeline.run_target(bad, "test", learn_fn=fake_learn, evaluate_fn=fake_value_evaluate)


def test_first_seed_runs_only_the_later_seeds_and_rejects_a_seed_beyond_the_attempts(tmp_path):
    CALLS.clear()
    args = parse("value", "--attempts", "3", "--samples", "120", "--out", str(tmp_path), "--workers", "1",
                 "--variants", "nopmpc-rough15", "--first-seed", "2")
    r = pipeline.run_target(args, "test", learn_fn=fake_learn, evaluate_fn=fake_value_evaluate)
    assert [Path(c).name for c in CALLS] == ["seed_2"] and r["attempts"]["finished"] == 1
    bad = parse("value", "--attempts", "3", "--out", str(tmp_path), "--first-seed", "3")
    with pytest.raises(ValueError, match="first-seed"):
        pipeline.run_target(bad, "test", learn_fn=fake_learn, evaluate_fn=fake_value_evaluate)


def test_value_checkpoints_give_a_learning_curve_for_the_chosen_variants_only(tmp_path):
    CALLS.clear()
    EVALS.clear()
    base = ("value", "--attempts", "3", "--samples", "120", "--out", str(tmp_path), "--workers", "1")
    pipeline.run_target(parse(*base, "--variants", "nopmpc-rough15,ours-rough15"), "test",
                        learn_fn=fake_learn, evaluate_fn=fake_value_evaluate)
    assert not any(e[3].startswith("eval_trial") for e in EVALS)  # no --checkpoints: no curve
    EVALS.clear()
    r = pipeline.run_target(parse(*base, "--variants", "ours-rough15", "--checkpoints", "30,120"), "test",
                            learn_fn=fake_learn, evaluate_fn=fake_value_evaluate)
    curve = [e for e in EVALS if e[3].startswith("eval_trial")]
    # the models after trial 0 (30 s of samples) of each chosen attempt, nothing for No pMPC
    assert sorted(e[:4] for e in curve) == [("ours-rough15", f"seed_{k}", 0, "eval_trial0000") for k in range(3)]
    row = next(x for x in r["rows"] if x["variant"] == "ours-rough15" and x["seed"] == 0)
    assert row["source_at_30s"] == "eval" and row["success_at_30s"] is True
    md = (tmp_path / "value.md").read_text()
    line = next(ln for ln in md.splitlines() if ln.startswith("| 0-15 mm") and "Ours (paper-faithful)" in ln
                and "Learning curves" not in ln and ln.count("|") == 5)
    # seeds 0 and 2 walk at 30 s (the fake evaluation) and at 120 s (fake_learn's closing evaluation)
    assert line.split("|")[3].strip() == "2/3 = 67 %" and line.split("|")[4].strip() == "2/3 = 67 %"


def caching_value_evaluate(run_dir, trial, n, overrides_json, cache_name, seed_offset=10_000):
    """fake_value_evaluate, cached in the run directory as ``evaluate_task`` does (--analyse-only reads it)."""
    result = fake_value_evaluate(run_dir, trial, n, overrides_json, cache_name, seed_offset)
    cache = Path(run_dir) / "reproduce" / f"{cache_name}.json"
    cache.parent.mkdir(parents=True, exist_ok=True)
    cache.write_text(json.dumps(result))
    return result


def test_value_reanalysis_keeps_the_recorded_rows_of_run_directories_that_are_gone(tmp_path):
    import shutil

    base = ("value", "--attempts", "3", "--samples", "120", "--out", str(tmp_path), "--workers", "1",
            "--variants", "nopmpc-rough15,ours-rough15")
    first = pipeline.run_target(parse(*base), "test", learn_fn=fake_learn, evaluate_fn=caching_value_evaluate)
    shutil.rmtree(tmp_path / "runs" / "ours-rough15" / "seed_2")  # its row is now only in value.csv
    shutil.rmtree(tmp_path / "runs" / "nopmpc-rough15")
    with open(tmp_path / "value.csv", "a") as fh:  # a recorded attempt that never finished: no walks
        fh.write("value,ours-rough15,7,False" + "," * (len(first["rows"][0]) - 4) + "\n")
    again = pipeline.run_target(parse(*base, "--analyse-only"), "test", learn_fn=fake_learn,
                                evaluate_fn=caching_value_evaluate)
    assert again["summary"]["rough15"]["rates"] == first["summary"]["rough15"]["rates"]
    assert again["summary"]["rough15"]["differences"]["ours"] == first["summary"]["rough15"]["differences"]["ours"]
    src = {(r["variant"], r["seed"]): r["row_source"] for r in again["rows"]}
    assert src[("ours-rough15", 2)] == "value.csv" and src[("ours-rough15", 0)] == "run_dir"
    assert src[("nopmpc-rough15", 1)] == "value.csv" and src[("ours-rough15", 7)] == "value.csv"
    assert len(src) == 7
    assert "5 of the 7 attempts' rows were kept" in (tmp_path / "value.md").read_text()
    # a third analysis keeps them again, not twice
    third = pipeline.run_target(parse(*base, "--analyse-only"), "test", learn_fn=fake_learn,
                                evaluate_fn=caching_value_evaluate)
    assert len(third["rows"]) == 7


def test_objective_stats_scores_planned_and_u_star_steps_not_exploration(tmp_path):
    from eed.gait.reference import swing_reference
    from eed.learning.rundir import RunDir
    from eed.reproduce.value import objective_stats
    from eed.states import STATE_FORMULATIONS

    RunDir(tmp_path / "r").create(LearnConfig())
    names = STATE_FORMULATIONS["eed"].names()
    n = 6
    x = np.zeros((n, len(names)))
    x[:, names.index("psi_sup")] = np.linspace(0.2, -0.2, n)
    ref = swing_reference(x[:, names.index("psi_sup")])
    x[:, names.index("phi_swg")] = ref.phi + np.radians(2.0)       # 2 deg off phi*
    x[:, names.index("psi_swg")] = ref.psi_w - np.radians(1.0)     # 1 deg off S_psi (theta_T = 0)
    phase = np.array([1, 1, 1, 1, 0, 0])
    source = np.array([0, 1, 2, 0, 1, 2])                           # exploration steps are left out
    E = np.zeros((n, 4))
    E[:, 0] = [0, 0, 0, 0, 50.0, 10.0]
    E_star = np.full(n, 54.0)
    (tmp_path / "r" / "trials").mkdir(exist_ok=True)
    np.savez(tmp_path / "r" / "trials" / "trial_0000.npz", log_x=x, log_phase=phase, log_source=source,
             log_E=E, log_E_star=E_star)
    o = objective_stats([str(tmp_path / "r")])
    assert o["ss_steps"] == 3 and o["ds_steps"] == 1
    assert o["rms_phi_deg"] == pytest.approx(2.0) and o["rms_psi_deg"] == pytest.approx(1.0)
    assert o["mean_abs_dE_J"] == pytest.approx(4.0)


def test_read_csv_gives_back_what_write_csv_wrote(tmp_path):
    from eed.reproduce.tables import read_csv, write_csv

    rows = [{"variant": "ours-flat", "seed": 3, "finished": True, "rate": 1 / 3, "walks": [20.0, 1.5]},
            {"variant": "nopmpc-flat", "seed": 4, "finished": False, "rate": None, "walks": []}]
    write_csv(tmp_path / "r.csv", rows)
    back = read_csv(tmp_path / "r.csv")
    assert back[0]["seed"] == 3 and back[0]["finished"] is True and back[0]["walks"] == [20.0, 1.5]
    assert back[0]["rate"] == pytest.approx(1 / 3, rel=1e-5) and back[0]["variant"] == "ours-flat"
    assert back[1]["rate"] is None and back[1]["finished"] is False and back[1]["walks"] == []


def cross_evaluate(run_dir, trial, n, overrides_json, cache_name):
    """fake_evaluate, plus Fig. 10's cross-performing: seed 0 walks 2 of 5, the others none."""
    if not cache_name.startswith("cross"):
        return fake_evaluate(run_dir, trial, n, overrides_json, cache_name)
    k = 2 if Path(run_dir).name == "seed_0" else 0
    result = {"success": k > 0, "success_rate": k / n, "n": n, "distances_m": [30.0] * k + [5.0] * (n - k),
              "overrides": json.loads(overrides_json)}
    cache = Path(run_dir) / "reproduce" / f"{cache_name}.json"   # as evaluate_task does (--analyse-only reads it)
    cache.parent.mkdir(parents=True, exist_ok=True)
    cache.write_text(json.dumps(result))
    return result


def test_success_figure_keeps_the_recorded_rows_of_run_directories_that_are_gone(tmp_path):
    """Figs. 5-10: a re-analysis keeps the CSV rows it cannot recompute (run directories are not
    committed), but only this sweep's attempts at this budget, and recomputes the others."""
    import shutil

    base = ("fig10", "--attempts", "3", "--samples", "120", "--out", str(tmp_path), "--workers", "1",
            "--checkpoints", "120")
    first = pipeline.run_target(parse(*base), "test", learn_fn=fake_learn, evaluate_fn=cross_evaluate)
    cross = {r["variant"]: r["cross_success_rate"] for r in first["rows"] if r["seed"] == 0 and r["variant"] != "alternating"}
    assert cross == {"v0.3": 0.4, "v0.7": 0.4}
    shutil.rmtree(tmp_path / "runs" / "v0.3" / "seed_0")      # its row is now only in fig10.csv
    shutil.rmtree(tmp_path / "runs" / "alternating")
    from eed.reproduce.tables import read_csv, write_csv
    recorded = read_csv(tmp_path / "fig10.csv")
    stray = [{**recorded[0], "seed": 9},                          # not an attempt of this sweep
             {**recorded[0], "seed": 1, "variant": "v0.7", "samples_s": 480.0}]  # present, other budget
    recorded[0]["samples_s"] = 120.025                            # a run ends within a step of its budget
    recorded[2]["row_source"] = "fig7.csv"                        # alternating seed 0, carried in from elsewhere
    write_csv(tmp_path / "fig10.csv", recorded + stray)
    again = pipeline.run_target(parse(*base, "--analyse-only"), "test", learn_fn=fake_learn,
                                evaluate_fn=cross_evaluate)
    assert again["rates"] == first["rates"]
    src = {(r["variant"], r["seed"]): r["row_source"] for r in again["rows"]}
    assert len(again["rows"]) == 9 and ("v0.3", 9) not in src
    assert src[("v0.3", 0)] == "fig10.csv" and src[("alternating", 2)] == "fig10.csv"
    assert src[("alternating", 0)] == "fig7.csv"                  # an earlier source is kept
    assert src[("v0.3", 1)] == "run_dir" and src[("v0.7", 1)] == "run_dir"
    md = (tmp_path / "fig10.md").read_text()
    assert "4 of the 9 attempts' rows were kept from the earlier `fig10.csv`" in md
    assert "by source: fig10.csv: 3; fig7.csv: 1)" in md
    assert "13 % of 3 x 5 trials" in md  # the cross row of v0.3: seed 0's 2/5 (kept) + two 0/5
    # a 480 s analysis of the same directory keeps none of the 120 s rows
    later = pipeline.run_target(parse(*base[:4], "480", *base[5:], "--analyse-only"), "test",
                                learn_fn=fake_learn, evaluate_fn=cross_evaluate)
    assert all(r["row_source"] == "run_dir" for r in later["rows"])
