"""The viewer in a real browser (Debian's chromium, headless, software WebGL).

One browser and one app for the module: the toy producer (viz.toy) pushes frames at 40 Hz into a
QueueSource, the page shows them. Needs /usr/bin/chromium (``bash scripts/install-browser.sh``).
"""

import io
import time
from urllib.parse import urlparse

import numpy as np
import pytest

from viz.headless import (HeadlessBrowser, chromium_available, client_meter, close_notifications,
                          install_client_meter, page_clock, uplot_digest, wait_for)

ENERGY, FIG6 = "Energy exchange", "Actual vs predicted"
"""The energy plots' titles (the page has other plots too: learning, control space)."""

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not chromium_available(),
                       reason="/usr/bin/chromium missing: run `bash scripts/install-browser.sh`"),
]


@pytest.fixture(scope="module")
def viewer():
    from viz.toy import start_demo

    demo = start_demo()
    app, source, producer, speeds = demo.app, demo.source, demo.producer, demo.speeds
    with HeadlessBrowser() as browser:
        install_client_meter(browser.context)
        page = browser.open(app.url)
        connected = wait_for(lambda: len(app.server.get_clients()) == 1, timeout=40)
        page.wait_for_function("document.querySelectorAll('.uplot canvas').length >= 2",
                               timeout=30_000)
        close_notifications(page)
        yield dict(app=app, source=source, page=page, browser=browser, producer=producer,
                   speeds=speeds, connected=connected)
    demo.stop()


def test_client_connects_with_webgl(viewer):
    # viser registers the client only once its WebGL canvas works
    assert viewer["connected"] and len(viewer["app"].server.get_clients()) == 1
    assert any("WebGL support: true" in line for line in viewer["browser"].console)


def test_server_side_render_is_not_blank(viewer):
    client = next(iter(viewer["app"].server.get_clients().values()))
    # the walker is drawn: some pixels are far from the light background and grid. The camera
    # follows the walker in 5 cm steps, so under load one render can catch the walker half out of
    # view: up to three renders, each judged by the same thresholds.
    darks = []
    for _ in range(3):
        image = client.get_render(240, 320, timeout=20)
        assert image.shape == (240, 320, 3)
        assert float(image.std()) > 5.0
        darks.append(float((image.astype(int).sum(axis=2) < 300).mean()))
        if darks[-1] > 0.002:
            break
        time.sleep(1.0)
    assert darks[-1] > 0.002, f"only {[f'{d:.4%}' for d in darks]} dark pixels: the walker is not in view"


def test_client_meter_counts_what_the_page_receives_and_draws(viewer):
    # the toy walks all the time: the page gets pose batches and draws new frames; a render counts
    # as distinct only after a pose batch, so there are never more distinct frames than either
    page = viewer["page"]
    t0 = page_clock(page)
    time.sleep(1.5)
    rates = client_meter(page, t0)
    assert rates["seconds"] == pytest.approx(1.5, abs=0.5)
    assert rates["pose_batches_per_s"] > 3 and rates["renders_per_s"] > 3, rates
    assert 0 < rates["distinct_frames_per_s"] <= min(rates["renders_per_s"],
                                                     rates["pose_batches_per_s"]), rates
    assert rates["messages_per_pose_batch"] >= 2   # position + orientation of a moved body


