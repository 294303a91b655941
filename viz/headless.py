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
VIEWPORT = {"width": 1280, "height": 720}  # smaller viewports let the WebGL notice block clicks


def chromium_available() -> bool:
    return os.access(CHROMIUM, os.X_OK)


class HeadlessBrowser:
    """``with HeadlessBrowser() as b: page = b.open(url)``; records every request URL."""

    def __init__(self, executable: str = CHROMIUM) -> None:
        if not os.access(executable, os.X_OK):
            raise FileNotFoundError(f"{executable} is missing: run `bash scripts/install-browser.sh`")
        self.executable = executable
        self.requests: list[str] = []
        self.console: list[str] = []

    def __enter__(self) -> "HeadlessBrowser":
        from playwright.sync_api import sync_playwright

        self._tmp = tempfile.TemporaryDirectory(prefix="eed-chromium-")
        self._pw = sync_playwright().start()
        self.context = self._pw.chromium.launch_persistent_context(
            self._tmp.name, executable_path=self.executable, headless=True,
            args=list(CHROMIUM_FLAGS), viewport=VIEWPORT)
        self.context.on("request", lambda req: self.requests.append(req.url))
        return self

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
