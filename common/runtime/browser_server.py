"""The browser master's page: static files and one WebSocket, served from the master daemon.

One small asyncio server in the daemon's own event loop (``websockets``: its
``process_request`` hook answers the plain HTTP GETs for the page, the vendored three.js
and the URDF; every other request is the WebSocket).  Nothing here runs per control tick:
the page's commands are applied when they arrive (they set the hand's target, the clutch
and the gain, which the next tick reads), and the state goes out to the pages at
``PUSH_HZ`` from a task of its own.  What a page sends is bounded (``pages``).
"""

from __future__ import annotations

from typing import Any

import asyncio
import errno
import hmac
import json
import logging
import math
import mimetypes
import time
from hashlib import sha256
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from .pages import Page, PageRules

WEB_DIR = Path(__file__).resolve().parent / "web"
URDF_PATH = Path(__file__).resolve().parents[2] / "config" / "urdf" / "phantom_omni.urdf"
PUSH_HZ = 30.0
HEARTBEAT_S = 1.5   # the driving page silent this long (it beats every 250 ms): the hand lets go
MAX_MESSAGE = 1024  # bytes: anything larger closes the page's connection (websockets: 1009)
STATIC = {"/": "index.html", "/index.html": "index.html", "/app.js": "app.js", "/style.css": "style.css",
          "/vendor/three.module.js": "vendor/three.module.js", "/vendor/three.core.js": "vendor/three.core.js"}


def page_token(key: bytes) -> str:
    """The page's token where the pair has a key: it proves the page's URL came from the log."""
    return hmac.new(key, b"omni-teleop browser page", sha256).hexdigest()[:32]


async def start_page(daemon, sock) -> "BrowserServer":
    """The page's server for ``daemon`` (``--http``), started; StartError when it cannot bind
    (the daemon's UDP socket ``sock`` closed first)."""
    from ..settings.cli import StartError
    host, port = daemon.run_options.http
    server = BrowserServer(daemon, host, port, key=daemon.side.endpoint.key)
    try:
        await server.start()
    except OSError as exc:
        sock.close()
        daemon.sock = None
        hint = " (the port is in use)" if exc.errno == errno.EADDRINUSE else ""
        raise StartError(f"cannot serve the browser page on {host}:{port}: {exc.strerror or exc}{hint}") from None
    return server


