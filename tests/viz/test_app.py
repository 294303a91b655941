"""The app without a browser: host policy, E* of the speed slider, captured callback errors,
ports, and ``eed view`` ending by itself."""

import math
import socket
import time

import numpy as np
import pytest

from eed.cli import main as eed_main
from viz.app import ViewerApp, host_warning, is_loopback, target_energy_at
from viz.sources import QueueSource, ReplaySource, ReplayWriter
from viz.headless import wait_for
from viz.toy import TOY_WALKER_XML, ToyWalker, start_demo, toy_model


@pytest.mark.parametrize("host", ["127.0.0.1", "127.0.0.2", "localhost", "::1"])
def test_loopback_hosts_do_not_warn(host):
    assert is_loopback(host) and host_warning(host) is None


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.5", "::", "no-such-host.invalid"])
def test_other_hosts_warn(host):
    assert not is_loopback(host)
    assert "WARNING" in host_warning(host) and host in host_warning(host)


def test_target_energy_of_the_speed_slider():
    # Eq. (19): E* = m g L_stan + 0.5 m v_p^2, L_stan = 0.5 cos(14 deg), m = 11.25, g = 9.81
    L_stan = 0.5 * math.cos(math.radians(14))
    for v_p in (0.0, 0.4, 0.8):
        assert target_energy_at(v_p) == pytest.approx(11.25 * 9.81 * L_stan + 0.5 * 11.25 * v_p**2)
    assert target_energy_at(0.4) == pytest.approx(54.442, abs=1e-3)


@pytest.fixture
def live_app():
    demo = start_demo()
    yield demo.app, demo.source, demo.speeds, demo.producer
    demo.stop()


def test_live_app_pulls_frames_and_the_speed_reaches_the_producer(live_app):
    app, source, speeds, producer = live_app
    assert app.url.startswith("http://127.0.0.1:") and app.port > 0
    assert wait_for(lambda: app.frames_received >= 20 and app.plots.refreshes >= 2)
    assert app.scene_updates > 0 and app.errors == []
    assert app.last_frame.E_star == pytest.approx(target_energy_at(0.4))
    app.gui_speed.value = 0.6                      # as if moved in the browser
    assert speeds == [0.6]
    assert f"E* = {target_energy_at(0.6):.3f} J" in app.gui_estar.content
    assert producer.error is None and source.dropped == 0


def test_callback_exceptions_are_captured(live_app):
    app, *_ = live_app

    def broken(v_p):
        raise RuntimeError("producer rejected the speed")

    app.on_gait_speed = broken
    app.gui_speed.value = 0.7
    assert len(app.errors) == 1 and "producer rejected the speed" in app.errors[0]
    # and shown on the page, not only printed
    assert wait_for(lambda: "1 viewer error(s)" in app.gui_status.content, timeout=3)
    assert "producer rejected the speed" in app.gui_status.content


def test_pause_freezes_the_view_but_not_the_producer(live_app):
    app, source, _, producer = live_app
    assert wait_for(lambda: app.frames_received > 5)
    app.gui_control.value = "Pause"                # button groups run their callbacks on assignment
    assert source.paused and "paused" in app.gui_state.content
    time.sleep(0.1)
    shown, produced = app.frames_received, len(producer.step_times)
    time.sleep(0.4)
    assert app.frames_received == shown
    assert len(producer.step_times) >= produced + 8  # 40 Hz on: 0.4 s is 16 steps
    app.gui_control.value = "Start"
    assert wait_for(lambda: app.frames_received > shown)


def test_busy_port_moves_and_is_reported():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        app = ViewerApp(toy_model(), QueueSource(), port=port, verbose=False).start()
        try:
            assert app.port != port and app.url.endswith(f":{app.port}")
        finally:
            app.stop()


def test_the_viewer_leaves_stdout_to_the_command(capsys):
    # viser prints an address panel and "Server stopped" on stdout; `--json` commands need it clean
    app = ViewerApp(toy_model(), QueueSource(), port=0, verbose=False).start()
    app.stop()
    time.sleep(0.2)  # "Server stopped" comes from the server's thread
    out, err = capsys.readouterr()
    assert out == "" and "viser" in err


def write_toy_run(run_dir, steps=40):
    walker = ToyWalker()
    writer = ReplayWriter(run_dir, dt=walker.dt, model_xml=TOY_WALKER_XML, prediction="persistence")
    for _ in range(steps):
        walker.step()
        writer.add(walker.frame())
    writer.end_trial()


