"""``fakefur view``'s server: the page, one WebSocket per browser, and the render
thread that owns the :class:`~fakefur_mi.viewer.View`.

aiohttp serves the page and the WebSocket on one asyncio loop; Mitsuba runs on
one thread of its own (all scene changes and renders happen there, in order).
The browser sends JSON messages (``set``, ``camera``, ``save``, ``ack``); the
server sends JSON (``controls``, ``error``, ``saved``) and frames as binary
messages: a 4-byte little-endian length, a JSON header, a JPEG. A browser gets
the newest frame only once it has acknowledged the one before, so a slow
browser never makes frames queue up: frames in between are dropped.

Safe by default: the server binds to 127.0.0.1; every request and the socket
need the random token of the printed URL; a request from another origin, or
through a host name other than the loopback's while bound to it, is refused.
Saving writes only under the output folder, with names made from the scene's.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import importlib.resources
import io
import ipaddress
import json
import secrets
import sys
import threading
import time
import traceback
from collections import deque
from typing import Any, Callable, Optional, TYPE_CHECKING

from .images import ImageError, tonemap
from .scene import SceneError, root_cause
from .viewer import View, ViewError

if TYPE_CHECKING:  # annotations only: aiohttp is the [view] extra, imported where used
    import numpy as np
    from aiohttp import web

MAX_MESSAGE = 64 * 1024          # bytes a message from the page may have
SHUTDOWN_S = 2.0                 # seconds open connections get when the viewer stops
JPEG_QUALITY = 90
LOOPBACK_NAMES = ('localhost', '127.0.0.1', '::1', '[::1]')


def is_loopback(host: str) -> bool:
    if host in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip('[]')).is_loopback
    except ValueError:
        return False


def encode_jpeg(rgb8: np.ndarray) -> bytes:
    from PIL import Image
    buf = io.BytesIO()
    Image.fromarray(rgb8).save(buf, format='JPEG', quality=JPEG_QUALITY)
    return buf.getvalue()


class Frame:
    def __init__(self, ident: int, jpeg: bytes, spp: int, target: int, size: tuple[int, int],
                 render_ms: float, seqs: dict[str, int]) -> None:
        self.id, self.jpeg, self.spp, self.target = ident, jpeg, spp, target
        self.size, self.render_ms, self.seqs = size, render_ms, seqs

    def message(self, client_id: str) -> bytes:
        header = json.dumps({'id': self.id, 'spp': self.spp, 'target': self.target,
                             'width': self.size[0], 'height': self.size[1],
                             'render_ms': round(self.render_ms, 2),
                             'seq': self.seqs.get(client_id, 0)}).encode()
        return len(header).to_bytes(4, 'little') + header + self.jpeg


class Client:
    """One page's socket: what it has been sent and what waits to be sent."""

    def __init__(self, ident: str, ws: web.WebSocketResponse) -> None:
        self.id, self.ws = ident, ws
        self.wake = asyncio.Event()
        self.outbox: deque[str] = deque()
        self.acked = True
        self.sent = -1
        self.applied = 0   # the last message seq the render thread has applied


