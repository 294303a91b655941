"""Drive Debian's chromium headless with playwright, for the browser tests and ``eed bench view``.

Never downloads a browser (no ``playwright install``): it launches ``/usr/bin/chromium``
(``scripts/install-browser.sh`` installs it). The flags are the ones that gave working WebGL 2
through SwiftShader on this machine without a GPU (``/work/shared/design/viser-and-browser.md``).
"""

from __future__ import annotations

import os
import tempfile

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-quic",
    "--no-first-run", "--disable-background-networking", "--disable-component-update",
    "--disable-sync",
)
NO_MSAA_FLAGS = ("--webgl-msaa-sample-count=0", "--webgl-antialiasing-mode=none")
"""Chromium flags that turn WebGL multisampling off whatever the page asks for (``eed bench view``'s
``browser_noaa`` variant: does SwiftShader's per-frame cost sit in the MSAA resolve?)."""
VIEWPORT = {"width": 1280, "height": 720}  # smaller viewports let the WebGL notice block clicks


def wait_for(predicate, timeout: float = 10.0, step: float = 0.05):
    """Poll ``predicate()`` until it is truthy or ``timeout`` s pass; returns its last value."""
    import time

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(step)
    return predicate()


def chromium_available() -> bool:
    return os.access(CHROMIUM, os.X_OK)