def test_eed_view_replay_ends_by_itself(tmp_path, capsys):
    write_toy_run(tmp_path)
    t0 = time.monotonic()
    code = eed_main(["view", "--replay", str(tmp_path), "--port", "0", "--max-seconds", "1.5"])
    elapsed = time.monotonic() - t0
    out = capsys.readouterr()
    assert code == 0 and 1.4 < elapsed < 6.0
    assert "http://127.0.0.1:" in out.out and "WARNING" not in out.err


def test_eed_view_warns_off_loopback_and_rejects_bad_dirs(tmp_path, capsys, monkeypatch):
    assert eed_main(["view", "--replay", str(tmp_path), "--port", "0"]) == 2
    assert "no trial_" in capsys.readouterr().err
    write_toy_run(tmp_path, steps=5)
    # The warning path, without opening a port to the network in a test: pretend 127.0.0.1 is not
    # loopback (host_warning itself is tested above with real addresses).
    monkeypatch.setattr("viz.app.is_loopback", lambda host: False)
    code = eed_main(["view", "--replay", str(tmp_path), "--port", "0", "--max-seconds", "0.3"])
    assert code == 0 and "WARNING" in capsys.readouterr().err


def test_replay_app_scrub_slider_tracks_the_position(tmp_path):
    write_toy_run(tmp_path, steps=40)
    source = ReplaySource(tmp_path, speed=4.0)
    app = ViewerApp(toy_model(), source, port=0, verbose=False).start()
    try:
        assert app.gui_scrub.visible and app.gui_scrub.max == 39
        assert wait_for(lambda: source.position == 40)   # 1 s of run at 4x
        assert wait_for(lambda: app.gui_scrub.value == 39)
        assert app.frames_received == 40 and app.errors == []
        np.testing.assert_allclose(app.last_frame.t, source.frame_at(39).t)
    finally:
        app.stop()


def test_plots_stay_hidden_until_there_is_something_to_draw():
    # viser's uPlot never draws after receiving empty data: the app must not send any
    from viz.sources import ViewFrame, energies_dict

    source = QueueSource("manual")
    app = ViewerApp(toy_model(), source, port=0, verbose=False).start()
    try:
        time.sleep(0.2)
        assert not app.plots.exchange.visible and "waiting" in app.plots.note.content
        for i in range(3):   # frames without predictions (e.g. a hardware stream)
            source.push(ViewFrame(t=i * 0.025, energies=energies_dict([50, 0, 0, 1], 54.4)))
        assert wait_for(lambda: app.plots.exchange.visible)
        assert not app.plots.prediction.visible and "no pMPC predictions" in app.plots.note.content
        np.testing.assert_allclose(app.plots.exchange.data[0], [0, 0.025, 0.05])
        np.testing.assert_allclose(app.plots.exchange.data[5], 51.0)   # 1^T E
    finally:
        app.stop()


def test_eed_view_demo_ends_by_itself(capsys):
    assert eed_main(["view", "--demo", "--port", "0", "--max-seconds", "1"]) == 0
    assert "eed viewer: http://127.0.0.1:" in capsys.readouterr().out


@pytest.mark.smoke
def test_bench_view_prints_json_with_both_variants(capsys):
    import json

    assert eed_main(["bench", "view", "--walker", "toy", "--seconds", "0.4", "--json"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(report["results"]) == {"none", "viewer"}
    for variant in report["results"].values():
        assert variant["paced"]["steps"] >= 8 and variant["max"]["steps_per_s"] > 40
    assert report["results"]["viewer"]["viewer_errors"] == 0
    assert report["ratio_vs_none"]["viewer"]["paced_step_ms_mean"] > 0


def test_source_dropdown_and_scrub(tmp_path):
    from types import SimpleNamespace

    write_toy_run(tmp_path, steps=40)
    live, replay = QueueSource("live"), ReplaySource(tmp_path)
    app = ViewerApp(toy_model(), {"live": live, "replay": replay}, port=0, verbose=False).start()
    try:
        assert app.source is live and not app.gui_scrub.visible
        app.gui_source.value = "replay"                # as if chosen in the browser
        assert app.source is replay and app.gui_scrub.visible and "replay" in app.gui_state.content
        app.gui_control.value = "Pause"
        assert replay.paused and not live.paused
        before = replay.position                       # paused: does not move by itself
        app.gui_scrub.value = 30 if before != 30 else 31  # a server-side assignment is not a scrub
        assert replay.position == before
        app._on_scrub(SimpleNamespace(client=object()))  # a browser drag
        assert replay.position == 30
        assert app.last_frame.t == pytest.approx(replay.frame_at(30).t)
        assert app.errors == []
    finally:
        app.stop()
