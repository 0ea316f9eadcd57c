"""Open a report in headless Chromium and say what a reader's browser would see.

:func:`check_in_browser` starts ``chromium --headless`` with a fresh profile and the
DevTools protocol on a local port, loads the file, and collects

* console messages and uncaught exceptions (``Runtime.consoleAPICalled``,
  ``Runtime.exceptionThrown``) and browser log entries (``Log.entryAdded``: failed
  resource loads, security errors);
* every network request (``Network.requestWillBeSent``): a self-contained report makes
  none but its own ``file:`` URL;
* the rendered size of every ``<figure>``'s ``<svg>`` and the ids of the tables.

No dependency beyond the standard library: the DevTools websocket is spoken by a
minimal RFC 6455 client (:class:`_WebSocket`).  Chromium is Debian's ``chromium``
package (``apt-get install -y chromium``; ``.ci/run`` installs it).
"""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import socket
import struct
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["find_chromium", "BrowserCheck", "check_in_browser", "CHROMIUM_FLAGS"]

#: Flags for a headless, sandbox-free (we may run as root), offline, throw-away browser.
CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--disable-extensions", "--disable-default-apps", "--no-default-browser-check", "--mute-audio",
    "--hide-scrollbars",
)


def find_chromium() -> str | None:
    """The Chromium executable (``$MMCTL_CHROMIUM``, ``chromium``, ``chromium-browser``, ``google-chrome``), or None."""
    env = os.environ.get("MMCTL_CHROMIUM")
    if env and Path(env).is_file():
        return env
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        path = shutil.which(name)
        if path:
            return path
    return None


