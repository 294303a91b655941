"""The control-space panel (Eq. 24-30) in a real browser (Debian's chromium, headless, software
WebGL): its plots keep their data in view while trials restart, and each method's control space is
shown as the method has it -- "no box: u = u*" for No pMPC (``control_space="none"``), the
actuators' range for standard pMPC (``control_space="full"``)."""

import tempfile
import threading
import time
from contextlib import contextmanager

import numpy as np
import pytest

from viz.headless import (HeadlessBrowser, chromium_available, close_notifications, shows_its_data,
                          uplot_state, wait_for)

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not chromium_available(),
                       reason="/usr/bin/chromium missing: run `bash scripts/install-browser.sh`"),
]
VIEWPORT = {"width": 1600, "height": 1000}   # every panel in view
CONTROLS = ("DS: phi_sup_dot", "SS: phi_swg_dot", "SS: psi_swg_dot")


@pytest.fixture(scope="module")
def browser():
    with HeadlessBrowser(viewport=VIEWPORT) as b:
        yield b


def open_page(browser, app_or_view):
    page = browser.context.new_page()
    page.goto(app_or_view.url, timeout=30_000)
    clients = getattr(app_or_view, "server", None) or app_or_view.app.server
    assert wait_for(lambda: len(clients.get_clients()) >= 1, timeout=40)
    close_notifications(page)
    return page


def test_control_plots_keep_their_data_in_view_across_trials(browser):
    # A producer at 4x real time whose trials last 3 s and whose DS controls change their size
    # every second (the y range moves, the chart is rebuilt): what a live learning run does.
    from eed.sim import WalkerEnv
    from viz.app import ViewerApp
    from viz.sources import QueueSource, ViewFrame, energies_dict

    env = WalkerEnv()
    env.reset(seed=0)
    source = QueueSource("synthetic")
    app = ViewerApp(env.model, source, port=0, verbose=False).start()
    stop = threading.Event()
    rng = np.random.default_rng(0)

    def produce():
        t, trial, k = 0.0, 0, 0
        while not stop.is_set():
            ds = k % 16 < 3
            size = 1.0 + 4.0 * ((k // 40) % 3)
            u = np.array([-size * rng.random(), np.nan]) if ds else rng.normal(0.0, 0.5, 2)
            source.push(ViewFrame(t=t, energies=energies_dict([50.0, 1, 2, 3], 54.4),
                                  phase="DS" if ds else "SS", trial=trial, qpos=env.data.qpos,
                                  source=int(rng.integers(0, 3)), u=u, u_star=u + 0.1,
                                  box_lo=u - 0.9, box_hi=u + 1.1, support=0))
            k, t = k + 1, t + 0.025
            if t > 3.0:
                t, trial = 0.0, trial + 1
            time.sleep(0.025 / 4)

    page = open_page(browser, app)
    producer = threading.Thread(target=produce, daemon=True)
    producer.start()
    try:
        assert wait_for(lambda: all(uplot_state(page, c) for c in CONTROLS), timeout=30)
        off = {c: 0 for c in CONTROLS}
        end, samples = time.monotonic() + 8.0, 0
        while time.monotonic() < end:
            time.sleep(0.4)
            samples += 1
            for c in CONTROLS:
                state = uplot_state(page, c)
                if state is not None and len(state["data"][0]) > 2 and not shows_its_data(state):
                    off[c] += 1
        assert app.teaching.controls.version > 0 and app.errors == []
        assert off == {c: 0 for c in CONTROLS}, f"samples with the x window off the data, of {samples}"
    finally:
        stop.set()
        producer.join(2)
        page.close()
        app.stop()


@contextmanager
def method_run(browser, control_space, steps=240):
    """A learning run of ``control_space`` (a few seconds of samples) pushing to a live view that
    a page shows; yields ``(view, page)`` while it runs, and stops it after ``steps`` steps."""
    from eed.learning.config import LearnConfig
    from eed.learning.mbrl import Learner
    from eed.learning.rundir import RunDir
    from eed.options import controls
    from viz.live import LiveView

    view = LiveView(port=0, verbose=False)
    config = LearnConfig(samples_s=4.0, control_space=control_space)
    state = {"n": 0, "error": None}

    def on_step(record):
        view.push(record)
        state["n"] += 1
        time.sleep(0.01)
        if state["n"] >= steps:
            raise KeyboardInterrupt

    def learn():
        try:
            Learner(config, RunDir(tempfile.mkdtemp(prefix="eed-cs-")), env=view.env, progress=False,
                    on_step=on_step, controls=controls(config)).run()
        except KeyboardInterrupt:
            pass
        except Exception as exc:  # kept for the test to report
            state["error"] = exc

    page = open_page(browser, view)
    thread = threading.Thread(target=learn, name="learner", daemon=True)
    thread.start()
    try:
        yield view, page
        thread.join(60)
        assert state["error"] is None
        assert view.app.errors == []
    finally:
        page.close()
        view.stop()


def chart(page, title):
    return [np.array(s, dtype=float) for s in uplot_state(page, title)["data"]]


def test_no_pmpc_shows_no_box(browser):
    with method_run(browser, "none") as (view, page):
        page.get_by_text("phi_sup_dot: no box: u = u*", exact=False).wait_for(timeout=60_000)
        page.get_by_text("phi_swg_dot: no box: u = u*", exact=False).wait_for(timeout=60_000)
        _, lo, hi, u_star, *applied = chart(page, "DS: phi_sup_dot")
        ds = np.isfinite(lo)
        assert ds.any()
        np.testing.assert_allclose(hi[ds], lo[ds])             # the box is one point: u*
        np.testing.assert_allclose(u_star[ds], lo[ds])
        assert np.isfinite(applied[1]).any() and not np.isfinite(applied[0]).any()  # u*, no plan


def test_standard_pmpc_shows_the_actuator_range(browser):
    from eed.params import RobotParams

    u_max = RobotParams().u_max
    with method_run(browser, "full") as (view, page):
        # psi_swg_dot has no knee floor: its box is the whole range [-u_max, u_max]
        page.get_by_text(f"psi_swg_dot: on a bound", exact=False).wait_for(timeout=60_000)
        assert wait_for(lambda: f"box width {2 * u_max:.2f}"
                        in view.app.teaching.control_panel.notes["psi_swg_dot"].content, timeout=10)
        page.get_by_text(f"box width {2 * u_max:.2f}", exact=False).first.wait_for(timeout=10_000)
        _, lo, hi, *_ = chart(page, "SS: psi_swg_dot")
        ss = np.isfinite(lo)
        assert ss.any()
        np.testing.assert_allclose(lo[ss], -u_max)
        np.testing.assert_allclose(hi[ss], u_max)
