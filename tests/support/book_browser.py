"""The built book as a reader sees it: headless Chromium, network off, driven through the
Chrome DevTools Protocol (a websocket, ``websocket-client``).

:class:`OfflineBrowser` starts Debian's ``chromium`` with every request to a host other than
the loopback address refused: all proxied requests go to a proxy on a closed local port, and
every host name but ``127.0.0.1`` resolves to nothing (``localhost`` included, which the
self-test of ``tests/docs/test_book.py`` uses to show that the rules are in force). The book is
served from ``127.0.0.1`` by :class:`Server`. :meth:`OfflineBrowser.visit` loads a page, waits
for MathJax's first typesetting, web fonts and images, and returns a :class:`PageReport`:
what was requested from outside, what failed to load, what the console said, TeX left
unrendered in the visible text, broken images, figures in notebook outputs, error outputs.
"""

from __future__ import annotations

import base64
import functools
import http.server
import json
import os
import shutil
import socket
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

#: names of a Chromium executable, Debian's first
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "chrome")

#: what the browser asks for by itself, not the page (a page without a declared icon)
BROWSER_OWN = ("/favicon.ico",)

#: what the page says after scripts ran: the text a reader sees outside code (API
#: signatures, ``.sig``, are code too) and typeset math, the math left untypeset, broken
#: images, figures in cell outputs, error markers
INSPECT_JS = r"""
(async (errorMarkers) => {
  const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
  const mj = window.MathJax;
  if (mj && mj.startup && mj.startup.promise) { await mj.startup.promise; }
  for (const img of document.images) { img.loading = "eager"; }
  await Promise.all(Array.from(document.images, (img) => img.complete ? null :
    new Promise((r) => { img.addEventListener("load", r); img.addEventListener("error", r); })));
  await document.fonts.ready;
  await sleep(150);
  const skip = "pre, code, script, style, textarea, kbd, samp, mjx-container, .highlight, .sig";
  const walker = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT, {
    acceptNode: (n) => n.parentElement && n.parentElement.closest(skip) ?
      NodeFilter.FILTER_REJECT : NodeFilter.FILTER_ACCEPT });
  const parts = [];
  while (walker.nextNode()) { parts.push(walker.currentNode.data); }
  const html = document.documentElement.outerHTML;
  return {
    title: document.title,
    text: parts.join(""),
    mathjax_version: (mj && mj.version) || null,
    typeset: document.querySelectorAll("mjx-container").length,
    untypeset: Array.from(document.querySelectorAll(".math"))
      .filter((m) => !m.querySelector("mjx-container")).map((m) => m.textContent.slice(0, 80)),
    tex_errors: Array.from(document.querySelectorAll("mjx-merror"),
      (m) => (m.getAttribute("data-mjx-error") || m.textContent).slice(0, 120)),
    broken_images: Array.from(document.images)
      .filter((i) => !i.complete || i.naturalWidth === 0).map((i) => i.currentSrc || i.src),
    output_images: document.querySelectorAll(".cell_output img").length,
    overflowing_code: Array.from(document.querySelectorAll("pre"))
      .filter((p) => p.offsetParent !== null && p.scrollWidth > p.clientWidth + 1)
      .map((p) => p.textContent.trim().split("\n")[0].slice(0, 80)),
    widget_notes: document.querySelectorAll(".servolab-widget-note").length,
    error_markers: errorMarkers.filter((m) => html.includes(m)),
  };
})
"""


def find_chromium() -> str | None:
    """The path of a Chromium executable on PATH, or None."""
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


