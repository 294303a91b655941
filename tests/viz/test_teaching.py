"""The teaching views without a browser: the gait geometry against MuJoCo's own sites, the
control-space numbers, the learning curve's points and labels, and the teaching keys' way through
live records, replay files and ``eed learn`` logs."""

import json

import mujoco
import numpy as np
import pytest

from eed.learning.controls import SOURCES
from eed.observation import LEG_NAMES
from eed.states import EnergyState, StandardState, measure
from viz.control_panel import CONTROLS, ControlHistory, on_bound, relative_window, stats_markdown
from viz.gait_view import faded, leg_offset, plan_path, swing_target
from viz.learning_panel import LearningHistory, run_outcomes
from viz.live import frame_from_record
from viz.plots import EnergyPlots, SteadyRange
from viz.sources import ReplaySource, ReplayWriter, learning_run_trials
from viz.steps import trial_label


def agent_record(t, trial=0, phase=1, source=0, u=(0.3, -0.2), lo=(-1.0, -1.5), hi=(1.0, 1.5),
                 evaluation=False, H=3, D=9):
    """A step record with the keys and shapes of ``eed.learning.agent.WalkingAgent._record``."""
    plan = np.full((H + 1, D), 0.1 * t) if source == 0 else np.full((H + 1, D), np.nan)
    return {"t": t, "trial": trial, "phase": phase, "support": trial % 2, "E": np.array([50.0, 1, 2, 3]),
            "E_star": 54.4, "distance": 0.1 * t, "samples_s": t, "u": np.array(u, float),
            "u_star": np.array([0.1, 0.2]) if phase else np.array([0.1, np.nan]),
            "box_lo": np.array(lo, float), "box_hi": np.array(hi, float),
            "swing_ref": np.array([0.2, -0.1]) if phase else np.full(2, np.nan), "source": source,
            "plan_means": plan, "plan_vars": plan * 0 + 1e-4, "evaluation": evaluation,
            "pred_E_mean": np.full(4, np.nan), "pred_E_std": np.full(4, np.nan)}


@pytest.fixture(scope="module")
def replica():
    from eed.sim import WalkerEnv

    env = WalkerEnv()
    env.reset(seed=0)
    for _ in range(30):   # the robot settles and moves a little: a pose that is not the initial one
        frame = env.step(np.zeros(4))
    return env, frame


def site_xz(env, name):
    return env.data.site_xpos[mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_SITE, name)][[0, 2]]


@pytest.mark.parametrize("support", [0, 1])
@pytest.mark.parametrize("layout", [EnergyState, StandardState])
def test_plan_path_of_the_measured_state_lands_on_mujocos_hip_and_swing_foot(replica, support, layout):
    # twin check: the path's Appendix-A kinematics (Eq. 33, 36) from the support foot against the
    # MuJoCo model's own hip and foot sites, for two state formulations (same first five entries)
    env, frame = replica
    x = layout.from_measurements(measure(frame, support)).to_vector()
    foot_sup = site_xz(env, f"foot_{LEG_NAMES[support]}")
    hip, swing, hip_sd, swing_sd = plan_path(x[None], np.zeros((1, len(x))), foot_sup)
    np.testing.assert_allclose(hip[0], site_xz(env, "hip"), atol=1e-6)
    np.testing.assert_allclose(swing[0], site_xz(env, f"foot_{LEG_NAMES[1 - support]}"), atol=1e-6)
    assert hip_sd[0] == 0.0 and swing_sd[0] == 0.0


def test_swing_target_at_the_measured_swing_leg_is_the_swing_foot(replica):
    env, frame = replica
    m = measure(frame, 0)
    target = swing_target(site_xz(env, "hip"), (m.swg.phi, m.swg.psi_w))
    np.testing.assert_allclose(target, site_xz(env, "foot_right"), atol=1e-6)


def test_linearised_sd_of_a_leg_matches_monte_carlo():
    rng = np.random.default_rng(0)
    phi, a, var_phi, var_a = 0.4, 0.2, 1e-4, 4e-4
    _, sd = leg_offset(phi, a, var_phi, var_a)
    samples, _ = leg_offset(phi + rng.normal(0, var_phi ** 0.5, 200_000),
                            a + rng.normal(0, var_a ** 0.5, 200_000))
    mc = np.sqrt(np.trace(np.cov(samples.T)))   # total position sd, as the linearised one
    assert sd == pytest.approx(mc, rel=0.02)


def test_plan_path_skips_nan_rows_and_fades_with_sd():
    means = np.zeros((4, 9))
    means[:, 2] = 0.3
    means[2] = np.nan
    variances = np.array([0.0, 1e-4, 1e-2, 1.0])[:, None] * np.ones(9)
    hip, swing, hip_sd, _ = plan_path(means, variances, (0.0, 0.0))
    assert hip.shape == (3, 2) and np.all(np.diff(hip_sd) > 0)
    colors = faded(hip_sd)
    assert colors[0].tolist() == [31, 119, 180] and colors[-1].min() > 200  # far: near white


