"""The viewer's e-stop without a browser: the latched simulation e-stop, the adapter over the
hardware safety layer's switch, the app's button callbacks and the live view's hold."""

import threading
import time
from types import SimpleNamespace

import pytest

from hardware.safety import EStopSwitch
from viz.estop import EStop, SimEStop, SwitchEStop, estop_for, estop_markdown
from viz.headless import wait_for
from viz.toy import start_demo


def test_sim_estop_latches_and_hold_blocks_until_rearmed():
    e = SimEStop()
    assert isinstance(e, EStop) and not e.engaged and e.hold() is False
    e.trigger("first")
    e.trigger("second")
    assert e.engaged and e.reason == "first" and e.count == 2
    released = []

    def producer():
        e.hold(poll=0.01)
        released.append(time.monotonic())

    th = threading.Thread(target=producer)
    th.start()
    time.sleep(0.2)
    assert released == [] and th.is_alive(), "hold() returned while engaged"
    t_rearm = time.monotonic()
    e.rearm()
    th.join(2.0)
    assert released and released[0] >= t_rearm and not e.engaged and e.reason is None
    assert e.holds == 1


def test_sim_estop_hold_gives_up():
    e = SimEStop()
    e.trigger()
    t0 = time.monotonic()
    assert e.hold(give_up=lambda: time.monotonic() - t0 > 0.1, poll=0.01) is True
    assert 0.1 <= time.monotonic() - t0 < 1.0 and e.engaged


def test_switch_estop_drives_the_safety_layer_switch():
    switch = EStopSwitch()
    env = SimpleNamespace(robot=SimpleNamespace(switch=switch))
    e = estop_for(env)
    assert isinstance(e, SwitchEStop) and e.halts_loop is False
    e.trigger("viser page")
    assert switch.engaged and switch.reason == "viser page" and e.count == 1
    assert e.hold() is False                 # the safety layer holds the robot, not the viewer
    assert "robot holds zero velocity" in estop_markdown(e)
    e.rearm()
    assert not switch.engaged and not e.engaged
    assert isinstance(estop_for(SimpleNamespace(model=None)), SimEStop)
    with pytest.raises(TypeError):
        SwitchEStop(object())


def test_app_estop_button_halts_the_demo_and_rearm_resumes():
    demo = start_demo()
    app, producer, walker = demo.app, demo.producer, demo.walker
    try:
        assert wait_for(lambda: app.frames_received > 5)
        assert "armed" in app.gui_estop_state.content and not app.gui_rearm.visible
        assert app.gui_estop.color == "red" and not app.gui_estop.disabled
        app._on_estop(None)                       # what the button's click runs
        assert producer.estop.engaged and producer.estop.reason == "viser page"
        assert "E-STOP ENGAGED" in app.gui_estop_state.content and app.gui_rearm.visible
        time.sleep(0.15)                          # a step in flight finishes
        t_halted = float(walker.data.time)
        time.sleep(0.4)
        assert float(walker.data.time) == t_halted, "the walker moved while e-stopped"
        app._on_rearm(None)
        assert not producer.estop.engaged and not app.gui_rearm.visible
        assert wait_for(lambda: float(walker.data.time) > t_halted + 0.1, timeout=5)
        assert app.errors == [] and producer.error is None
    finally:
        demo.stop()


def test_app_shows_an_estop_engaged_elsewhere():
    demo = start_demo()
    try:
        demo.producer.estop.trigger("keyboard")   # not from the page
        assert wait_for(lambda: "keyboard" in demo.app.gui_estop_state.content, timeout=5)
        assert demo.app.gui_rearm.visible
    finally:
        demo.stop()


def test_app_without_estop_disables_the_button():
    from viz.app import ViewerApp
    from viz.sources import QueueSource
    from viz.toy import toy_model

    app = ViewerApp(toy_model(), QueueSource(), port=0, verbose=False).start()
    try:
        assert app.gui_estop.disabled and "not available" in app.gui_estop_state.content
        app._on_estop(None)                       # harmless
        assert app.errors == []
    finally:
        app.stop()


def test_live_view_hold_halts_the_loop_until_rearm_or_expiry():
    from viz.live import LiveView

    view = LiveView(None, port=0, verbose=False, max_seconds=1.0)
    try:
        assert isinstance(view.estop, SimEStop) and view.hold() is False
        view.app._on_estop(None)
        t0 = time.monotonic()
        assert view.hold() is True                # blocks until --max-seconds runs out
        assert view.expired and 0.5 < time.monotonic() - t0 < 3.0
    finally:
        view.stop()
