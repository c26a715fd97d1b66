"""Load a report in a real headless Chromium with the network off and say what the page did
(ROS-free, standard library only; Debian's ``chromium``).

:class:`Browser` (or :func:`render`, for one page) starts Chromium with a throw-away profile,
every connection sent to a closed local port (``--proxy-server``) and host names unresolvable,
and drives it over the DevTools protocol on a pipe (``--remote-debugging-pipe``: JSON messages
separated by NUL on file descriptors 3 and 4, so no port and no websocket). It records every
request the page makes, every console message and uncaught exception, the size and place of
each ``<img>``, and screenshots of the images asked for.
``python -m targeting_bag.browser REPORT.html --image cell --out shot.png`` saves one such
screenshot (the README's figure of the 3-D view).
"""

from __future__ import annotations

import argparse
import base64
import dataclasses
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

CHROMIUM = "chromium"
LOAD_TIMEOUT_S = 60.0
VIEWPORT = (1280, 900)
FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--no-default-browser-check",
    "--disable-extensions", "--disable-background-networking", "--disable-component-update",
    "--disable-sync", "--disable-default-apps", "--mute-audio", "--hide-scrollbars",
    "--proxy-server=127.0.0.1:9", "--proxy-bypass-list=<-loopback>",
    "--host-resolver-rules=MAP * ~NOTFOUND", "--remote-debugging-pipe",
)
"""Headless, isolated, and offline: a request that leaves the file system goes to port 9 of
the loopback (nothing listens there) and no name resolves."""


class BrowserError(RuntimeError):
    """Chromium is missing, died, or did not load the page in time."""


@dataclasses.dataclass
class Image:
    alt: str
    natural_width: int
    natural_height: int
    x: float
    y: float
    width: float
    height: float


@dataclasses.dataclass
class Page:
    """What loading the page did."""

    url: str
    requests: list[str]
    console: list[tuple[str, str]]
    """(level, text) of console messages, uncaught exceptions (level ``exception``) and browser
    log entries about the page (failed loads, security)."""
    images: list[Image]
    screenshots: dict[str, bytes]
    """PNG of each image asked for, by its ``alt``, as the browser drew it."""

    @property
    def errors(self) -> list[str]:
        return [text for level, text in self.console if level in ("error", "exception")]

    @property
    def external_requests(self) -> list[str]:
        return [url for url in self.requests if not url.startswith(("file:", "data:", "about:"))]