class _WebSocket:
    """The client side of RFC 6455, text frames only (what the DevTools protocol uses)."""

    def __init__(self, url: str, timeout: float):
        m = re.fullmatch(r"ws://([^/:]+):(\d+)(/.*)", url)
        if not m:
            raise ValueError(f"not a ws:// URL: {url!r}")
        host, port, path = m.group(1), int(m.group(2)), m.group(3)
        self.sock = socket.create_connection((host, port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        request = (f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                   f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n")
        self.sock.sendall(request.encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("DevTools closed the connection during the handshake")
            head += chunk
        status, _, rest = head.partition(b"\r\n\r\n")
        if b" 101 " not in status.split(b"\r\n", 1)[0]:
            raise ConnectionError(f"websocket handshake refused: {status.decode(errors='replace')}")
        self.buffer = rest

    def _read(self, n: int) -> bytes:
        while len(self.buffer) < n:
            chunk = self.sock.recv(max(65536, n - len(self.buffer)))
            if not chunk:
                raise ConnectionError("DevTools closed the connection")
            self.buffer += chunk
        out, self.buffer = self.buffer[:n], self.buffer[n:]
        return out

    def _send_frame(self, opcode: int, payload: bytes) -> None:
        header = bytes([0x80 | opcode])
        n = len(payload)
        if n < 126:
            header += bytes([0x80 | n])
        elif n < 1 << 16:
            header += bytes([0x80 | 126]) + struct.pack("!H", n)
        else:
            header += bytes([0x80 | 127]) + struct.pack("!Q", n)
        mask = os.urandom(4)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.sock.sendall(header + mask + masked)

    def send(self, text: str) -> None:
        self._send_frame(0x1, text.encode())

    def recv(self) -> str:
        message = b""
        while True:
            b0, b1 = self._read(2)
            opcode, n = b0 & 0x0F, b1 & 0x7F
            if n == 126:
                n = struct.unpack("!H", self._read(2))[0]
            elif n == 127:
                n = struct.unpack("!Q", self._read(8))[0]
            mask = self._read(4) if b1 & 0x80 else None
            payload = self._read(n)
            if mask:
                payload = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
            if opcode == 0x8:
                raise ConnectionError("DevTools closed the websocket")
            if opcode == 0x9:
                self._send_frame(0xA, payload)
                continue
            if opcode in (0x1, 0x2, 0x0):
                message += payload
                if b0 & 0x80:
                    return message.decode()

    def close(self) -> None:
        try:
            self._send_frame(0x8, b"")
        except OSError:
            pass
        self.sock.close()


@dataclass(frozen=True)
class BrowserCheck:
    """What headless Chromium saw.

    Attributes
    ----------
    url : str
    title : str
    console : list of (str, str)
        ``(level, text)`` of every console message, exception and browser log entry.
    errors : list of str
        Those of level error (or warning from the browser log), and uncaught exceptions.
    requests : list of str
        Every URL the page requested.
    figures : list of dict
        ``{"id", "width", "height"}`` of each ``figure svg`` as rendered [CSS px].
    tables : list of str
        Ids of the ``<table>`` elements.
    text : str
        ``document.body.innerText`` (what a reader reads).
    """

    url: str
    title: str
    console: list = field(default_factory=list)
    errors: list = field(default_factory=list)
    requests: list = field(default_factory=list)
    figures: list = field(default_factory=list)
    tables: list = field(default_factory=list)
    text: str = ""

    @property
    def external_requests(self) -> list[str]:
        """Requests to anything but ``file:``, ``data:`` or ``about:`` URLs."""
        return [u for u in self.requests if not u.startswith(("file:", "data:", "about:"))]


_MEASURE = """JSON.stringify({
  title: document.title,
  figures: Array.from(document.querySelectorAll('figure svg')).map(function (e) {
    var r = e.getBoundingClientRect();
    return {id: e.closest('figure').id, width: r.width, height: r.height};
  }),
  tables: Array.from(document.querySelectorAll('table')).map(function (e) { return e.id; }),
  text: document.body ? document.body.innerText : ''
})"""


def check_in_browser(path, *, chromium: str | None = None, timeout: float = 60.0, width: int = 1200) -> BrowserCheck:
    """Load the HTML file ``path`` in headless Chromium; see :class:`BrowserCheck`.

    Raises
    ------
    FileNotFoundError
        No Chromium (see :func:`find_chromium`).
    TimeoutError, ConnectionError
        The browser did not start or load the page within ``timeout`` seconds.
    """
    exe = chromium or find_chromium()
    if exe is None:
        raise FileNotFoundError("no chromium executable (apt-get install -y chromium, or set MMCTL_CHROMIUM)")
    url = Path(path).resolve().as_uri()
    profile = tempfile.mkdtemp(prefix="mmctl-chromium-")
    proc = subprocess.Popen(
        [exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "--remote-debugging-port=0",
         f"--window-size={width},900", "about:blank"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )
    ws = None
    deadline = time.monotonic() + timeout
    try:
        ws_url = None
        while time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line:
                if proc.poll() is not None:
                    raise ConnectionError(f"chromium exited with code {proc.returncode} before DevTools started")
                continue
            m = re.search(r"DevTools listening on (ws://\S+)", line)
            if m:
                ws_url = m.group(1)
                break
        if ws_url is None:
            raise TimeoutError(f"chromium did not start DevTools within {timeout:g} s")
        ws = _WebSocket(ws_url, timeout=max(1.0, deadline - time.monotonic()))
        counter = [0]
        events = []

        def call(method, params=None, session=None):
            counter[0] += 1
            msg = {"id": counter[0], "method": method, "params": params or {}}
            if session:
                msg["sessionId"] = session
            ws.send(json.dumps(msg))
            while True:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"no answer to {method} within {timeout:g} s")
                reply = json.loads(ws.recv())
                if reply.get("id") == counter[0]:
                    if "error" in reply:
                        raise ConnectionError(f"{method}: {reply['error']}")
                    return reply.get("result", {})
                events.append(reply)

        target = call("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Runtime", "Log", "Network", "Page"):
            call(f"{domain}.enable", session=session)
        call("Page.navigate", {"url": url}, session=session)
        loaded = any(e.get("method") == "Page.loadEventFired" for e in events)
        while not loaded:
            if time.monotonic() > deadline:
                raise TimeoutError(f"{url} did not finish loading within {timeout:g} s")
            e = json.loads(ws.recv())
            events.append(e)
            loaded = e.get("method") == "Page.loadEventFired"
        value = call("Runtime.evaluate", {"expression": _MEASURE, "returnByValue": True}, session=session)
        measured = json.loads(value["result"]["value"])
        try:
            call("Browser.close")
        except (ConnectionError, OSError):
            pass
    finally:
        if ws is not None:
            ws.close()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        shutil.rmtree(profile, ignore_errors=True)
    console, errors, requests = [], [], []
    for e in events:
        method, p = e.get("method"), e.get("params", {})
        if method == "Runtime.consoleAPICalled":
            text = " ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", []))
            console.append((p.get("type", ""), text))
            if p.get("type") in ("error", "assert"):
                errors.append(f"console.{p.get('type')}: {text}")
        elif method == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            text = d.get("exception", {}).get("description") or d.get("text", "")
            console.append(("exception", text))
            errors.append(f"uncaught exception: {text}")
        elif method == "Log.entryAdded":
            entry = p.get("entry", {})
            text = f"{entry.get('source', '')}: {entry.get('text', '')} {entry.get('url', '')}".strip()
            console.append((entry.get("level", ""), text))
            if entry.get("level") in ("error", "warning"):
                errors.append(f"log {entry.get('level')}: {text}")
        elif method == "Network.requestWillBeSent":
            requests.append(p.get("request", {}).get("url", ""))
        elif method == "Network.loadingFailed":
            errors.append(f"loading failed: {p.get('errorText', '')}")
    return BrowserCheck(url=url, title=measured["title"], console=console, errors=errors, requests=requests,
                        figures=measured["figures"], tables=measured["tables"], text=measured["text"])