class HeadlessBrowser:
    """``with HeadlessBrowser() as b: page = b.open(url)``; records every request URL.

    ``viewport`` (``{"width": w, "height": h}``, default :data:`VIEWPORT`) is the page size in CSS
    pixels (device scale factor 1); the 3D canvas is what the docked panels leave of it."""

    def __init__(self, executable: str = CHROMIUM, viewport: dict | None = None,
                 extra_args: tuple[str, ...] = ()) -> None:
        if not os.access(executable, os.X_OK):
            raise FileNotFoundError(f"{executable} is missing: run `bash scripts/install-browser.sh`")
        self.executable = executable
        self.viewport = dict(viewport or VIEWPORT)
        self.extra_args = tuple(extra_args)
        self.requests: list[str] = []
        self.console: list[str] = []

    def __enter__(self) -> "HeadlessBrowser":
        from playwright.sync_api import sync_playwright

        self._tmp = tempfile.TemporaryDirectory(prefix="eed-chromium-")
        self._pw = sync_playwright().start()
        self.context = self._pw.chromium.launch_persistent_context(
            self._tmp.name, executable_path=self.executable, headless=True,
            args=list(CHROMIUM_FLAGS) + list(self.extra_args), viewport=self.viewport)
        self.context.on("request", lambda req: self.requests.append(req.url))
        return self

    def processes(self) -> list[int]:
        """Pids of the chromium processes this browser started (descendants of this process)."""
        parents: dict[int, int] = {}
        names: dict[int, bytes] = {}
        for entry in os.listdir("/proc"):
            if not entry.isdigit():
                continue
            try:
                stat = open(f"/proc/{entry}/stat").read()
                names[int(entry)] = open(f"/proc/{entry}/cmdline", "rb").read().split(b"\0")[0]
            except OSError:
                continue
            parents[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
        me, out = os.getpid(), []
        for pid, exe in names.items():
            p, seen = pid, 0
            while p in parents and p != me and seen < 64:
                p, seen = parents[p], seen + 1
            if p == me and b"chrom" in exe:
                out.append(pid)
        return out

    def renice(self, niceness: int) -> int:
        """Lower the priority of every thread of the browser's processes (e.g. 19: the browser only
        gets the CPU the control loop leaves). Returns how many threads were changed."""
        n = 0
        for pid in self.processes():
            try:
                tids = os.listdir(f"/proc/{pid}/task")
            except OSError:
                continue
            for tid in tids:
                try:
                    os.setpriority(os.PRIO_PROCESS, int(tid), niceness)
                    n += 1
                except OSError:
                    pass
        return n

    def cpu_seconds(self) -> float:
        """User + system CPU time of the browser's processes so far, s."""
        total = 0.0
        for pid in self.processes():
            try:
                fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        return total

    def open(self, url: str, timeout_s: float = 30.0):
        page = self.context.pages[0] if self.context.pages else self.context.new_page()
        page.on("console", lambda msg: self.console.append(f"{msg.type}: {msg.text}"))
        page.goto(url, timeout=timeout_s * 1000)
        return page

    def __exit__(self, *exc) -> None:
        try:
            self.context.close()
        finally:
            self._pw.stop()
            self._tmp.cleanup()


CANVAS_DIGEST_JS = """(which) => {
  // which: the plot's index on the page, or the start of its title
  const c = typeof which === 'number' ? document.querySelectorAll('.uplot canvas')[which]
    : [...document.querySelectorAll('.uplot')].filter(
        (u) => (u.querySelector('.u-title')?.textContent || '').startsWith(which))
      .map((u) => u.querySelector('canvas'))[0];
  if (!c) return null;
  if (!c.width || !c.height) return {hash: 0, ink: 0, width: c.width, height: c.height};
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  let hash = 0, ink = 0;
  for (let i = 0; i < d.length; i += 4) {
    hash = (Math.imul(hash, 31) + d[i] * 3 + d[i + 1] * 5 + d[i + 2] * 7 + d[i + 3]) | 0;
    if (d[i + 3] > 0 && (d[i] < 200 || d[i + 1] < 200 || d[i + 2] < 200)) ink++;
  }
  return {hash: hash, ink: ink, width: c.width, height: c.height};
}"""
"""Page function: a hash of a uPlot canvas's pixels and how many are drawn (not white)."""


CLIENT_METER_JS = """(() => {
  // Installed before the page's scripts: counts what the viser client really receives and draws.
  const m = window.__eedMeter = {batches: [], renders: []};
  const Orig = window.Worker;
  window.Worker = class extends Orig {
    constructor(...args) {
      super(...args);
      this.addEventListener('message', (e) => {
        const d = e.data;
        if (!d || d.type !== 'message_batch') return;
        let pose = 0;
        for (const msg of d.messages)
          if (msg.type === 'SetPositionMessage' || msg.type === 'SetOrientationMessage') pose++;
        m.batches.push([performance.now(), d.messages.length, pose]);
      });
    }
  };
  for (const C of [window.WebGL2RenderingContext, window.WebGLRenderingContext]) {
    if (!C) continue;
    const clear = C.prototype.clear;
    C.prototype.clear = function (mask) {  // three.js clears once per rendered frame
      m.renders.push(performance.now());
      return clear.call(this, mask);
    };
  }
})();"""
"""Init script: records, in the page, every message batch the viser websocket worker hands to the
page (time, messages, pose messages) and every WebGL frame drawn (one ``clear`` per frame)."""


def parse_viewport(text: str) -> dict:
    """``"960x540"`` -> ``{"width": 960, "height": 540}``."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"a viewport is WIDTHxHEIGHT, e.g. 1280x720, not {text!r}") from None
    if w <= 0 or h <= 0:
        raise ValueError(f"a viewport needs a positive size, not {text!r}")
    return {"width": w, "height": h}


def with_pixel_ratio(url: str, ratio: float | None) -> str:
    """``url`` with viser's ``fixedDpr`` query parameter: the 3D canvas is drawn at ``ratio``
    device pixels per CSS pixel (viser otherwise adapts it between 0.75 and 1 x the screen's).
    ``None``: ``url`` unchanged."""
    if ratio is None:
        return url
    if not ratio > 0:
        raise ValueError(f"a pixel ratio must be positive, not {ratio!r}")
    from urllib.parse import urlsplit, urlunsplit

    parts = urlsplit(url)
    query = "&".join(q for q in (parts.query, f"fixedDpr={ratio:g}") if q)
    return urlunsplit((parts.scheme, parts.netloc, parts.path or "/", query, parts.fragment))


def canvas_size(page) -> list[int] | None:
    """``[width, height]`` in device pixels of the page's largest canvas outside the uPlot plots
    (viser's 3D view), or None."""
    return page.evaluate("""() => { let best = null;
      for (const c of document.querySelectorAll('canvas'))
        if (!c.closest('.uplot') && (!best || c.width * c.height > best[0] * best[1]))
          best = [c.width, c.height];
      return best; }""")


def install_client_meter(context) -> None:
    """Add :data:`CLIENT_METER_JS` to every page opened in ``context`` from now on."""
    context.add_init_script(CLIENT_METER_JS)


def client_meter(page, since_ms: float = 0.0, windows=None) -> dict:
    """Client-side rates from :data:`CLIENT_METER_JS` since ``since_ms`` (page clock, ms): pose
    batches received per second, WebGL frames rendered per second, and *distinct* scene frames
    rendered per second (renders with a pose batch received since the previous render). With
    ``windows`` (a list of ``(start_ms, end_ms)`` on the page clock, e.g. when the walker moved),
    the rates are over those windows only."""
    data = page.evaluate("(t0) => { const m = window.__eedMeter; if (!m) return null; "
                         "return {now: performance.now(), "
                         "batches: m.batches.filter(b => b[0] >= t0), "
                         "renders: m.renders.filter(r => r >= t0)}; }", since_ms)
    if data is None:
        raise RuntimeError("the client meter is not installed (install_client_meter before open)")
    return meter_rates(data["batches"], data["renders"],
                       windows if windows is not None else [(since_ms, data["now"])])


def meter_rates(batches, renders, windows) -> dict:
    """Rates per second of the ``windows`` (``(start_ms, end_ms)`` pairs) from batch rows
    ``(t_ms, n_messages, n_pose)`` and render times (ms): see :func:`client_meter`."""
    import numpy as np

    pose_t = np.array(sorted(b[0] for b in batches if b[2] > 0), dtype=float)
    batch_t = np.array(sorted(b[0] for b in batches), dtype=float)
    r = np.sort(np.asarray(renders, dtype=float))
    prev = np.concatenate(([-np.inf], r[:-1]))
    # a render shows a new pose if a pose batch landed in (previous render, this render]
    fresh = (np.searchsorted(pose_t, r, side="right") > np.searchsorted(pose_t, prev, side="right")
             if len(r) else np.zeros(0, bool))
    span = n_batch = n_pose = n_render = n_fresh = 0.0
    for a, b in windows:
        span += max(b - a, 0.0) / 1e3
        n_batch += np.count_nonzero((batch_t >= a) & (batch_t < b))
        n_pose += np.count_nonzero((pose_t >= a) & (pose_t < b))
        inside = (r >= a) & (r < b)
        n_render += np.count_nonzero(inside)
        n_fresh += np.count_nonzero(inside & fresh)
    span = max(span, 1e-9)
    pose_rows = [b[1] for b in batches if b[2] > 0]
    return {"seconds": round(span, 2), "batches_per_s": round(n_batch / span, 1),
            "pose_batches_per_s": round(n_pose / span, 1),
            "renders_per_s": round(n_render / span, 1),
            "distinct_frames_per_s": round(n_fresh / span, 1),
            "messages_per_pose_batch": round(float(np.mean(pose_rows)) if pose_rows else 0.0, 1)}


def flow_windows(stamps, max_gap: float = 0.1, min_len: float = 0.5) -> list[tuple[float, float]]:
    """``(start, end)`` spans (same clock as ``stamps``, s) where successive producer steps came
    less than ``max_gap`` s apart -- the walker was moving -- of at least ``min_len`` s."""
    import numpy as np

    t = np.sort(np.asarray(stamps, dtype=float))
    if len(t) < 2:
        return []
    breaks = np.flatnonzero(np.diff(t) >= max_gap)
    starts = np.concatenate(([0], breaks + 1))
    ends = np.concatenate((breaks, [len(t) - 1]))
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends) if t[b] - t[a] >= min_len]


def page_clock(page) -> float:
    """The page's ``performance.now()``, ms."""
    return float(page.evaluate("performance.now()"))


def uplot_digest(page, which: int | str = 0) -> dict | None:
    """``{hash, ink, width, height}`` of a uPlot canvas on the page: the ``which``-th, or the first
    whose title starts with ``which``; None if there is none."""
    return page.evaluate(CANVAS_DIGEST_JS, which)


UPLOT_STATE_JS = """(title) => {
  // viser registers each inline uPlot chart under window.__viserTestpoints.uplots
  const reg = window.__viserTestpoints?.uplots || {};
  for (const tp of Object.values(reg)) {
    const c = tp.chart;
    if (!(c.root.querySelector('.u-title')?.textContent || '').startsWith(title)) continue;
    const x = c.scales[Object.keys(c.scales)[0]];
    return {x_min: x.min ?? null, x_max: x.max ?? null,
            data: c.data.map((s) => Array.from(s, (v) => (Number.isFinite(v) ? v : null)))};
  }
  return null;
}"""
"""Page function: the x scale the chart shows and the data it holds (NaN as null)."""


def uplot_state(page, title: str) -> dict | None:
    """``{x_min, x_max, data}`` of the uPlot chart whose title starts with ``title``, as the page
    holds it: the x scale's shown range and the series (``None`` for NaN); None if there is none."""
    return page.evaluate(UPLOT_STATE_JS, title)


def shows_its_data(state: dict | None, window: float = 4.0) -> bool:
    """A chart's :func:`uplot_state` shows its newest point and at least half its data's x extent,
    on an x range no wider than 1.25 x ``max(extent, window)`` (not a window beside the data, nor
    one stretched far beyond it)."""
    if state is None or state["x_min"] is None or state["x_max"] is None or not state["data"][0]:
        return False
    x = [v for v in state["data"][0] if v is not None]
    lo, hi = state["x_min"], state["x_max"]
    extent = x[-1] - x[0]
    overlap = min(hi, x[-1]) - max(lo, x[0])
    return lo <= x[-1] <= hi and overlap >= 0.5 * extent and hi - lo <= 1.25 * max(extent, window)


def close_notifications(page) -> int:
    """Close viser's notifications (the "software WebGL" notice covers part of the 3D view)."""
    buttons = page.locator(".mantine-Notification-closeButton")
    n = buttons.count()
    for i in range(n):
        buttons.nth(0).click()
    return n


def screenshot_demo(path: str, seconds: float = 2.5) -> str:
    """Run the toy demo (viz.toy) in the viewer for ``seconds`` and save a 1280x720 screenshot."""
    import time

    from viz.toy import start_demo

    demo = start_demo(start_producer=False)
    app, producer = demo.app, demo.producer
    try:
        with HeadlessBrowser() as browser:
            page = browser.open(app.url)
            deadline = time.monotonic() + 40
            while not app.server.get_clients() and time.monotonic() < deadline:
                time.sleep(0.05)
            producer.start()  # once the page is up, so the shot shows `seconds` of one trial
            page.wait_for_function("document.querySelectorAll('.uplot canvas').length >= 2",
                                   timeout=30_000)
            time.sleep(seconds)
            close_notifications(page)
            time.sleep(0.3)
            page.screenshot(path=path)
    finally:
        demo.stop()
    return path


def screenshot_url(url: str, path: str, seconds: float = 10.0, viewport: dict | None = None) -> str:
    """Open a running viewer (e.g. ``eed learn --view``) for ``seconds``, save a screenshot."""
    import time

    with HeadlessBrowser(viewport=viewport) as browser:
        page = browser.open(url)
        time.sleep(seconds)
        close_notifications(page)
        time.sleep(0.3)
        page.screenshot(path=path)
    return path


if __name__ == "__main__":
    # python -m viz.headless docs/img/viewer.png              (the toy demo)
    # python -m viz.headless docs/img/learn.png URL [SECONDS [WxH]]  (a running viewer)
    import sys

    out = sys.argv[1] if len(sys.argv) > 1 else "viewer.png"
    if len(sys.argv) > 2:
        print(screenshot_url(sys.argv[2], out, float(sys.argv[3]) if len(sys.argv) > 3 else 10.0,
                             parse_viewport(sys.argv[4]) if len(sys.argv) > 4 else None))
    else:
        print(screenshot_demo(out))