def test_energy_plot_changes_while_running_and_freezes_while_paused(viewer):
    page, app, source = viewer["page"], viewer["app"], viewer["source"]
    first = wait_for(lambda: (d := uplot_digest(page, ENERGY)) and d["ink"] > 500 and d)
    assert first, "the energy plot has no lines"
    time.sleep(0.6)
    second = uplot_digest(page, ENERGY)
    assert second["hash"] != first["hash"], "the plot did not change while running"
    pred = uplot_digest(page, FIG6)
    assert pred["ink"] > 500, "the Fig. 6 plot (actual vs predicted) is empty"

    page.get_by_role("button", name="Pause", exact=True).click()
    assert wait_for(lambda: source.paused, timeout=5), "the Pause click did not reach the server"
    time.sleep(0.6)  # let a refresh already in flight land
    frozen = uplot_digest(page, ENERGY)
    time.sleep(0.8)
    assert uplot_digest(page, ENERGY)["hash"] == frozen["hash"], "the plot changed while paused"
    assert "paused" in app.gui_state.content

    page.get_by_role("button", name="Start", exact=True).click()
    assert wait_for(lambda: not source.paused, timeout=5)
    assert wait_for(lambda: uplot_digest(page, ENERGY)["hash"] != frozen["hash"], timeout=5)


def test_speed_input_reaches_the_producer(viewer):
    page, app = viewer["page"], viewer["app"]
    box = page.locator(".mantine-NumberInput-input").first
    box.fill("0.6")
    box.press("Enter")
    box.blur()
    assert wait_for(lambda: viewer["speeds"] and viewer["speeds"][-1] == pytest.approx(0.6), 5)
    assert app.v_p == pytest.approx(0.6) and app.errors == []


def test_screenshot_shows_the_scene_and_plots(viewer, tmp_path):
    from PIL import Image

    png = viewer["page"].screenshot()
    image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    assert image.shape[:2] == (720, 1280)
    middle = image[:, 340:830]           # the 3D view between the two docked panels
    assert middle.std() > 10, "the 3D view is uniform"


def test_camera_follow_toggle(viewer):
    page, app, walker = viewer["page"], viewer["app"], viewer["producer"].walker
    client = next(iter(app.server.get_clients().values()))

    def com_x():
        return float(walker.data.subtree_com[1, 0])

    # following: the client's camera looks at the CoM's x (the client reports its camera with a
    # lag, so compare within 0.15 m) and moves with it
    assert wait_for(lambda: abs(client.camera.look_at[0] - com_x()) < 0.15, timeout=5)
    la0, x0 = float(client.camera.look_at[0]), com_x()
    assert wait_for(lambda: abs(com_x() - x0) > 0.2, timeout=10), "the toy did not move"
    assert wait_for(lambda: abs(float(client.camera.look_at[0]) - la0) > 0.1
                    and abs(client.camera.look_at[0] - com_x()) < 0.15, timeout=5)
    page.get_by_label("camera follow").click()
    assert wait_for(lambda: app.follow is False, timeout=5), "the checkbox click did not arrive"
    time.sleep(0.3)
    frozen = float(client.camera.look_at[0])
    x0 = com_x()
    assert wait_for(lambda: abs(com_x() - x0) > 0.1, timeout=10), "the toy did not move"
    assert float(client.camera.look_at[0]) == pytest.approx(frozen, abs=1e-6)
    page.get_by_label("camera follow").click()
    assert wait_for(lambda: app.follow, timeout=5)


def test_estop_button_halts_the_producer_and_rearm_resumes(viewer):
    page, app, producer = viewer["page"], viewer["app"], viewer["producer"]
    walker = producer.walker
    button = page.get_by_role("button", name="E-STOP", exact=True)
    assert button.is_visible() and button.is_enabled()
    rgb = page.evaluate("(el) => getComputedStyle(el).backgroundColor", button.element_handle())
    r, g, b = (int(float(v)) for v in rgb[rgb.index("(") + 1:rgb.index(")")].split(",")[:3])
    assert r > 150 and r > g + 60 and r > b + 60, f"the E-STOP button is not red: {rgb}"
    assert page.get_by_role("button", name="Re-arm", exact=True).count() == 0 or not \
        page.get_by_role("button", name="Re-arm", exact=True).is_visible()

    button.click()
    assert wait_for(lambda: producer.estop.engaged, timeout=5), "the E-STOP click did not arrive"
    assert producer.estop.reason == "viser page"
    page.get_by_text("E-STOP ENGAGED").wait_for(timeout=5000)   # the page shows the state
    time.sleep(0.2)
    # the samples counter, not data.time: the toy resets (time back to 0) when it falls or reaches the
    # plane's end, which made the resume check below flaky when a reset followed the Re-arm
    t_halted = walker.samples_s
    time.sleep(0.5)
    assert walker.samples_s == t_halted, "the walker moved while e-stopped"

    rearm = page.get_by_role("button", name="Re-arm", exact=True)
    rearm.wait_for(state="visible", timeout=5000)
    rearm.click()
    assert wait_for(lambda: not producer.estop.engaged, timeout=5), "the Re-arm click did not arrive"
    assert wait_for(lambda: walker.samples_s > t_halted + 0.1, timeout=5)
    page.get_by_text("e-stop: armed").wait_for(timeout=5000)
    assert app.errors == []