class BrowserServer:
    """The page and its WebSocket for one master daemon (``common.runtime.daemon``)."""

    def __init__(self, daemon, host: str, port: int, key: bytes | None = None) -> None:
        self.daemon = daemon
        self.side = daemon.side
        self.device = daemon.side.device
        self.host, self.port = host, port
        self.token = page_token(key) if key is not None else None
        self.log = logging.getLogger("teleop.master.browser")
        self.rules = PageRules()
        self.pages: list[Page] = []
        self.driver: Page | None = None
        self.server: Any = None  # the websockets server, once started
        self._push_task: asyncio.Task | None = None
        self.counters = {"pages": 0, "commands": 0, "refused": 0, "rate_limited": 0, "let_go": 0}
        self._next_log: dict[str, float] = {}
        self.missing_assets = [p for p in ("vendor/three.module.js", "vendor/three.core.js")
                               if not (WEB_DIR / p).is_file()]

    # -- the server's life ---------------------------------------------------------------
    async def start(self) -> None:
        from websockets.asyncio.server import serve
        quiet = logging.getLogger("teleop.master.browser.ws")
        quiet.setLevel(logging.WARNING)  # a browser's closed keep-alive is no news
        self.server = await serve(self._connection, self.host, self.port, process_request=self._http,
                                  max_size=MAX_MESSAGE, ping_interval=5.0, ping_timeout=10.0, logger=quiet)
        self._push_task = asyncio.ensure_future(self._push_loop())
        q = f"?token={self.token}" if self.token else ""
        self.log.info("browser page at http://%s:%d/%s", self.host if ":" not in self.host else f"[{self.host}]",
                      self.port, q)
        if self.missing_assets:
            self.log.error("the page's three.js is not installed (%s missing under %s): run make (npm ci "
                           "--prefix web) to vendor it", ", ".join(self.missing_assets), WEB_DIR)

    async def close(self) -> None:
        if self._push_task is not None:
            self._push_task.cancel()
        if self.server is not None:
            self.server.close()
            try:
                await asyncio.wait_for(self.server.wait_closed(), 2.0)
            except asyncio.TimeoutError:
                pass

    # -- plain HTTP: the page's files ------------------------------------------------------
    def _authorised(self, path: str) -> bool:
        if self.token is None:
            return True
        got = parse_qs(urlsplit(path).query).get("token", [""])[0]
        return hmac.compare_digest(got, self.token)

    def _http(self, connection, request):
        from websockets.datastructures import Headers
        from websockets.http11 import Response
        path = urlsplit(request.path).path
        if path == "/ws":  # the commands: with the token where the pair has a key (the files are no secret)
            if not self._authorised(request.path):
                return connection.respond(403, "a token is needed: the URL the master's log prints\n")
            return None  # the WebSocket handshake goes on
        if path == "/urdf/phantom_omni.urdf":
            file = URDF_PATH
        elif path in STATIC:
            file = WEB_DIR / STATIC[path]
        else:
            return connection.respond(404, "not found\n")
        try:
            body = file.read_bytes()
        except OSError:
            return connection.respond(404, f"{path}: not installed (run make)\n")
        ctype = {".js": "text/javascript", ".urdf": "application/xml"}.get(file.suffix) or \
            mimetypes.guess_type(file.name)[0] or "application/octet-stream"
        headers = Headers([("Content-Type", ctype), ("Content-Length", str(len(body))),
                           ("Cache-Control", "no-cache"), ("Connection", "close")])
        return Response(200, "OK", headers, body)

    # -- the WebSocket -------------------------------------------------------------------
    async def _connection(self, ws) -> None:
        page = Page(ws, self.rules, time.monotonic())
        self.pages.append(page)
        self.counters["pages"] += 1
        if self.driver is None:
            self.driver = page
        await self._send(page, self._hello(page))
        try:
            async for raw in ws:
                self._on_message(page, raw, time.monotonic())
        except Exception as exc:  # a broken connection is the page's end, never the daemon's
            self._note("connection", f"a page's connection ended: {exc!r}")
        finally:
            self.pages.remove(page)
            if page is self.driver:
                self._driver_gone("tab closed")

    def _driver_gone(self, reason: str) -> None:
        """The driving page went away: the hand lets go, the clutch is released (the offset
        is kept: the slave never jumps), and the oldest watching page drives next."""
        self._let_go(reason)
        set_clutch = getattr(self.device, "set_clutch", None)
        if set_clutch is not None:
            set_clutch(False)
        self.driver = self.pages[0] if self.pages else None
        if self.driver is not None:  # (its silence counted from now: it was watching)
            self.driver.last_heard, self.driver.silent = time.monotonic(), False
            asyncio.ensure_future(self._send(self.driver, {"t": "role", "role": "driver"}))

    def _let_go(self, reason: str) -> None:
        let_go = getattr(self.device.inner if hasattr(self.device, "inner") else self.device, "let_go", None)
        if let_go is not None:
            let_go(reason)
            self.counters["let_go"] += 1

    def _on_message(self, page: Page, raw, now: float) -> None:
        if page is not self.driver:
            self._refuse(page, "watching", "another page drives; this one watches")
            return
        verdict, msg = page.admit(raw, now)
        if verdict == "rate_limited":
            self.counters["rate_limited"] += 1
            self._note("rate", f"a page sends faster than {self.rules.rate_hz:g} commands/s: extra commands dropped")
            return
        if verdict != "ok":
            self._refuse(page, verdict, msg)
            if verdict in ("non-finite", "malformed"):
                self._let_go(verdict)
            return
        self.counters["commands"] += 1
        error = page.apply(msg, self.device, now)
        if error is not None:
            self._refuse(page, error, error)

    def _refuse(self, page: Page, reason: str, text: str) -> None:
        self.counters["refused"] += 1
        self._note(reason, f"page command refused: {text}")
        if page.may_tell(time.monotonic()):
            asyncio.ensure_future(self._send(page, {"t": "refused", "reason": reason, "text": text}))

    def _note(self, reason: str, text: str) -> None:
        """No silent fault, no flood: each kind said at once, then at most every 5 s."""
        now = time.monotonic()
        if now >= self._next_log.get(reason, 0.0):
            self.log.warning("%s", text)
            self._next_log[reason] = now + 5.0

    async def _send(self, page: Page, msg: dict) -> None:
        from websockets.exceptions import ConnectionClosed
        try:
            text = json.dumps(msg, allow_nan=False, default=float)
        except (TypeError, ValueError) as exc:  # a bug of ours, said (never a page's doing: _state cleans)
            self._note("encode", f"browser message not sent: {exc}")
            return
        try:
            await page.ws.send(text)
        except (ConnectionClosed, OSError):
            pass  # the page is gone; its handler cleans up

    # -- the state, to every page at PUSH_HZ ------------------------------------------------
    async def _push_loop(self) -> None:
        period = 1.0 / PUSH_HZ
        while True:
            await asyncio.sleep(period)
            try:
                now = time.monotonic()
                d = self.driver
                # (from its first command on: a page still compiling its shaders has moved nothing)
                if d is not None and d.heard and now - d.last_heard > HEARTBEAT_S and not d.silent:
                    d.silent = True  # a frozen or hidden tab: the hand lets go, once
                    self._let_go("page silent")
                if not self.pages:
                    continue
                state = self._state()
                for page in list(self.pages):
                    transport = getattr(page.ws, "transport", None)
                    if transport is not None and transport.get_write_buffer_size() > 65536:
                        continue  # a page that does not keep up misses frames, the others do not wait
                    state["role"] = "driver" if page is self.driver else "watcher"
                    asyncio.ensure_future(self._send(page, state))
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                self._note("push", f"browser state not sent: {exc!r}")

    def _hello(self, page: Page) -> dict:
        from .mcap_trace import scene_entities
        d = self.daemon
        scene = d.page_scene
        return {"t": "hello", "role": "driver" if page is self.driver else "watcher",
                "backend": self.device.name, "rate_hz": d.cfg.rate_hz, "delay_ms": d.net.delay_ms,
                "urdf": "/urdf/phantom_omni.urdf", "scene": scene_entities(scene) if scene else [],
                "drives": hasattr(getattr(self.device, "inner", self.device), "set_target"),
                "rules": self.rules.as_dict()}

    def _state(self) -> dict:
        side, dev = self.side, self.device
        core = side.core
        inner = getattr(dev, "inner", dev)
        qm = (inner.truth.true_position() if inner.truth is not None else None) or getattr(dev, "device_pose", None) \
            or side._last_q
        qs = None
        latest = core.latest
        if latest is not None and hasattr(dev, "core_pose_at"):
            at = dev.core_pose_at(latest.answers)
            if at is not None:  # the slave's pose as its errors say: q_m then - e_s
                qs = [at[0] - latest.e[0], at[1] - latest.e[1], at[2] - latest.e[2]]
        rtt = (core.seq - latest.answers) / self.daemon.cfg.rate_hz * 1000.0 if latest is not None else None
        out = {"t": "state", "qm": list(qm), "qs": qs, "tau": list(dev.applied), "e": list(core.e),
               "link": self.daemon._link_word(), "mode": core.mode.name, "rtt_ms": rtt,
               "clutch": dev.clutched, "gain": dev.feedback_gain, "gain_set": getattr(dev, "gain_set", 1.0),
               "offset": list(dev.clutch_offset), "pages": len(self.pages)}
        if hasattr(inner, "goal"):
            out.update(goal=list(inner.goal), tip=list(inner.hand.tip), force=list(inner.hand.force),
                       let_go=inner.last_let_go, let_go_count=sum(inner.let_go_reasons.values()))
        return {k: ([v if math.isfinite(v) else None for v in x] if isinstance(x, list) else
                    (x if not isinstance(x, float) or math.isfinite(x) else None)) for k, x in out.items()}

    def summary(self) -> dict:
        return dict(self.counters)
