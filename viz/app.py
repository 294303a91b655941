"""The viser app: the walker in 3D (:mod:`viz.scene`) beside its energy exchange (:mod:`viz.plots`:
Eq. 18 against E* of Eq. 19, and Fig. 6), the learning curve (Fig. 7), the control space (Eq. 24-30)
and the gait on the walker (swing reference Eq. 12-13, the plan of Eq. 1-2; :mod:`viz.teaching`),
fed by a :class:`viz.sources.Source`, with start / pause / reset, source, gait speed and camera
follow controls.

Layout: left, the controls above the learning panel; right, the control-space panel above the
energy plots; the 3D view between.

The gait-speed slider sets ``v_p`` and so the target ``E* = m |g| L_stan + 0.5 m v_p**2`` (Eq. 19,
``eed.energy.target_energy``); a producer learns about it through the ``on_gait_speed`` callback.

Threads: producers push frames into a source and never wait; one viewer thread pulls them
(:meth:`ViewerApp._tick`), poses the scene up to :data:`SCENE_HZ` times a second, sends the plots'
data :data:`PLOT_HZ` times a second and the text lines (status, the control-space notes)
:data:`TEXT_HZ` times a second, each refresh as one message batch. GUI callbacks run on viser's
thread pool; their exceptions (which viser only prints) are captured in :attr:`ViewerApp.errors`.

A red E-STOP button heads the controls when the app is given an ``estop`` (:mod:`viz.estop`): it
engages the producer's e-stop (the safety layer's switch on a robot, a halt in the simulation), the
line under it shows the state (also when the e-stop was engaged elsewhere, e.g. the keyboard) and
a Re-arm button appears.
"""

from __future__ import annotations

import ipaddress
import socket
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Mapping

import numpy as np

from eed.energy import target_energy
from eed.params import GaitParams, RobotParams
from viz.estop import EStop, estop_markdown
from viz.plots import EnergyPlots
from viz.scene import MujocoScene
from viz.sources import ReplaySource, Source, ViewFrame
from viz.teaching import TeachingPanels

CAMERA_OFFSET = np.array([0.35, -1.6, 0.35])
"""Side view: camera position relative to the point it looks at (m)."""
CAMERA_TARGET_Z = 0.3
FOLLOW_STEP = 0.05
"""Camera follow moves the camera when the CoM has moved this far in x (m): each move is a separate
message batch per client, so moving it every frame doubled the batches the browser handled."""
LEFT_WIDTH, RIGHT_WIDTH = 330, 440
"""px: the docked columns (the 3D view gets the rest)."""
LOOPBACK_NAMES = ("localhost", "localhost.localdomain", "ip6-localhost")
SCENE_HZ = 20.0
"""Scene (pose) updates per second at most. viser's page renders continuously while poses arrive
more than 4 times a second (it keeps drawing 250 ms after each), so this sets the poses the page
handles, not how often it draws."""
PLOT_HZ = 5.0
"""Plot data sent per second (energy and control-space plots; the learning panel:
:data:`viz.teaching.LEARNING_HZ`). Each plot update is a redraw of its canvas in the page's main
thread; in chromium without a GPU, plots and text together took about as much CPU as the 3D view
(measured at load 2-3, viz/README.md)."""
TEXT_HZ = 2.0
"""Updates per second of the text lines (status, the control-space notes): each is a markdown
re-render and re-layout in the page."""


def is_loopback(host: str) -> bool:
    """True if ``host`` only accepts connections from this machine (127.0.0.0/8, ::1, localhost)."""
    if host.lower() in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        try:
            return all(ipaddress.ip_address(info[4][0]).is_loopback
                       for info in socket.getaddrinfo(host, None))
        except (socket.gaierror, ValueError):
            return False


def _viser_prints_to_stderr() -> None:
    """viser prints its address panel and "Server stopped" with rich's global console, on stdout
    whatever ``verbose`` says; send them to stderr, so that a command's stdout stays its own (the JSON
    of ``--json``). We print the URL ourselves."""
    import rich

    rich.reconfigure(stderr=True)


