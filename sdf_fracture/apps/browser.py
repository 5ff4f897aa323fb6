"""Checking a gallery page in headless Chromium: console errors, images that
loaded, whether the WebGL2 canvas drew something, and a screenshot.

Chromium is driven through the DevTools protocol over ``--remote-debugging-pipe``
(no extra packages, no network port). The console is read there rather than from
``--enable-logging=stderr``: for ordinary (``file://``, ``http://``) pages Chromium
logs every console message at INFO, whatever its level, as::

    [pid:tid:MMDD/HHMMSS.micros:INFO:CONSOLE:12] "message", source: file:///.../index.html (12)

so ``console.log`` and ``console.error`` look the same there (only ``chrome://``
pages keep their level), and failed resource loads are not logged at all. The
protocol's ``Runtime.consoleAPICalled`` (with its ``type``), ``Runtime.exceptionThrown``
and ``Log.entryAdded`` (with its ``level``) give exactly what DevTools shows as errors.

WebGL2 needs no GPU: with the flags below Chromium renders it through ANGLE on
SwiftShader (the renderer string reads "ANGLE (Google, Vulkan 1.3.0 (SwiftShader
Device (Subzero) ...), SwiftShader driver)"); naming SwiftShader keeps a machine
with a GPU on the same software path.
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._files import atomic_write

__all__ = ["PageReport", "check_page", "find_chromium"]

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")

# Headless, no sandbox (CI runs as root), nothing that reaches the network, WebGL on SwiftShader.
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--disable-dev-shm-usage",
    "--disable-quic",
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-extensions",
    "--hide-scrollbars",
    "--mute-audio",
    "--remote-debugging-pipe",
)

# Runs in the child: moves the pipe ends to fds 3 and 4, where --remote-debugging-pipe
# expects them, and becomes chromium. (preexec_fn is unsafe with threads, which Taichi
# starts; dash cannot redirect fds above 9.)
_LAUNCH = (
    "import os, sys\n"
    "r, w = int(sys.argv[1]), int(sys.argv[2])\n"
    "os.dup2(r, 3)\n"
    "os.dup2(w, 4)\n"
    "os.close(r)\n"
    "os.close(w)\n"
    "os.execv(sys.argv[3], sys.argv[3:])\n"
)

# After the load event, how long to wait for the page's own report (body data-images
# and data-canvas, see ``page.py``) before taking the page as it is.
SETTLE_S = 5.0

# Evaluated in the page: its own report, plus a direct image count for pages without one.
_STATE_JS = """(() => {
  const body = document.body, data = body ? body.dataset : {};
  const images = Array.from(document.images);
  return {
    ready: document.readyState === "complete",
    images: data.images === undefined ? null : data.images,
    counted: [images.filter((img) => img.complete && img.naturalWidth > 0).length, images.length],
    canvas: data.canvas === undefined ? null : data.canvas,
    std: data.canvasStd === undefined ? null : data.canvasStd,
  };
})()"""


@dataclass
class PageReport:
    """What a headless Chromium saw on one page.

    ``images`` is (loaded, total) ``<img>`` elements; ``canvas`` is the page's
    ``data-canvas`` ("rendered", "error", "absent", or "" if the page never said);
    ``canvas_std`` the standard deviation of the canvas luminance in [0, 1] (0.0
    unless rendered); ``dom`` the serialised document after scripts ran.
    """

    console_errors: list[str] = field(default_factory=list)
    images: tuple[int, int] = (0, 0)
    canvas: str = ""
    canvas_std: float = 0.0
    screenshot: Path | None = None
    dom: str = ""


def find_chromium() -> str | None:
    """Path of a Chromium executable: ``$SF_CHROMIUM`` (a path or a name on PATH) if
    set, else the first of chromium, chromium-browser, google-chrome on PATH; None if
    there is none."""
    override = os.environ.get("SF_CHROMIUM")
    if override:
        return shutil.which(override)
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


class _Timeout(Exception):
    pass


class _DevTools:
    """The DevTools protocol over a pipe pair: NUL-terminated JSON messages, commands
    to the browser's fd 3, replies and events from its fd 4. Events that arrive while
    waiting for a reply are kept in ``events``."""

    def __init__(self, to_browser: int, from_browser: int, deadline: float):
        self._out, self._in, self.deadline = to_browser, from_browser, deadline
        self._buffer = b""
        self._next_id = 0
        self.events: list[dict[str, Any]] = []

    def _receive(self, until: float) -> dict[str, Any] | None:
        """The next message, or None if ``until`` passes first; _Timeout past the deadline."""
        while b"\0" not in self._buffer:
            now = time.monotonic()
            if now >= self.deadline:
                raise _Timeout
            if now >= until:
                return None
            ready, _, _ = select.select([self._in], [], [], min(until, self.deadline) - now)
            if ready:
                chunk = os.read(self._in, 1 << 16)
                if not chunk:
                    raise EOFError("chromium closed the DevTools pipe")
                self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(message)

    def call(self, method: str, params: dict[str, Any] | None = None, session: str | None = None) -> dict[str, Any]:
        self._next_id += 1
        command: dict[str, Any] = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            command["sessionId"] = session
        try:
            os.write(self._out, json.dumps(command).encode() + b"\0")
        except BrokenPipeError:
            raise EOFError("chromium closed the DevTools pipe") from None
        while True:
            message = self._receive(self.deadline)
            if message is None:
                continue
            if message.get("id") == self._next_id:
                if "error" in message:
                    error = message["error"]
                    raise RuntimeError(f"chromium: {method} failed: {error.get('message', error)}")
                return message.get("result", {})
            self.events.append(message)

    def wait(self, seconds: float) -> None:
        """Collect events for ``seconds``."""
        until = time.monotonic() + seconds
        while (message := self._receive(until)) is not None:
            self.events.append(message)


def _where(url: str | None, line: int | None) -> str:
    if not url:
        return ""
    return f" ({url}:{line + 1})" if line is not None else f" ({url})"


def _console_errors(events: list[dict[str, Any]]) -> list[str]:
    """The messages DevTools would show as errors: console.error/assert calls,
    uncaught exceptions and browser log entries at level error (e.g. a failed load)."""
    errors = []
    for event in events:
        method, params = event.get("method"), event.get("params", {})
        if method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
            args = params.get("args", [])
            text = " ".join(str(a["value"]) if "value" in a else str(a.get("description", a.get("type"))) for a in args)
            frames = params.get("stackTrace", {}).get("callFrames", [])
            top = frames[0] if frames else {}
            errors.append(text.strip() + _where(top.get("url"), top.get("lineNumber")))
        elif method == "Runtime.exceptionThrown":
            details = params.get("exceptionDetails", {})
            description = details.get("exception", {}).get("description", "")
            text = details.get("text", "Uncaught")
            if description:
                text = f"{text} {description.splitlines()[0]}"
            errors.append(text + _where(details.get("url"), details.get("lineNumber")))
        elif method == "Log.entryAdded" and params.get("entry", {}).get("level") == "error":
            entry = params["entry"]
            errors.append(entry.get("text", "") + _where(entry.get("url"), entry.get("lineNumber")))
    return errors


def _parse_images(state: dict[str, Any]) -> tuple[int, int]:
    reported = state.get("images")
    if reported:
        try:
            loaded, total = (int(x) for x in reported.split("/"))
            return loaded, total
        except ValueError:
            pass
    loaded, total = state["counted"]
    return int(loaded), int(total)


def check_page(
    html_path: str | os.PathLike,
    *,
    screenshot: str | os.PathLike | None = None,
    timeout: float = 60.0,
    size: tuple[int, int] = (1280, 2000),
) -> PageReport:
    """Open ``html_path`` in headless Chromium and report what it shows.

    Waits for the load event and then (up to ``SETTLE_S`` seconds) for the page's own
    report in ``<body data-images data-canvas>``, as written by ``write_index``. With
    ``screenshot`` a PNG of the ``size`` = (width, height) pixel viewport is written
    there. Raises RuntimeError if no Chromium is found (see ``find_chromium``), if it
    fails, or if the whole check takes longer than ``timeout`` seconds.
    """
    executable = find_chromium()
    if executable is None:
        if os.environ.get("SF_CHROMIUM"):
            hint = f"SF_CHROMIUM={os.environ['SF_CHROMIUM']!r} is not an executable"
        else:
            hint = "none of " + ", ".join(CHROMIUM_NAMES) + " is on PATH (Debian: apt-get install chromium)"
        raise RuntimeError(f"cannot check {html_path}: no Chromium found: {hint}")
    page = Path(html_path).resolve()
    if not page.is_file():
        raise FileNotFoundError(f"no page at {page}")
    width, height = (int(v) for v in size)

    profile = Path(tempfile.mkdtemp(prefix="sf-chromium-"))
    # The browser's pipe ends sit at fd >= 5, so that moving them to 3 and 4 cannot clobber one another.
    to_browser_r, to_browser = os.pipe()
    from_browser, from_browser_w = os.pipe()
    child_r = fcntl.fcntl(to_browser_r, fcntl.F_DUPFD_CLOEXEC, 5)
    child_w = fcntl.fcntl(from_browser_w, fcntl.F_DUPFD_CLOEXEC, 5)
    os.close(to_browser_r)
    os.close(from_browser_w)
    args = [*FLAGS, f"--user-data-dir={profile}", f"--window-size={width},{height}", "about:blank"]
    stderr_path = profile / "stderr.txt"
    process = None
    try:
        with open(stderr_path, "wb") as stderr:
            process = subprocess.Popen(
                [sys.executable, "-S", "-c", _LAUNCH, str(child_r), str(child_w), executable, *args],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=stderr,
                pass_fds=(child_r, child_w),
                start_new_session=True,
            )
        os.close(child_r)
        os.close(child_w)
        child_r = child_w = -1
        devtools = _DevTools(to_browser, from_browser, time.monotonic() + timeout)
        try:
            report = _inspect(devtools, page, screenshot, width, height)
        except _Timeout:
            raise RuntimeError(f"chromium did not finish checking {page} within {timeout:g} s") from None
        except EOFError:
            try:
                process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                pass
            tail = stderr_path.read_text(errors="replace").strip().splitlines()[-5:]
            raise RuntimeError(
                f"chromium exited (status {process.returncode}) while checking {page}: " + " | ".join(tail)
            ) from None
        try:
            devtools.deadline = time.monotonic() + 5.0
            devtools.call("Browser.close")
            process.wait(timeout=5)
        except (EOFError, _Timeout, subprocess.TimeoutExpired):
            pass  # the browser may close the pipe before it answers; a straggler is killed below
        return report
    finally:
        for fd in (to_browser, from_browser, child_r, child_w):
            if fd >= 0:
                os.close(fd)
        if process is not None:
            _end_group(process)
        shutil.rmtree(profile, ignore_errors=True)
        if profile.exists():  # a helper still writing as it died
            time.sleep(0.2)
            shutil.rmtree(profile, ignore_errors=True)


def _end_group(process: subprocess.Popen, grace: float = 2.0) -> None:
    """End chromium and whatever is left of its helpers (renderer, GPU, zygote):
    start_new_session made its pid their process group. After a clean close the
    helpers are zombies waiting to be reaped, which the SIGKILL leaves alone."""
    try:
        process.wait(timeout=grace if process.poll() is None else 0)
    except subprocess.TimeoutExpired:
        pass
    try:
        os.killpg(process.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    process.wait()


def _inspect(
    devtools: _DevTools, page: Path, screenshot: str | os.PathLike | None, width: int, height: int
) -> PageReport:
    """Load ``page`` in a fresh tab and gather the report."""
    target = devtools.call("Target.createTarget", {"url": "about:blank"})["targetId"]
    session = devtools.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
    for method in ("Runtime.enable", "Log.enable", "Page.enable"):
        devtools.call(method, session=session)
    devtools.call(
        "Emulation.setDeviceMetricsOverride",
        {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False},
        session=session,
    )
    devtools.call("Page.navigate", {"url": page.as_uri()}, session=session)

    def state() -> dict[str, Any]:
        result = devtools.call("Runtime.evaluate", {"expression": _STATE_JS, "returnByValue": True}, session=session)
        return result.get("result", {}).get("value") or {"ready": False, "counted": [0, 0]}

    loaded_at = None
    while True:
        current = state()
        if current["ready"]:
            loaded_at = loaded_at or time.monotonic()
            reported = current.get("images") is not None and current.get("canvas") is not None
            if reported or time.monotonic() - loaded_at > SETTLE_S:
                break
        devtools.wait(0.05)

    dom = devtools.call(
        "Runtime.evaluate", {"expression": "document.documentElement.outerHTML", "returnByValue": True}, session=session
    )
    shot = None
    if screenshot is not None:
        png = devtools.call("Page.captureScreenshot", {"format": "png"}, session=session)["data"]
        shot = atomic_write(screenshot, base64.b64decode(png))
    devtools.wait(0.05)  # console events raised just before the last call
    canvas = current.get("canvas") or ""
    std = current.get("std")
    return PageReport(
        console_errors=_console_errors(devtools.events),
        images=_parse_images(current),
        canvas=canvas,
        canvas_std=float(std) if std and canvas == "rendered" else 0.0,
        screenshot=shot,
        dom=dom.get("result", {}).get("value", ""),
    )
