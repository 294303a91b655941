"""The teaching panels in a real browser (Debian's chromium, headless, software WebGL), from a live
learning run and from its replay: the learning panel (Fig. 7), the control-space panel (Eq. 24-30)
and the gait on the walker (support leg, swing reference, the plan).

One run for the module: the learning loop (``eed.learning.mbrl.Learner``, the paper's config, 30 s
of samples: an exploration trial, a model fit, then trials that plan) pushes its step records to
a :class:`viz.live.LiveView`, the page shows them; afterwards the run directory is replayed.
"""

import threading
import time
from urllib.parse import urlparse

import numpy as np
import pytest

from viz.headless import (HeadlessBrowser, chromium_available, close_notifications, shows_its_data,
                          uplot_digest, uplot_state, wait_for)

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not chromium_available(),
                       reason="/usr/bin/chromium missing: run `bash scripts/install-browser.sh`"),
]
VIEWPORT = {"width": 1600, "height": 1000}   # every panel in view
LEARNING = "Learning: distance per trial"
CONTROLS = ("DS: phi_sup_dot", "SS: phi_swg_dot", "SS: psi_swg_dot")


def drawn_and_changing(page, title, seconds=1.2, ink=150):
    """The plot titled ``title`` draws (> ``ink`` pixels) and its pixels change within ``seconds``."""
    first = wait_for(lambda: (d := uplot_digest(page, title)) and d["ink"] > ink and d, timeout=30)
    assert first, f"{title}: not drawn ({uplot_digest(page, title)})"
    changed = wait_for(lambda: uplot_digest(page, title)["hash"] != first["hash"], timeout=seconds * 5)
    return first, changed


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from eed.learning.config import LearnConfig
    from eed.learning.mbrl import Learner
    from eed.learning.rundir import RunDir
    from eed.options import controls
    from viz.live import LiveView

    out = tmp_path_factory.mktemp("run")
    view = LiveView(port=0, verbose=False)
    config = LearnConfig(samples_s=30.0)
    stop = threading.Event()
    state = {"error": None, "done": False}

    def on_step(record):
        view.push(record)
        time.sleep(0.004)  # ~6x real time: the run lasts long enough to be watched
        if stop.is_set():
            raise KeyboardInterrupt

    learner = Learner(config, RunDir(out), env=view.env, progress=False, on_step=on_step,
                      controls=controls(config))

    def learn():
        try:
            learner.run()   # the trials, then the evaluation walk and summary.json
        except KeyboardInterrupt:
            pass
        except Exception as exc:  # kept for the tests to report
            state["error"] = exc
        state["done"] = True

    with HeadlessBrowser(viewport=VIEWPORT) as browser:
        page = browser.open(view.url)
        assert wait_for(lambda: view.client_count() == 1, timeout=40)
        thread = threading.Thread(target=learn, name="learner", daemon=True)
        thread.start()
        close_notifications(page)
        yield dict(view=view, app=view.app, page=page, browser=browser, out=out, state=state,
                   thread=thread)
        stop.set()
        thread.join(30)
    view.stop()


def test_live_control_space_panel_draws_and_changes(run):
    page, app = run["page"], run["app"]
    for title in CONTROLS:
        first, changed = drawn_and_changing(page, title)
        assert changed, f"{title}: the plot did not change while the run went on"
    # the DS plot (rarer steps, a y range that moves) keeps its data in view while the run goes on
    for _ in range(8):
        state = uplot_state(page, CONTROLS[0])
        assert shows_its_data(state), f"{CONTROLS[0]}: x window {state and (state['x_min'], state['x_max'])}"
        time.sleep(0.3)
    # the numbers under each plot: the fraction on a bound and the sources, from the run's records
    assert wait_for(lambda: "on a bound" in app.teaching.control_panel.notes["phi_swg_dot"].content)
    assert page.get_by_text("on a bound", exact=False).count() >= 1
    assert run["state"]["error"] is None


def test_live_learning_panel_grows(run):
    page, app = run["page"], run["app"]
    first, changed = drawn_and_changing(page, LEARNING, seconds=2.0)
    assert changed, "the learning panel did not change as the trial went on"
    assert wait_for(lambda: len(app.teaching.learning.outcomes) >= 2, timeout=90), \
        "no second trial reached the panel"
    page.get_by_text("learning trial(s) done", exact=False).wait_for(timeout=5000)


def test_live_gait_on_the_walker(run):
    app = run["app"]
    gait = app.teaching.gait
    assert gait.available
    # the support leg is coloured by phase; the swing reference shows in SS; plans are drawn once
    # the second trial plans (source "plan")
    assert wait_for(lambda: gait._coloured is not None, timeout=20)
    assert wait_for(lambda: gait.reference_handle.visible, timeout=20), "no swing reference shown"
    assert wait_for(lambda: gait.plans_drawn > 5, timeout=90), "no plan drawn"
    pts = np.asarray(gait.plan_handle.points)
    assert pts.shape[0] >= 2 and np.all(np.isfinite(pts))
    hip_z = pts[: len(pts) // 2, 2]
    assert np.all((hip_z > 0.2) & (hip_z < 0.7)), f"planned hip heights {hip_z}"
    client = next(iter(app.server.get_clients().values()))
    image = client.get_render(240, 320, timeout=20)
    assert float(image.std()) > 5.0


def test_evaluation_is_shown_as_evaluation(run):
    page, app, state = run["page"], run["app"], run["state"]
    assert wait_for(lambda: app.last_frame is not None and app.last_frame.evaluation, timeout=150), \
        f"the evaluation trial never came (run error: {state['error']})"
    page.get_by_text("evaluation walk", exact=False).first.wait_for(timeout=5000)
    assert wait_for(lambda: "**evaluation**" in app.gui_status.content, timeout=5)
    assert "trial 10000" not in page.content()


def test_replay_shows_the_same_panels(run):
    from viz.app import ViewerApp
    from viz.cli import replay_model
    from viz.sources import ReplaySource

    assert wait_for(lambda: run["state"]["done"], timeout=150), "the live run did not end"
    assert run["state"]["error"] is None
    source = ReplaySource(run["out"], speed=2.0, loop=True)
    app = ViewerApp(replay_model(source), source, port=0, verbose=False).start()
    try:
        page = run["browser"].context.new_page()
        page.goto(app.url, timeout=30_000)
        assert wait_for(lambda: len(app.server.get_clients()) == 1, timeout=40)
        page.bring_to_front()
        # the learning panel comes from the run's records at once: every trial and the evaluation
        outcomes = app.teaching.learning.outcomes
        assert len(outcomes) >= 3 and outcomes[-1].evaluation
        first, changed = drawn_and_changing(page, LEARNING, seconds=3.0)
        assert first["ink"] > 150
        for title in CONTROLS[:2]:
            first, changed = drawn_and_changing(page, title)
            assert changed, f"replay: {title} did not change"
        assert app.errors == []
        page.close()
    finally:
        app.stop()


def test_no_request_leaves_loopback(run):
    urls = run["browser"].requests
    assert urls
    for url in urls:
        parsed = urlparse(url)
        if parsed.scheme in ("data", "blob"):
            continue
        assert parsed.hostname == "127.0.0.1", f"request to {url}"