def test_steady_range_covers_the_data_and_moves_rarely():
    r = SteadyRange(step=0.5)
    assert r.update(np.array([-0.3, 0.8, np.nan]))
    lo, hi = r.range
    assert lo <= -0.3 and hi >= 0.8 and lo % 0.5 == 0 and hi % 0.5 == 0
    assert not r.update(np.array([-0.2, 0.7]))          # inside: unchanged
    assert r.update(np.array([-3.0, 0.7])) and r.range[0] <= -3.0
    assert r.update(np.array([0.01, 0.02]))             # fills < 1/4: shrinks
    assert r.range[1] - r.range[0] <= 1.0


def test_on_bound_counts_only_boxes_wider_than_the_tolerance():
    assert on_bound([1.0, 0.5, -1.0, 0.2], [-1, -1, -1, 0.2], [1, 1, 1, 0.2]).tolist() == \
        [True, False, True, False]


def test_control_history_fraction_on_a_bound_and_sources():
    h = ControlHistory()
    # 10 SS steps: phi_swg_dot on the upper bound in 3 (sources: plan 6, u* 2, explore 2)
    sources = [0] * 6 + [1] * 2 + [2] * 2
    for i in range(10):
        u0 = 1.0 if i < 3 else 0.2
        h.push(frame_from_record(agent_record(0.025 * i, source=sources[i], u=(u0, 0.0))))
    phi_swg = next(c for c in CONTROLS if c.key == "phi_swg_dot")
    s = h.window_stats(phi_swg)
    assert s["steps"] == 10 and s["on_bound"] == pytest.approx(0.3)
    assert s["box_width"] == pytest.approx(2.0)
    assert s["sources"] == pytest.approx({"plan": 0.6, "u*": 0.2, "explore": 0.2})
    assert h.run_fraction(phi_swg) == pytest.approx(0.3)
    t, lo, hi, u_star, *applied = h.control_data(phi_swg)
    assert np.isfinite(applied[0]).sum() == 6 and np.all(hi == 1.0) and np.all(u_star == 0.1)
    ds = next(c for c in CONTROLS if c.phase == "DS")
    assert "no DS step" in stats_markdown(h, ds)        # every step was SS
    assert "on a bound **30 %**" in stats_markdown(h, phi_swg)


def test_relative_window_ends_at_zero_and_cuts_to_the_window():
    t = np.arange(0.0, 6.0, 0.5)
    x, y = relative_window((t, 10 * t), window_s=4.0)
    assert x[-1] == 0.0 and x[0] == -4.0 and len(x) == 9
    np.testing.assert_allclose(y, 10 * (x + 5.5))


def test_control_plots_send_time_before_now_on_a_pinned_x_range():
    # viser's uPlot re-derives an auto x scale from the chart after each data push (viz/README.md,
    # "Known problems"): the control plots pin x to [-window, 0] and send the time before the latest
    # step, through trial restarts and y-range moves
    from viz.app import ViewerApp
    from viz.headless import wait_for
    from viz.sources import QueueSource
    from viz.toy import toy_model

    source = QueueSource("manual")
    app = ViewerApp(toy_model(), source, port=0, verbose=False).start()
    try:
        panel = app.teaching.control_panel
        pinned = {c.key: dict(panel.plots[c.key].scales["x"]) for c in CONTROLS}
        for c in CONTROLS:
            assert pinned[c.key]["auto"] is False
            assert tuple(pinned[c.key]["range"]) == (-panel.window_s, 0.0) == (-4.0, 0.0)
        steps = [(trial, i, size) for trial, size in ((0, 1.0), (1, 8.0)) for i in range(200)]
        for trial, i, size in steps:   # trial 1 restarts t at 0 with DS controls 8x larger
            source.push(frame_from_record(agent_record(0.025 * i, trial=trial, phase=int(i % 8 > 1),
                                                       u=(-size, 0.2), lo=(-size - 1, -1.5),
                                                       hi=(-size + 1, 1.5))))
        assert wait_for(lambda: app.frames_received == len(steps) and app.teaching.controls.version
                        and panel._drawn_version == app.teaching.controls.version, timeout=10)
        for c in CONTROLS:
            x = np.asarray(panel.plots[c.key].data[0])
            assert x[-1] == 0.0 and x[0] >= -panel.window_s - 1e-9 and np.all(np.diff(x) > 0)
            assert dict(panel.plots[c.key].scales["x"]) == pinned[c.key]
        assert panel.ranges["phi_sup_dot"].range[0] <= -9.0   # the y range followed the DS controls
        assert app.errors == []
    finally:
        app.stop()


