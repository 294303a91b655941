"""The headless-browser helpers without a browser: the client frame meter's counting, the page
size and pixel-ratio options of ``eed bench view``."""

import json

import pytest

from eed.cli import main as eed_main
from viz.headless import meter_rates, parse_viewport, with_pixel_ratio


def test_meter_counts_a_render_as_distinct_only_if_a_pose_arrived_since_the_previous_one():
    # pose batches at 0, 100, 200 ms (one of them twice within one render interval: 205 ms),
    # a non-pose batch at 350 ms; renders every 50 ms from 25 to 475 ms
    batches = [(0.0, 2, 2), (100.0, 2, 2), (200.0, 2, 2), (205.0, 2, 2), (350.0, 1, 0)]
    renders = [25.0 + 50 * i for i in range(10)]
    rates = meter_rates(batches, renders, [(0.0, 500.0)])
    assert rates["renders_per_s"] == pytest.approx(20.0)
    # fresh: the renders at 25 (after 0), 125 (after 100), 225 (after 200 and 205): 3 in 0.5 s
    assert rates["distinct_frames_per_s"] == pytest.approx(6.0)
    assert rates["pose_batches_per_s"] == pytest.approx(8.0)
    assert rates["batches_per_s"] == pytest.approx(10.0)
    # over a window only: the renders at 225 and 275 ms, one of them fresh
    window = meter_rates(batches, renders, [(200.0, 300.0)])
    assert window["renders_per_s"] == pytest.approx(20.0)
    assert window["distinct_frames_per_s"] == pytest.approx(10.0)


def test_viewport_and_pixel_ratio_options():
    assert parse_viewport("960x540") == {"width": 960, "height": 540}
    assert parse_viewport("1280X720") == {"width": 1280, "height": 720}
    for bad in ("960", "ax5", "0x540", "-1x2"):
        with pytest.raises(ValueError):
            parse_viewport(bad)
    assert with_pixel_ratio("http://127.0.0.1:8080", None) == "http://127.0.0.1:8080"
    assert with_pixel_ratio("http://127.0.0.1:8080", 0.5) == "http://127.0.0.1:8080/?fixedDpr=0.5"
    assert (with_pixel_ratio("http://127.0.0.1:8080/?a=1", 0.75)
            == "http://127.0.0.1:8080/?a=1&fixedDpr=0.75")
    with pytest.raises(ValueError):
        with_pixel_ratio("http://127.0.0.1:8080", 0.0)


def test_bench_view_runs_only_the_chosen_variants(capsys):
    assert eed_main(["bench", "view", "--walker", "toy", "--seconds", "0.3", "--json",
                     "--variants", "viewer"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(report["results"]) == {"viewer"} and report["ratio_vs_none"] == {}
    assert report["results"]["viewer"]["paced"]["steps"] >= 6


@pytest.mark.parametrize("argv", [["--variants", "browser"], ["--variants", "nonsense"],
                                  ["--viewport", "wide"], ["--pixel-ratio", "0"],
                                  ["--learn-options", "[1"], ["--learn-options", '{"bogus": 1}'],
                                  ["--learn-options", '{"ds_lookahead": 16, "plan_phases": "ss"}']])
def test_bench_view_refuses_bad_options(argv, capsys):
    assert eed_main(["bench", "view", "--walker", "toy", "--seconds", "0.3", *argv]) == 2
    assert "eed bench view:" in capsys.readouterr().out


def test_learn_options_become_the_timed_runs_config():
    import argparse

    from viz.bench import learn_options

    opts = learn_options(argparse.Namespace(learn_options='{"ds_lookahead": 16, "plan_phases": "ds"}'))
    assert opts == {"ds_lookahead": 16, "plan_phases": "ds"}
    assert learn_options(argparse.Namespace(learn_options="{}")) == {}


def test_the_noaa_variant_launches_chromium_with_msaa_off(monkeypatch):
    """``browser_noaa`` differs from ``browser`` only by the MSAA flags, and they reach the launch."""
    import sys
    import types

    from viz import headless
    from viz.bench import browser_args

    assert browser_args("browser") == () and browser_args("browser_nice") == ()
    assert browser_args("browser_noaa") == headless.NO_MSAA_FLAGS
    launched = {}

    class FakeChromium:
        def launch_persistent_context(self, user_dir, **kw):
            launched.update(kw)
            return types.SimpleNamespace(on=lambda *a: None, close=lambda: None)

    fake = types.SimpleNamespace(chromium=FakeChromium(), stop=lambda: None)
    monkeypatch.setitem(sys.modules, "playwright.sync_api",
                        types.SimpleNamespace(sync_playwright=lambda: types.SimpleNamespace(start=lambda: fake)))
    monkeypatch.setattr(headless.os, "access", lambda *a: True)
    browser = headless.HeadlessBrowser(extra_args=browser_args("browser_noaa")).__enter__()
    assert launched["args"] == list(headless.CHROMIUM_FLAGS) + list(headless.NO_MSAA_FLAGS)
    browser._tmp.cleanup()
