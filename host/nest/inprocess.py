"""The nest app served by uvicorn on a loopback port in a thread of this process.

For `harvester robot --virtual`, the virtual field and the robot app's tests: stop() and start()
again keep the port, so a client sees an outage as one.

A client in the same process may also skip the socket: transport() is an httpx transport that hands
each request to the same served app (uvicorn's own middleware included) on the server's event loop,
as the server does with a request it has parsed. What it leaves out is the loopback's TCP and the
HTTP/1.1 framing on both sides, a millisecond of a robot's request; while the server is down it
refuses as the closed port does. The virtual field's robots use it (host.field.trial).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import socket
import threading
import time
from pathlib import Path
from typing import Callable

import httpx

log = logging.getLogger("uvicorn.error")  # where uvicorn logs an application's exception
STOP_GRACE_S = 2.0  # what a request still running at a stop gets to finish; uvicorn cancels it then


def free_loopback_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def reserved_loopback_socket() -> socket.socket:
    """A loopback socket bound to a free port and kept bound: no other socket can take the port
    until the server listens on it. (A port only found free, then bound again by the server a
    moment later, can be taken in between: by another trial starting beside this one, or by a
    client's connection, whose ephemeral ports come from the same range.)"""
    s = socket.socket()
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as uvicorn binds
        s.bind(("127.0.0.1", 0))
    except OSError:
        s.close()
        raise
    return s


class InProcessServer:
    def __init__(self, db_path: Path, port: int = 0, clock=None, sync: str = "full"):
        self.db_path = Path(db_path)
        self.clock = clock  # unix seconds; a virtual trial's runs follow its simulated clock
        self.sync = sync  # the writer's commits (host.nest.db.connect)
        # port 0: a free port, held from now on (the first start() serves on this very socket)
        self._reserved = reserved_loopback_socket() if not port else None
        self.port = port or self._reserved.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}"
        self._app = self._server = self._thread = None

    def start(self, timeout: float = 30.0) -> "InProcessServer":
        # heavy: uvicorn and the app (FastAPI, pydantic), when the server starts
        import uvicorn

        from host.nest.app import create_app

        self._app = create_app(self.db_path, sync=self.sync, **({"clock": self.clock} if self.clock else {}))
        self._server = _Server(uvicorn.Config(self._app, host="127.0.0.1", port=self.port, log_level="warning",
                                              lifespan="on", timeout_graceful_shutdown=STOP_GRACE_S))
        # the reserved socket on the first start (asyncio listens on it; uvicorn closes it at the
        # stop); a start after a stop binds the same port again, as a restarted server does
        sockets, self._reserved = ([self._reserved] if self._reserved is not None else None), None
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": sockets}, name="nest-server",
                                        daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout
        while not self._server.started:
            if time.monotonic() > deadline or not self._thread.is_alive():
                raise RuntimeError("the nest server did not start")
            time.sleep(0.02)
        return self

    def stop(self) -> None:
        if self._reserved is not None:  # never started
            self._reserved.close()
            self._reserved = None
        if self._server is not None:
            # A dashboard's event stream never ends by itself: it ends now, or uvicorn would wait for it
            the_nest = getattr(self._app.state, "nest", None)  # made by the app's start-up
            if the_nest is not None:
                the_nest.closing = True
            self._server.should_exit = True
            self._thread.join(timeout=20)
            self._server = None

    def transport(self) -> "InProcessTransport":
        """An httpx transport to this server's app without the socket (it follows restarts)."""
        return InProcessTransport(lambda: self)


def _Server(config):
    # heavy: uvicorn, when the server starts
    import uvicorn

    class Server(uvicorn.Server):
        """uvicorn's server, keeping hold of its event loop for the in-process transport."""
        loop: asyncio.AbstractEventLoop | None = None

        async def serve(self, sockets=None):
            self.loop = asyncio.get_running_loop()
            await super().serve(sockets)

    return Server(config)


class InProcessTransport(httpx.BaseTransport):
    """A request to the in-process server's ASGI app, as uvicorn would pass it after parsing it."""

    def __init__(self, server: "Callable[[], InProcessServer | None]", client_port: int = 0):
        self.server = server  # the server now: a trial's nest, started again after a fault, is a new one
        # the peer address the app sees (it logs no more than that); a real client's ephemeral port
        self.client = ("127.0.0.1", client_port or 1024 + id(self) % 60000)

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        server = self.server()
        served = server._server if server is not None else None
        loop = getattr(served, "loop", None)
        if served is None or not served.started or served.should_exit or loop is None or loop.is_closed():
            raise httpx.ConnectError("connection refused (the nest server is down)", request=request)
        body = request.read()
        url = request.url
        scope = {"type": "http", "asgi": {"version": "3.0", "spec_version": "2.3"}, "http_version": "1.1",
                 "method": request.method, "scheme": "http", "path": url.path, "raw_path": url.raw_path.split(b"?")[0],
                 "query_string": url.query, "root_path": "", "client": self.client,
                 "server": ("127.0.0.1", server.port),
                 "headers": [(k.lower(), v) for k, v in request.headers.raw], "state": {}}
        start: dict = {}
        chunks: list[bytes] = []
        delivered = False

        async def receive():
            nonlocal delivered
            if delivered:  # the app asks again only to watch for a disconnect, which never comes
                await asyncio.Event().wait()
            delivered = True
            return {"type": "http.request", "body": body, "more_body": False}

        async def send(message):
            if message["type"] == "http.response.start":
                start.update(message)
            elif message["type"] == "http.response.body":
                chunks.append(message.get("body", b""))

        timeout = request.extensions.get("timeout", {}).get("read")
        future = asyncio.run_coroutine_threadsafe(served.config.loaded_app(scope, receive, send), loop)
        try:
            future.result(timeout=timeout)
        except TimeoutError:
            future.cancel()
            raise httpx.ReadTimeout("the nest did not answer in time", request=request) from None
        except (asyncio.CancelledError, concurrent.futures.CancelledError):  # the server shut down under it
            raise httpx.RemoteProtocolError("the nest server went down during the request", request=request) from None
        except Exception:  # as uvicorn: logged, and a 500 unless the app had begun its answer
            log.exception("Exception in ASGI application")
            if "status" not in start:
                return httpx.Response(500, headers=[(b"content-type", b"text/plain; charset=utf-8")],
                                      content=b"Internal Server Error", request=request)
        if "status" not in start:
            raise httpx.RemoteProtocolError("the nest's app gave no response", request=request)
        return httpx.Response(start["status"], headers=start.get("headers", []), content=b"".join(chunks),
                              request=request)