def test_no_pmpc_shows_no_box():
    h = ControlHistory()
    for i in range(5):   # No pMPC: lo = hi = u*, u = u*
        h.push(frame_from_record(agent_record(0.025 * i, source=1, u=(0.1, 0.2), lo=(0.1, 0.2),
                                              hi=(0.1, 0.2))))
    text = stats_markdown(h, CONTROLS[1])
    assert "no box" in text and "u* 100 %" in text


def test_evaluation_is_labelled_evaluation_never_by_its_trial_number():
    live = frame_from_record(agent_record(1.0, trial=10_000, evaluation=True))
    assert trial_label(live) == "evaluation"
    assert "trial 10000" not in EnergyPlots.status_markdown(live)
    assert "**evaluation**" in EnergyPlots.status_markdown(live)
    old = frame_from_record({k: v for k, v in agent_record(1.0, trial=10_000).items()
                             if k != "evaluation"})
    assert old.evaluation is None and trial_label(old) == "evaluation"   # older logs: by number
    assert trial_label(frame_from_record(agent_record(1.0, trial=3))) == "trial 3"


def test_learning_history_points_and_current_trial():
    h = LearningHistory()
    for trial, (n, step) in enumerate([(10, 1.0), (30, 1.0)]):
        for i in range(n):
            h.push(frame_from_record({**agent_record(0.025 * i, trial=trial),
                                      "distance": step * i, "samples_s": 10 * trial + 0.025 * i}))
    for i in range(5):
        h.push(frame_from_record({**agent_record(0.025 * i, trial=10_000, evaluation=True),
                                  "distance": 21.0, "samples_s": 20.0}))
    x, learning, success, evaluation, current, target = h.plot_data()
    assert np.nansum(np.isfinite(learning)) == 2 and learning[np.isfinite(learning)].tolist() == [9.0, 29.0]
    assert np.isfinite(success).sum() == 1 and np.nanmax(success) == 29.0    # the 20 m walk
    assert np.nanmax(evaluation) == 21.0 and np.nanmax(current) == 21.0
    assert np.all(target == 20.0)
    md = h.summary_markdown()
    assert "**evaluation walk**: 21.00 m" in md and "10000" not in md


def test_run_outcomes_sum_each_trials_samples(tmp_path):
    rows = [{"trial": 0, "samples_s": 26.2, "distance_m": 17.1, "success": False},
            {"trial": 1, "samples_s": 30.7, "distance_m": 20.0, "success": True}]
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (tmp_path / "summary.json").write_text(json.dumps(
        {"samples_s": 60.0, "evaluation": {"distance_m": 20.01, "success": True}}))
    source = type("Replay", (), {"trials": [], "run_dir": tmp_path})()
    out = run_outcomes(source)
    assert [o.samples_s for o in out] == pytest.approx([26.2, 56.9, 60.0])
    assert [o.evaluation for o in out] == [False, False, True] and out[1].success


def test_teaching_keys_survive_a_replay_file(tmp_path):
    writer = ReplayWriter(tmp_path)
    frames = [frame_from_record(agent_record(0.025 * (i + 1), phase=i % 2, source=i % 3))
              for i in range(6)]
    for f in frames:
        writer.add(f)
    writer.end_trial()
    src = ReplaySource(tmp_path)
    for i, f in enumerate(frames):
        g = src.frame_at(i)
        assert (g.support, g.source, g.evaluation) == (f.support, f.source, f.evaluation)
        for key in ("u", "u_star", "box_lo", "box_hi", "swing_ref", "plan_means", "plan_vars"):
            a, b = getattr(f, key), getattr(g, key)
            assert (a is None) == (b is None), key
            if a is not None:
                np.testing.assert_array_equal(a, b)
    assert src.frame_at(1).swing_ref is not None and src.frame_at(0).swing_ref is None  # DS: none
    assert src.frame_at(1).plan_means is None                  # source u*: no plan


def test_teaching_keys_are_read_from_an_eed_learn_log(tmp_path):
    # the log_<key> arrays eed.learning.trial.log_arrays writes from the agent's records
    from eed.learning.trial import log_arrays

    (tmp_path / "trials").mkdir()
    (tmp_path / "config.json").write_text("{}")
    log = {}
    for i in range(4):
        rec = agent_record(0.025 * (i + 1), phase=i % 2, source=0 if i % 2 else 2)
        rec["qpos"] = np.zeros(3)
        for k, v in rec.items():
            log.setdefault(k, []).append(v)
    np.savez(tmp_path / "trials" / "trial_0000.npz", **log_arrays(log))
    trial = learning_run_trials(tmp_path)[0]
    f1, f2 = trial.frame(1), trial.frame(2)
    assert f1.phase == "SS" and SOURCES[f1.source] == "plan" and f1.plan_means.shape == (4, 9)
    assert SOURCES[f2.source] == "explore" and f2.plan_means is None and f2.swing_ref is None
    np.testing.assert_array_equal(f1.box_hi, [1.0, 1.5])