class ViewServer:
    """Serve ``view`` at http://HOST:PORT/?token=...; :meth:`run` until stopped."""

    def __init__(self, view: View, out_dir: str, host: str = '127.0.0.1', port: int = 0,
                 log: Optional[Callable[[str], None]] = None) -> None:
        self.view, self.out_dir, self.host, self.port = view, out_dir, host, port
        self.token = secrets.token_urlsafe(18)
        self.log = log or (lambda text: print(text, file=sys.stderr, flush=True))
        self.inbox: deque[tuple[Client, dict[str, Any]]] = deque()
        self.wake = threading.Event()
        self.halt = threading.Event()
        self.clients: dict[str, Client] = {}
        self.latest: Optional[Frame] = None
        self.specs = view.specs()
        self.loop: Optional[asyncio.AbstractEventLoop] = None
        self.stopping: Optional[asyncio.Event] = None
        self.url: Optional[str] = None

    # -- the render thread ------------------------------------------------------

    def _post(self, client: Optional[Client], message: dict[str, Any]) -> None:
        """From the render thread: queue a JSON message for one client (None: all)."""
        def put() -> None:
            for c in ([client] if client is not None else list(self.clients.values())):
                if c.id in self.clients:
                    c.outbox.append(json.dumps(message))
                    c.wake.set()
        assert self.loop is not None  # serving
        self.loop.call_soon_threadsafe(put)

    def _publish(self, frame: Frame) -> None:
        def put() -> None:
            self.latest = frame
            for c in self.clients.values():
                c.wake.set()
        assert self.loop is not None  # serving
        self.loop.call_soon_threadsafe(put)

    def _handle(self, client: Client, msg: dict[str, Any]) -> None:
        view = self.view
        kind = msg['type']
        if kind == 'set':
            reload = any(view.controls[c].reload for c in msg['values'] if c in view.controls)
            view.set(msg['values'])
            self.specs = view.specs()
            if reload:
                self._post(None, {'type': 'controls', 'controls': self.specs})
        elif kind == 'camera':
            view.move(orbit=msg.get('orbit', (0, 0)), pan=msg.get('pan', (0, 0)),
                      zoom=msg.get('zoom', 1.0))
        elif kind == 'save':
            paths = view.save(self.out_dir)
            self._post(client, {'type': 'saved', 'files': paths})
            self.log('fakefur view: saved ' + ', '.join(paths))

    def _render_loop(self) -> None:
        frame_id = 0
        while not self.halt.is_set():
            self.wake.clear()
            items = []
            while self.inbox:
                items.append(self.inbox.popleft())
            for client, msg in items:
                try:
                    self._handle(client, msg)
                except (ViewError, SceneError, ImageError) as e:
                    self._post(client, {'type': 'error', 'message': str(e)})
                except Exception as e:  # a bug: say so on the page, keep serving
                    traceback.print_exc(file=sys.stderr)
                    self._post(client, {'type': 'error',
                                        'message': f'internal error: {root_cause(e)}'})
                client.applied = max(client.applied, msg.get('seq', 0))
            view = self.view
            if view.spp < view.spp_target:
                seqs = {c.id: c.applied for c in list(self.clients.values())}
                start = time.perf_counter()
                try:
                    view.render_frame()
                except Exception as e:
                    traceback.print_exc(file=sys.stderr)
                    self._post(None, {'type': 'error', 'message':
                                      f'rendering failed: {root_cause(e)}'})
                    view.spp_target = view.spp  # stop until the next change
                    continue
                ms = 1000 * (time.perf_counter() - start)
                frame_id += 1
                jpeg = encode_jpeg(tonemap(view.image()))
                self._publish(Frame(frame_id, jpeg, view.spp, view.spp_target, view.res, ms,
                                    seqs))
            else:
                self.wake.wait(0.25)

    # -- the web side ----------------------------------------------------------

    def _allowed(self, request: web.Request) -> Optional[str]:
        """None if the request may be served, else why not (HTTP 403)."""
        token = request.query.get('token', '')
        if not hmac.compare_digest(token.encode(), self.token.encode()):
            return 'this viewer needs its token: open the URL that "fakefur view" printed'
        host = request.host.rsplit(':', 1)[0] if not request.host.startswith('[') \
            else request.host.split(']')[0] + ']'
        if is_loopback(self.host) and not is_loopback(host):
            return f'host "{request.host}" is not this viewer\'s'
        origin = request.headers.get('Origin')
        if origin is not None and origin != f'http://{request.host}':
            return f'requests from "{origin}" are refused'
        return None

    async def _page(self, request: web.Request) -> web.Response:
        from aiohttp import web
        problem = self._allowed(request)
        if problem:
            return web.Response(status=403, text=f'fakefur view: {problem}\n')
        nonce = secrets.token_urlsafe(12)
        html = (importlib.resources.files('fakefur_mi') / 'static' / 'view.html').read_text(
            encoding='utf-8').replace('__NONCE__', nonce)
        csp = (f"default-src 'none'; script-src 'nonce-{nonce}'; style-src 'nonce-{nonce}'; "
               "img-src blob: data:; connect-src 'self'; base-uri 'none'; "
               "form-action 'none'; frame-ancestors 'none'")
        return web.Response(text=html, content_type='text/html', headers={
            'Content-Security-Policy': csp, 'Cache-Control': 'no-store',
            'Referrer-Policy': 'no-referrer', 'X-Content-Type-Options': 'nosniff'})

    def _parse(self, text: str) -> dict[str, Any]:
        """A message from the page, checked for shape (values are checked by the view)."""
        try:
            msg = json.loads(text, parse_constant=lambda c: float(c))
        except ValueError as e:
            raise ViewError(f'a message must be JSON: {e}') from None
        if not isinstance(msg, dict) or not isinstance(msg.get('type'), str):
            raise ViewError('a message must be a JSON object with a "type"')
        kind = msg['type']
        if kind not in ('set', 'camera', 'save', 'ack'):
            raise ViewError(f'unknown message type "{kind}" (set, camera, save, ack)')
        seq = msg.get('seq', 0)
        if isinstance(seq, bool) or not isinstance(seq, int) or seq < 0:
            raise ViewError(f'"seq" must be a whole number >= 0, got {seq!r}')
        if kind == 'set':
            self.view.check(msg.get('values', {}))  # refused here, before it is queued
        if kind == 'camera':
            for name in ('orbit', 'pan'):
                v = msg.get(name, [0, 0])
                if not (isinstance(v, list) and len(v) == 2):
                    raise ViewError(f'"{name}" must be two numbers (pixels), got {v!r}')
        return msg

    async def _socket(self, request: web.Request) -> web.StreamResponse:
        from aiohttp import WSMsgType, web
        problem = self._allowed(request)
        if problem:
            return web.Response(status=403, text=f'fakefur view: {problem}\n')
        ws = web.WebSocketResponse(max_msg_size=MAX_MESSAGE, heartbeat=30)
        await ws.prepare(request)
        client = Client(secrets.token_hex(4), ws)
        self.clients[client.id] = client
        client.outbox.append(json.dumps({'type': 'controls', 'controls': self.specs,
                                         'scene': self.view.path}))
        client.wake.set()
        sender = asyncio.create_task(self._sender(client))
        try:
            async for m in ws:
                if m.type != WSMsgType.TEXT:
                    if m.type == WSMsgType.BINARY:
                        client.outbox.append(json.dumps({'type': 'error', 'message':
                                                         'messages must be JSON text'}))
                        client.wake.set()
                    continue
                try:
                    msg = self._parse(m.data)
                except ViewError as e:
                    client.outbox.append(json.dumps({'type': 'error', 'message': str(e)}))
                    client.wake.set()
                    continue
                if msg['type'] == 'ack':
                    if msg.get('frame') == client.sent:
                        client.acked = True
                        client.wake.set()
                    continue
                self.inbox.append((client, msg))
                self.wake.set()
        finally:
            self.clients.pop(client.id, None)
            sender.cancel()
        return ws

    async def _sender(self, client: Client) -> None:
        ws = client.ws
        try:
            while not ws.closed:
                await client.wake.wait()
                client.wake.clear()
                while client.outbox:
                    await ws.send_str(client.outbox.popleft())
                frame = self.latest
                if frame is not None and client.acked and frame.id != client.sent:
                    client.acked, client.sent = False, frame.id
                    await ws.send_bytes(frame.message(client.id))
        except (ConnectionError, RuntimeError):
            pass

    def _app(self) -> web.Application:
        from aiohttp import web
        app = web.Application(client_max_size=MAX_MESSAGE)
        app.router.add_get('/', self._page)
        app.router.add_get('/ws', self._socket)
        return app

    async def serve(self, ready: Optional[Callable[[str], None]] = None) -> None:
        """Serve until :meth:`stop` (or SIGINT / SIGTERM where the loop has them)."""
        import signal
        from aiohttp import web
        self.loop = loop = asyncio.get_running_loop()
        self.stopping = stopping = asyncio.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, stopping.set)
            except (NotImplementedError, RuntimeError, ValueError):
                pass  # not the main thread: stop() ends it
        runner = web.AppRunner(self._app(), access_log=None, handle_signals=False,
                               shutdown_timeout=SHUTDOWN_S)
        await runner.setup()
        site = web.TCPSite(runner, self.host, self.port)
        try:
            await site.start()
        except OSError as e:
            await runner.cleanup()
            raise ViewError(f'cannot serve on {self.host}:{self.port}: '
                            f'{e.strerror or e}') from None
        port = runner.addresses[0][1]
        shown = f'[{self.host}]' if ':' in self.host else self.host
        self.url = url = f'http://{shown}:{port}/?token={self.token}'
        thread = threading.Thread(target=self._render_loop, name='fakefur-render',
                                  daemon=True)
        thread.start()
        if ready is not None:
            ready(url)
        try:
            await stopping.wait()
        finally:
            # promptly, whatever the browsers do: an open page's socket is closed, and
            # connections still open after SHUTDOWN_S are dropped
            self.halt.set()
            self.wake.set()
            for c in list(self.clients.values()):
                with contextlib.suppress(asyncio.TimeoutError, ConnectionError, RuntimeError):
                    await asyncio.wait_for(c.ws.close(), SHUTDOWN_S)
            await runner.cleanup()
            await loop.run_in_executor(None, thread.join, 10.0)

    def stop(self) -> None:
        """Stop serving (from any thread)."""
        if self.loop is not None and self.stopping is not None:
            self.loop.call_soon_threadsafe(self.stopping.set)