def test_estop_in_the_viewer_process_reaches_the_learning_side(viewer):
    """``eed learn --view``'s viewer runs in its own process: a click on its page engages the
    e-stop of the control loop's process, which halts there (``hold``) until Re-arm."""
    import threading
    from types import SimpleNamespace

    from viz.process import ProcessLiveView
    from viz.toy import toy_model

    view = ProcessLiveView(SimpleNamespace(model=toy_model()), port=0, verbose=False)
    try:
        page = viewer["browser"].context.new_page()
        page.goto(view.url, timeout=30_000)
        assert wait_for(lambda: view.client_count() == 1, timeout=40)
        page.get_by_role("button", name="E-STOP", exact=True).click()
        assert wait_for(lambda: view.estop.engaged, timeout=5), "the click did not reach the loop"
        page.get_by_text("E-STOP ENGAGED").wait_for(timeout=5000)
        held = threading.Event()
        loop = threading.Thread(target=lambda: view.hold() and held.set())  # the control loop
        loop.start()
        time.sleep(0.3)
        assert loop.is_alive(), "the loop was not halted"
        page.get_by_role("button", name="Re-arm", exact=True).click()
        loop.join(5)
        assert held.is_set() and not view.estop.engaged
        page.close()
    finally:
        view.stop()


def test_replica_model_renders(viewer):
    """The MuJoCo replica (tendons, terrain tiles on mocap bodies) in a second page."""
    from viz.replica import ReplicaWalker
    from viz.toy import start_demo

    demo = start_demo(walker=ReplicaWalker("stand"), name="replica")
    try:
        page = viewer["browser"].context.new_page()
        page.goto(demo.app.url, timeout=30_000)
        assert wait_for(lambda: len(demo.app.server.get_clients()) == 1, timeout=40)
        client = next(iter(demo.app.server.get_clients().values()))
        assert wait_for(lambda: demo.app.scene_updates > 5, timeout=10)
        page.bring_to_front()  # headless chromium may not draw a page left behind the first one
        # a render can come before the second page has drawn its first frame (once seen in CI: all
        # white): up to three renders 1 s apart, each judged by the same thresholds
        seen = []
        for _ in range(3):
            image = client.get_render(240, 320, timeout=20)
            dark = float((image.astype(int).sum(axis=2) < 300).mean())
            seen.append((round(float(image.std()), 1), f"{dark:.4%}"))
            if image.std() > 5.0 and dark > 0.002:
                break
            time.sleep(1.0)
        assert image.std() > 5.0 and dark > 0.002, f"renders (std, dark pixels): {seen}"
        page.close()
    finally:
        demo.stop()


def test_no_request_leaves_loopback(viewer):
    # last in the module: covers every page load and request of the tests above
    urls = viewer["browser"].requests
    assert urls, "no request was recorded"
    for url in urls:
        parsed = urlparse(url)
        if parsed.scheme in ("data", "blob"):
            continue
        assert parsed.hostname == "127.0.0.1", f"request to {url}"