def host_warning(host: str) -> str | None:
    """The warning printed when the viewer binds a non-loopback address (None for loopback)."""
    if is_loopback(host):
        return None
    return (f"WARNING: binding the viewer to {host!r}: anyone who can reach this machine on that "
            "address can see the run and press its buttons. The default is 127.0.0.1.")


def target_energy_at(v_p: float, robot: RobotParams = RobotParams(),
                     gait: GaitParams = GaitParams()) -> float:
    """Eq. (19) ``E* = m |g| L_stan + 0.5 m v_p**2`` at gait speed ``v_p`` (m/s)."""
    return float(target_energy(robot, gait.with_speed(v_p)))


class ViewerApp:
    """``ViewerApp(model, source).start()`` serves the page; ``run(max_seconds)`` blocks.

    ``source`` is one :class:`Source` or a ``{name: Source}`` mapping (the GUI's source dropdown).
    ``on_gait_speed(v_p)`` is called when the slider moves (from viser's thread: keep it short).
    """

    def __init__(self, model, source: Source | Mapping[str, Source], *, host: str = "127.0.0.1",
                 port: int = 8080, on_gait_speed: Callable[[float], None] | None = None,
                 v_p: float = GaitParams().v_p, scene_hz: float = SCENE_HZ, plot_hz: float = PLOT_HZ,
                 text_hz: float = TEXT_HZ,
                 follow: bool = True, window: int = 400, verbose: bool = True,
                 estop: EStop | None = None) -> None:
        self.model = model
        self.sources: dict[str, Source] = (dict(source) if isinstance(source, Mapping)
                                           else {source.name: source})
        if not self.sources:
            raise ValueError("ViewerApp needs at least one source")
        self.source_name = next(iter(self.sources))
        self.host, self.requested_port = host, port
        self.on_gait_speed = on_gait_speed
        self.v_p = float(v_p)
        self.scene_hz, self.plot_hz, self.text_hz = scene_hz, plot_hz, text_hz
        self.follow = follow
        self.window = window
        self.verbose = verbose
        self.errors: list[str] = []
        self.estop = estop
        self._estop_shown: bool | None = None
        self._estop_lock = threading.Lock()
        self.frames_received = 0
        self.scene_updates = 0
        self.last_frame: ViewFrame | None = None
        self.update_times: deque[float] = deque(maxlen=20_000)
        """``time.perf_counter()`` of the last scene updates (poses sent)."""
        self.tick_times: deque[float] = deque(maxlen=10_000)
        """Wall time of the viewer's last ticks, s."""
        self.tick_log: deque[tuple[float, float, float]] = deque(maxlen=10_000)
        """``(perf_counter at start, wall s, thread CPU s)`` of the viewer's last ticks."""
        self.cpu_s = 0.0
        """CPU time the viewer thread spent in its ticks (poll, scene, plots), s."""
        self.server = None
        self._stop = threading.Event()
        self._stop_lock = threading.Lock()
        self._view_lock = threading.RLock()  # one tick, or one GUI action on plots/scene, at a time
        self._stopped = False
        self._thread: threading.Thread | None = None
        self._follow_x: float | None = None
        self._plot_dirty = True
        self._last_plot = 0.0
        self._text_dirty = True
        self._last_text = 0.0

    # -- lifecycle -----------------------------------------------------------------------------
    @property
    def source(self) -> Source:
        return self.sources[self.source_name]

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = self.host if self.host not in ("0.0.0.0", "::") else "127.0.0.1"
        return f"http://{host}:{self.port}"

    def start(self) -> "ViewerApp":
        import viser

        warning = host_warning(self.host)
        if warning:
            print(warning, file=sys.stderr)
        _viser_prints_to_stderr()
        self.server = viser.ViserServer(host=self.host, port=self.requested_port, verbose=False)
        # Software WebGL: no HDRI and no shadows cut the first frame from 5-7 s to ~1 s.
        self.server.scene.configure_environment_map(hdri=None)
        self.server.scene.configure_default_lights(cast_shadow=False)
        self.server.scene.add_light_hemisphere("/light_sky", sky_color=(255, 255, 255),
                                               ground_color=(120, 120, 110), intensity=1.2)
        self.server.gui.configure_theme(control_width="large", show_share_button=False)
        self.server.initial_camera.position = CAMERA_OFFSET + (0.0, 0.0, CAMERA_TARGET_Z)
        self.server.initial_camera.look_at = (0.0, 0.0, CAMERA_TARGET_Z)
        self.server.on_client_connect(self._guard("connect", lambda client: self._place_camera(
            client, 0.0 if self._follow_x is None else self._follow_x)))
        self.scene = MujocoScene(self.server, self.model)
        self._build_gui()
        self._thread = threading.Thread(target=self._loop, name="eed-viewer", daemon=True)
        self._thread.start()
        if self.verbose:
            print(f"eed viewer: {self.url}  (source: {self.source_name})", flush=True)
        return self

    def run(self, max_seconds: float | None = None) -> int:
        """Serve until ``max_seconds`` pass (None: until Ctrl-C); 1 if an error was captured."""
        if self.server is None:
            self.start()
        deadline = None if max_seconds is None else time.monotonic() + max_seconds
        try:
            while not self._stop.is_set() and (deadline is None or time.monotonic() < deadline):
                time.sleep(0.05)
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()
        for err in self.errors:
            print(f"eed viewer: captured error:\n{err}", file=sys.stderr)
        return 1 if self.errors else 0

    def stop(self) -> None:
        """Stop the viewer thread, then the server (idempotent)."""
        with self._stop_lock:
            if self._stopped:
                return
            self._stopped = True
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        if self.server is not None:
            self.server.stop()

    def stats(self) -> dict:
        """Counters and time stamps (``time.perf_counter``, comparable across processes on Linux)
        for benchmarks: scene updates, ticks ``(start, wall, cpu)``, errors."""
        return {"scene_updates": self.scene_updates, "frames_received": self.frames_received,
                "update_times": list(self.update_times), "tick_log": list(self.tick_log),
                "errors": list(self.errors), "clients": len(self.server.get_clients()) if self.server else 0}

    # -- errors --------------------------------------------------------------------------------
    def _record_error(self, where: str) -> None:
        text = f"{where}: {traceback.format_exc()}"
        self.errors.append(text)
        self._text_dirty = True  # the status line shows it at the next refresh
        print(f"eed viewer: error in {text}", file=sys.stderr)

    def _guard(self, where: str, fn: Callable) -> Callable:
        """Wrap a GUI callback so its exception is recorded, not just printed by viser."""
        def wrapped(event) -> None:
            try:
                fn(event)
            except Exception:
                self._record_error(where)
        return wrapped

    # -- GUI -----------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        self.gui_estop = gui.add_button("E-STOP", color="red", icon="hand-stop",
                                        disabled=self.estop is None,
                                        hint="operator emergency stop (latched until re-armed)")
        self.gui_estop.on_click(self._guard("estop", self._on_estop))
        self.gui_rearm = gui.add_button("Re-arm", color="gray", visible=False,
                                        hint="the robot / simulation is safe: release the e-stop")
        self.gui_rearm.on_click(self._guard("rearm", self._on_rearm))
        self.gui_estop_state = gui.add_markdown(estop_markdown(self.estop))
        gui.add_markdown("**eed** live view: walker and energy exchange (Eq. 18 vs E*, Eq. 19)")
        self.gui_source = gui.add_dropdown("source", tuple(self.sources), initial_value=self.source_name)
        self.gui_source.on_update(self._guard("source", self._on_source))
        self.gui_control = gui.add_button_group("run", ("Start", "Pause", "Reset"))
        self.gui_control.on_click(self._guard("run", self._on_control))
        self.gui_state = gui.add_markdown(self._state_text())
        self.gui_speed = gui.add_slider("v_p (m/s)", min=0.0, max=1.0, step=0.05, initial_value=self.v_p)
        self.gui_speed.on_update(self._guard("v_p", self._on_speed))
        self.gui_estar = gui.add_markdown(self._estar_text())
        self.gui_follow = gui.add_checkbox("camera follow", initial_value=self.follow)
        self.gui_follow.on_update(self._guard("follow", self._on_follow))
        self.gui_scrub = gui.add_slider("scrub (step)", min=0, max=1, step=1, initial_value=0,
                                        visible=False)
        self.gui_scrub.on_update(self._guard("scrub", self._on_scrub))
        self._configure_scrub()
        self.gui_status = gui.add_markdown(EnergyPlots.status_markdown(None))
        gui.main_panel.dock_left()
        gui.main_panel.set_width(LEFT_WIDTH)
        self.learning_panel = gui.add_panel()
        self.learning_panel.dock_below(gui.main_panel)
        self.control_panel = gui.add_panel()
        self.control_panel.dock_right()
        self.control_panel.set_width(RIGHT_WIDTH)
        self.plot_panel = gui.add_panel()
        self.plot_panel.dock_below(self.control_panel)
        with self.plot_panel.add_tab("Energy (Eq. 18-19, Fig. 6)"):
            self.plots = EnergyPlots(gui, window=self.window, height=190)
        self.teaching = TeachingPanels(gui, self.scene,
                                       self.learning_panel.add_tab("Learning (Fig. 7)"),
                                       self.control_panel.add_tab("Control space (Eq. 24-30)"))
        self.teaching.use_source(self.source)

    def _state_text(self) -> str:
        state = "paused" if self.source.paused else "running"
        return f"source **{self.source_name}**: **{state}**"

    def _estar_text(self) -> str:
        note = "" if self.on_gait_speed is not None else " (display only: this source takes no speed)"
        return (f"target E* = {target_energy_at(self.v_p):.3f} J (Eq. 19, v_p = {self.v_p:.2f} m/s)"
                + note)

    def _configure_scrub(self) -> None:
        src = self.source
        if isinstance(src, ReplaySource):
            self.gui_scrub.max = max(src.n_steps - 1, 1)
            self.gui_scrub.visible = True
        else:
            self.gui_scrub.visible = False

    def _on_source(self, event) -> None:
        with self._view_lock:
            self.source_name = self.gui_source.value
            self._configure_scrub()
            self._clear()
            self.teaching.use_source(self.source)
        self.gui_state.content = self._state_text()

    def _on_control(self, event) -> None:
        action = self.gui_control.value
        {"Start": self.source.start, "Pause": self.source.pause, "Reset": self.source.reset}[action]()
        if action == "Reset":
            self._clear()
        self.gui_state.content = self._state_text()

    def _on_estop(self, event) -> None:
        if self.estop is None:
            return
        self.estop.trigger("viser page")
        self._show_estop()

    def _on_rearm(self, event) -> None:
        if self.estop is not None:
            self.estop.rearm()
        self._show_estop()

    def _show_estop(self) -> None:
        """Bring the e-stop line and the Re-arm button in line with the e-stop's state."""
        with self._estop_lock:
            engaged = bool(self.estop is not None and self.estop.engaged)
            if engaged == self._estop_shown:
                return
            self._estop_shown = engaged
            self.gui_estop_state.content = estop_markdown(self.estop)
            self.gui_rearm.visible = engaged

    def _on_speed(self, event) -> None:
        self.v_p = float(self.gui_speed.value)
        self.gui_estar.content = self._estar_text()
        if self.on_gait_speed is not None:
            self.on_gait_speed(self.v_p)

    def _on_follow(self, event) -> None:
        self.follow = bool(self.gui_follow.value)
        self._follow_x = None

    def _on_scrub(self, event) -> None:
        if event.client is None:  # our own progress update, not the user dragging
            return
        src = self.source
        if isinstance(src, ReplaySource):
            with self._view_lock:
                src.seek(int(self.gui_scrub.value))
                self._clear()
                self._show(src.peek())

    def _clear(self) -> None:
        with self._view_lock:
            self.plots.clear()
            self.teaching.clear()
            self.scene.clear_trails()
            self._plot_dirty = self._text_dirty = True

    # -- the viewer thread ---------------------------------------------------------------------
    def _loop(self) -> None:
        period = 1.0 / self.scene_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            t0, c0 = time.perf_counter(), time.thread_time()
            try:
                with self._view_lock:
                    self._tick()
            except Exception:
                self._record_error("viewer loop")
                if len(self.errors) > 20:
                    break
            wall, cpu = time.perf_counter() - t0, time.thread_time() - c0
            self.tick_times.append(wall)
            self.tick_log.append((t0, wall, cpu))
            self.cpu_s += cpu
            next_t += period
            delay = next_t - time.monotonic()
            if delay < 0:
                next_t = time.monotonic()
            self._stop.wait(max(delay, 0.0))

    def _tick(self) -> None:
        self._show_estop()  # it may have been engaged elsewhere (keyboard, code): show it
        frames = self.source.poll()
        if frames:
            prev = self.last_frame
            for frame in frames:
                if prev is not None and (frame.trial != prev.trial or frame.t < prev.t):
                    self.scene.clear_trails()
                self.plots.push(frame)
                self.teaching.push(frame)
                prev = frame
            self.frames_received += len(frames)
            self._show(frames[-1])
            self._plot_dirty = self._text_dirty = True
        now = time.monotonic()
        plots = self._plot_dirty and now - self._last_plot >= 1.0 / self.plot_hz
        text = self._text_dirty and now - self._last_text >= 1.0 / self.text_hz
        if plots or text:
            with self.server.atomic():  # one message batch: one pass of the page's React and layout
                if plots:
                    src = self.source
                    if isinstance(src, ReplaySource):
                        self.gui_scrub.value = min(src.position, src.n_steps - 1)
                    self.plots.refresh()
                    self._last_plot, self._plot_dirty = now, False
                self.teaching.refresh(now, plots=plots, text=text)
                if text:
                    self.gui_status.content = EnergyPlots.status_markdown(self.last_frame,
                                                                          self._status_extra())
                    self._last_text, self._text_dirty = now, False

    def _status_extra(self) -> str:
        src = self.source
        extra = ""
        if isinstance(src, ReplaySource):
            extra = f"replay step {src.position}/{src.n_steps}"
        if self.errors:
            last = self.errors[-1].strip().splitlines()[-1]
            extra += f"  \n**{len(self.errors)} viewer error(s)**, last: `{last[:120]}`"
        return extra

    def _show(self, frame: ViewFrame | None) -> None:
        if frame is None:
            return
        self.last_frame = frame
        if frame.qpos is not None:
            com = self.scene.show_qpos(frame.qpos, frame.mocap_pos)
            with self.server.atomic():
                self.teaching.show(frame)
        elif frame.body_xpos is not None:
            com = self.scene.show_poses(frame.body_xpos, frame.body_xquat)
        else:
            return
        self.scene_updates += 1
        self.update_times.append(time.perf_counter())
        if self.follow:
            self._follow(com)

    def _follow(self, com: np.ndarray) -> None:
        """Keep every client's camera on a side view of the CoM, moving with it along x."""
        x = float(com[0])
        if self._follow_x is not None and abs(x - self._follow_x) < FOLLOW_STEP:
            return
        self._follow_x = x
        for client in self.server.get_clients().values():
            self._place_camera(client, x)

    def _place_camera(self, client, x: float = 0.0) -> None:
        target = np.array([x, 0.0, CAMERA_TARGET_Z])
        with client.atomic():  # position first: viser moves look_at along with a new position
            client.camera.position = target + CAMERA_OFFSET
            client.camera.look_at = target
