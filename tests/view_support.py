"""A real browser for the view's tests: Debian's Chromium, headless, driven by playwright.

`make test` installs Chromium (apt); the tests (marked `browser`) skip, saying so, where it is missing.
The page draws on a 2D canvas, so it needs no GPU or WebGL.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import pytest

CHROMIUM = os.environ.get("CLIPSWARM_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
URL = re.compile(r"view: (http://\S+)")


def needs_browser(test: Callable[..., None]) -> Callable[..., None]:
    """A test that drives Chromium: marked `browser`, and skipped, saying so, where there is none."""
    skip = pytest.mark.skipif(CHROMIUM is None, reason="no chromium: `make test` installs Debian's package")
    return pytest.mark.browser(skip(test))


@contextmanager
def browser_page(width: int = 1400, height: int = 800) -> Iterator[Any]:
    """A fresh page of a headless Chromium; console errors are kept in `page.errors`."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": width, "height": height})
            page.errors = []
            page.on("pageerror", lambda err: page.errors.append(str(err)))
            yield page
        finally:
            browser.close()


class Running:
    """A CLI command in its own process, its output (stdout and stderr) read on a thread, so that
    the pipe never fills."""

    def __init__(self, args: list[str]) -> None:
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     env={**os.environ, "COLUMNS": "160"})
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)

    def url(self, timeout: float = 120.0) -> str:
        """The view URL the command prints."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines):
                m = URL.search(line)
                if m:
                    return m.group(1)
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"no view URL printed: {''.join(self.lines)}")

    def finish(self, timeout: float = 180.0, interrupt: bool = False) -> int:
        """Wait for the command (after a SIGINT if asked); it is never left running."""
        try:
            if interrupt:
                self.proc.send_signal(signal.SIGINT)
            self.proc.wait(timeout=timeout)
        finally:
            self.__exit__()
            self._reader.join(timeout=5)
        return self.proc.returncode

    def __enter__(self) -> "Running":
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