class _Pipe:
    """The DevTools protocol over Chromium's pipe."""

    def __init__(self, process: subprocess.Popen, to_browser: int, from_browser: int) -> None:
        self.process, self._out, self._in = process, to_browser, from_browser
        self._buffer = b""
        self._next_id = 0
        self.events: list[dict] = []

    def _read(self, deadline: float) -> dict:
        while b"\0" not in self._buffer:
            if time.monotonic() > deadline:
                raise BrowserError("no answer from Chromium in time")
            chunk = os.read(self._in, 1 << 16)
            if not chunk:
                raise BrowserError(f"Chromium closed its pipe (exit code {self.process.poll()})")
            self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(message)

    def call(self, method: str, session: str | None = None, timeout: float = LOAD_TIMEOUT_S, **params) -> dict:
        self._next_id += 1
        request = {"id": self._next_id, "method": method, "params": params}
        if session:
            request["sessionId"] = session
        os.write(self._out, json.dumps(request).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            message = self._read(deadline)
            if message.get("id") == self._next_id:
                if "error" in message:
                    raise BrowserError(f"{method}: {message['error'].get('message')}")
                return message.get("result", {})
            self.events.append(message)

    def wait_event(self, method: str, timeout: float = LOAD_TIMEOUT_S) -> dict:
        deadline = time.monotonic() + timeout
        for event in self.events:
            if event.get("method") == method:
                return event
        while True:
            message = self._read(deadline)
            self.events.append(message)
            if message.get("method") == method:
                return message


def _start(user_dir: str) -> _Pipe:
    executable = shutil.which(CHROMIUM)
    if executable is None:
        raise BrowserError(f"'{CHROMIUM}' is not installed (Debian: apt-get install chromium)")
    to_browser_r, to_browser_w = os.pipe()
    from_browser_r, from_browser_w = os.pipe()

    def child_fds() -> None:  # the browser reads fd 3 and writes fd 4 (kept open: pass_fds)
        os.dup2(to_browser_r, 3)
        os.dup2(from_browser_w, 4)

    process = subprocess.Popen([executable, *FLAGS, f"--user-data-dir={user_dir}", "about:blank"],
                               pass_fds=(3, 4), preexec_fn=child_fds,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    os.close(to_browser_r)
    os.close(from_browser_w)
    return _Pipe(process, to_browser_w, from_browser_r)


class Browser:
    """One headless Chromium for several pages: ``with Browser() as b: page = b.load(path)``."""

    def __enter__(self) -> Browser:
        self._user_dir = tempfile.TemporaryDirectory(prefix="report-browser-")
        try:
            self._pipe = _start(self._user_dir.name)
        except BaseException:
            self._user_dir.cleanup()
            raise
        return self

    def load(self, html_path: str | os.PathLike, screenshot_alts: tuple[str, ...] = ()) -> Page:
        """Load ``html_path`` (a file) in a new tab and report what happened; see :class:`Page`."""
        return _load(self._pipe, pathlib.Path(html_path).resolve().as_uri(), screenshot_alts)

    def __exit__(self, *_exc) -> None:
        pipe = self._pipe
        try:
            pipe.call("Browser.close", timeout=10)
        except (BrowserError, OSError):
            pass
        try:
            pipe.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pipe.process.kill()
            pipe.process.wait(timeout=10)
        os.close(pipe._out)
        os.close(pipe._in)
        self._user_dir.cleanup()


def render(html_path: str | os.PathLike, screenshot_alts: tuple[str, ...] = ()) -> Page:
    """Load one page in a browser of its own; see :meth:`Browser.load`."""
    with Browser() as chromium:
        return chromium.load(html_path, screenshot_alts)


def _load(pipe: _Pipe, url: str, screenshot_alts: tuple[str, ...]) -> Page:
    target = pipe.call("Target.createTarget", url="about:blank")["targetId"]
    session = pipe.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
    for domain in ("Page", "Network", "Runtime", "Log"):
        pipe.call(f"{domain}.enable", session)
    width, height = VIEWPORT
    pipe.call("Emulation.setDeviceMetricsOverride", session, width=width, height=height, deviceScaleFactor=1,
              mobile=False)
    pipe.events.clear()
    pipe.call("Page.navigate", session, url=url)
    pipe.wait_event("Page.loadEventFired")
    script = ("JSON.stringify(Array.from(document.images).map(i => {const r = i.getBoundingClientRect();"
              " return [i.alt, i.naturalWidth, i.naturalHeight, r.x + window.scrollX, r.y + window.scrollY,"
              " r.width, r.height];}))")
    value = pipe.call("Runtime.evaluate", session, expression=script, returnByValue=True)["result"]["value"]
    images = [Image(*row) for row in json.loads(value)]
    shots = {}
    for alt in screenshot_alts:
        image = next((i for i in images if i.alt == alt), None)
        if image is None or image.width <= 0:
            raise BrowserError(f"the page has no drawn image '{alt}' (images: {[i.alt for i in images]})")
        shot = pipe.call("Page.captureScreenshot", session, format="png", captureBeyondViewport=True,
                         clip={"x": image.x, "y": image.y, "width": image.width, "height": image.height, "scale": 1})
        shots[alt] = base64.b64decode(shot["data"])
    time.sleep(0.2)  # late console messages of the load
    pipe.call("Runtime.evaluate", session, expression="0")
    requests, console = [], []
    for event in pipe.events:
        method, params = event.get("method"), event.get("params", {})
        if method == "Network.requestWillBeSent":
            requests.append(params["request"]["url"])
        elif method == "Runtime.consoleAPICalled":
            text = " ".join(str(a.get("value", a.get("description", ""))) for a in params.get("args", []))
            console.append((params.get("type", "log"), text))
        elif method == "Runtime.exceptionThrown":
            details = params.get("exceptionDetails", {})
            console.append(("exception", details.get("exception", {}).get("description") or details.get("text", "")))
        elif method == "Log.entryAdded":
            entry = params.get("entry", {})
            console.append((entry.get("level", "info"), f"{entry.get('text', '')} {entry.get('url', '')}".strip()))
    pipe.call("Target.closeTarget", targetId=target)
    return Page(url, requests, console, images, shots)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m targeting_bag.browser",
                                     description="Load a report in headless Chromium (network off); print "
                                                 "its requests, console errors and images; save screenshots.")
    parser.add_argument("html", type=pathlib.Path)
    parser.add_argument("--image", action="append", default=[], metavar="ALT",
                        help="screenshot the <img> with this alt (e.g. cell, errors); repeatable")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("."),
                        help="PNG file (one --image) or folder for the screenshots")
    args = parser.parse_args(argv)
    try:
        page = render(args.html, tuple(args.image))
    except BrowserError as exc:
        print(f"browser: error: {exc}", file=sys.stderr)
        return 1
    print(f"{page.url}: {len(page.requests)} request(s), {len(page.external_requests)} external, "
          f"{len(page.errors)} console error(s)")
    for error in page.errors:
        print(f"  error: {error}")
    for image in page.images:
        print(f"  img {image.alt}: {image.natural_width}x{image.natural_height} drawn at "
              f"{image.width:.0f}x{image.height:.0f}")
    for alt, png in page.screenshots.items():
        path = args.out if len(page.screenshots) == 1 and args.out.suffix == ".png" else args.out / f"{alt}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(png)
        print(f"  saved {path}")
    return 0 if not page.errors and not page.external_requests else 1


if __name__ == "__main__":
    sys.exit(main())