def _closed_port() -> int:
    """A local TCP port that nothing listens on (bound, then released)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def offline_flags() -> list[str]:
    """Chromium flags that refuse every request to a host other than 127.0.0.1."""
    return [
        f"--proxy-server=http://127.0.0.1:{_closed_port()}",
        "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
    ]


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):  # noqa: A002 (the base class's name)
        pass


class Server:
    """A folder served over HTTP on 127.0.0.1, in a thread (a context manager)."""

    def __init__(self, folder: Path):
        handler = functools.partial(_QuietHandler, directory=str(folder))
        self._httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        self.port = self._httpd.server_address[1]
        self.base = f"http://127.0.0.1:{self.port}/"
        self._thread = threading.Thread(target=self._httpd.serve_forever, daemon=True)

    def __enter__(self) -> Server:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._httpd.shutdown()
        self._httpd.server_close()


@dataclass
class PageReport:
    """What one page did in the offline browser (see :data:`INSPECT_JS` for ``dom``)."""

    url: str
    dom: dict
    external_requests: list[str] = field(default_factory=list)
    failed_loads: list[str] = field(default_factory=list)
    console_errors: list[str] = field(default_factory=list)

    def problems(self, tex_pattern) -> list[str]:
        """Every reason the page does not read as it would online (empty if none)."""
        dom, found = self.dom, []
        found += [f"requested from outside: {u}" for u in self.external_requests]
        found += [f"failed to load: {f}" for f in self.failed_loads]
        found += [f"console: {c}" for c in self.console_errors]
        found += [f"math not typeset: {m!r}" for m in dom["untypeset"]]
        found += [f"TeX error: {m!r}" for m in dom["tex_errors"]]
        found += [f"broken image: {src}" for src in dom["broken_images"]]
        found += [f"code cut at the page width: {line!r}" for line in dom["overflowing_code"]]
        found += [f"error output ({m!r})" for m in dom["error_markers"]]
        for match in tex_pattern.finditer(dom["text"]):
            context = dom["text"][max(0, match.start() - 40) : match.end() + 40]
            found.append(f"raw TeX {match.group(0)!r} in text: ...{' '.join(context.split())}...")
        return found


def _browser_own(params: dict) -> bool:
    """Whether a DevTools event is about a request the browser made by itself."""
    url = params.get("response", {}).get("url") or params.get("entry", {}).get("url") or ""
    return url.endswith(BROWSER_OWN)


class OfflineBrowser:
    """Headless Chromium with the network off, one tab driven over the DevTools protocol."""

    def __init__(self, executable: str, *, timeout: float = 60.0, size=(1200, 1600)):
        import websocket  # websocket-client, a dependency of the docs extra

        self.timeout = timeout
        self.profile = Path(tempfile.mkdtemp(prefix="servolab-chromium-"))
        self._log = open(self.profile / "chromium.log", "wb")  # noqa: SIM115 (closed in close())
        args = [
            executable,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-extensions",
            "--remote-debugging-port=0",
            f"--user-data-dir={self.profile}",
            f"--window-size={size[0]},{size[1]}",
            *offline_flags(),
            "about:blank",
        ]
        self._proc = subprocess.Popen(
            args, stdout=subprocess.DEVNULL, stderr=self._log, stdin=subprocess.DEVNULL
        )
        try:
            port_file = self.profile / "DevToolsActivePort"
            deadline = time.monotonic() + timeout
            while not (port_file.exists() and len(port_file.read_text().split()) >= 2):
                if self._proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"Chromium did not start: {self._chromium_log()}")
                time.sleep(0.05)
            port, path = port_file.read_text().split()[:2]
            self._ws = websocket.create_connection(
                f"ws://127.0.0.1:{port}{path}", timeout=timeout, suppress_origin=True
            )
            self._next_id = 0
            self.events: list[dict] = []
            target = self._call("Target.createTarget", {"url": "about:blank"})["targetId"]
            attached = self._call("Target.attachToTarget", {"targetId": target, "flatten": True})
            self._session = attached["sessionId"]
            for domain in ("Page", "Runtime", "Log", "Network"):
                self.call(f"{domain}.enable")
        except BaseException:
            self.close()
            raise

    def _chromium_log(self) -> str:
        self._log.flush()
        return (self.profile / "chromium.log").read_text(errors="replace")[-2000:]

    def _call(self, method: str, params: dict | None = None, session: str | None = None):
        self._next_id += 1
        message = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            message["sessionId"] = session
        self._ws.send(json.dumps(message))
        while True:
            reply = json.loads(self._ws.recv())
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]
            if "method" in reply:
                self.events.append(reply)

    def call(self, method: str, params: dict | None = None):
        """Send one DevTools command to the tab; return its result."""
        return self._call(method, params, self._session)

    def _wait_for(self, method: str) -> None:
        deadline = time.monotonic() + self.timeout
        while not any(e["method"] == method for e in self.events):
            if time.monotonic() > deadline:
                raise TimeoutError(f"no {method} within {self.timeout} s")
            reply = json.loads(self._ws.recv())
            if "method" in reply:
                self.events.append(reply)

    def visit(self, url: str, *, local: str, error_markers=()) -> PageReport:
        """Load ``url``, let its scripts run, and report what it did (``local``: the prefix of
        the URLs that count as the book's own)."""
        self.events = []
        self.call("Page.navigate", {"url": url})
        self._wait_for("Page.loadEventFired")
        expression = f"{INSPECT_JS}({json.dumps(list(error_markers))})"
        result = self.call(
            "Runtime.evaluate",
            {"expression": expression, "awaitPromise": True, "returnByValue": True},
        )
        if "exceptionDetails" in result:
            raise RuntimeError(f"inspecting {url}: {result['exceptionDetails']}")
        report = PageReport(url=url, dom=result["result"]["value"])
        urls = {
            e["params"]["requestId"]: e["params"]["request"]["url"]
            for e in self.events
            if e["method"] == "Network.requestWillBeSent"
        }
        for event in self.events:
            method, params = event["method"], event.get("params", {})
            where = urls.get(params.get("requestId"), "")
            if _browser_own(params) or where.endswith(BROWSER_OWN):
                continue
            if method == "Network.requestWillBeSent":
                if not where.startswith((local, "data:", "blob:", "about:")):
                    report.external_requests.append(where)
            elif method == "Network.loadingFailed":
                report.failed_loads.append(f"{where or '?'} ({params.get('errorText')})")
            elif method == "Network.responseReceived" and params["response"]["status"] >= 400:
                response = params["response"]
                report.failed_loads.append(f"{response['url']} (HTTP {response['status']})")
            elif method == "Runtime.consoleAPICalled" and params["type"] in ("error", "assert"):
                args = params.get("args", [])
                text = " ".join(str(a.get("value", a.get("description", ""))) for a in args)
                report.console_errors.append(text)
            elif method == "Runtime.exceptionThrown":
                details = params["exceptionDetails"]
                exception = details.get("exception", {})
                report.console_errors.append(exception.get("description", details.get("text")))
            elif method == "Log.entryAdded" and params["entry"]["level"] == "error":
                entry = params["entry"]
                report.console_errors.append(f"{entry['text']} {entry.get('url', '')}".strip())
        return report

    def screenshot(self, path: Path) -> None:
        """The visible part of the current page as a PNG."""
        data = self.call("Page.captureScreenshot", {"format": "png"})["data"]
        Path(path).write_bytes(base64.b64decode(data))

    def close(self) -> None:
        ws = getattr(self, "_ws", None)
        if ws is not None:
            ws.close()
        if self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        self._log.close()
        for _ in range(20):  # a helper process may still write its last state file
            shutil.rmtree(self.profile, ignore_errors=True)
            time.sleep(0.1)
            if not self.profile.exists():
                break

    def __enter__(self) -> OfflineBrowser:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def screenshot_dir() -> Path | None:
    """``SERVOLAB_BOOK_SCREENSHOTS``: a folder for a screenshot of every page, or None."""
    folder = os.environ.get("SERVOLAB_BOOK_SCREENSHOTS")
    if not folder:
        return None
    Path(folder).mkdir(parents=True, exist_ok=True)
    return Path(folder)


#: the folded solutions of the current page (``<details>`` under "Show the solution"): how
#: many, and whether each is closed with its code hidden, then open with it shown once its
#: summary is clicked (the fold is plain HTML: no script is needed, so it works offline)
FOLDS_JS = r"""
(() => {
  const folds = Array.from(document.querySelectorAll("details"))
    .filter((d) => (d.querySelector("summary") || {}).textContent.includes("Show the solution"));
  // a closed <details> hides its content with content-visibility: checkVisibility sees it
  const state = (d) => ({ open: d.open, code_shown: Array.from(d.querySelectorAll("pre"))
    .some((p) => p.checkVisibility() && p.getBoundingClientRect().height > 0) });
  const before = folds.map(state);
  folds.forEach((d) => d.querySelector("summary").click());
  return { count: folds.length, before: before, after: folds.map(state) };
})()
"""


def folded_solutions(tab: OfflineBrowser) -> dict:
    """:data:`FOLDS_JS` on the page open in ``tab``."""
    result = tab.call("Runtime.evaluate", {"expression": FOLDS_JS, "returnByValue": True})
    return result["result"]["value"]
