"""How the nest is served: uvicorn, with a request deadline and a bound on open connections.

uvicorn times out idle keep-alive connections (timeout_keep_alive, 5 s) but nothing else: a
client that opens a connection and never finishes its request holds it for ever (1,100 of them
held every connection of a server with `ulimit -n 1024`, and every robot's telemetry with them).
Its `limit_concurrency` does not help, since it answers 503 to new requests, robots' included,
while the slow ones stay. So the HTTP protocol is wrapped here (both of uvicorn's parsers,
httptools and h11):

- every request must arrive whole, headers and body, within `request_timeout` seconds of the
  connection opening or of the previous response; otherwise the connection is closed. The time
  the app takes to answer, and an event stream's life, do not count;
- at most `max_connections` connections are open; one more closes a connection that is still
  waiting for its request (one that has never been answered first, then the oldest), or the new
  one if every connection is being answered. A robot that connects is therefore served even while hundreds of slow
  clients try to hold the server; its outbox covers a refusal.

A change of ASGI server (hypercorn has read timeouts) was weighed: it would replace the measured
uvloop + httptools fast path (host/nest/README.md, load), for the same two rules in about 50
lines here.
"""

from __future__ import annotations

import resource
import time

REQUEST_TIMEOUT = 5.0  # seconds for a whole request to arrive
MAX_CONNECTIONS = 2048  # open connections (768 robots with keep-alive, dashboards, operators)
KEEP_ALIVE = 5  # seconds an idle keep-alive connection stays open (uvicorn's default)


def raise_file_limit() -> int:
    """Raises the soft limit of open files to the hard one; returns the limit now in force."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard == resource.RLIM_INFINITY or hard > soft:
        target = hard if hard != resource.RLIM_INFINITY else max(soft, 65536)
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
            soft = target
        except (ValueError, OSError):
            pass
    return soft


def connection_budget(wanted: int = MAX_CONNECTIONS) -> int:
    """Connections the process can hold, keeping 64 descriptors for the database, logs, accept."""
    return max(16, min(wanted, raise_file_limit() - 64))


def guarded_protocol(http: str = "auto", request_timeout: float = REQUEST_TIMEOUT,
                     max_connections: int = MAX_CONNECTIONS):
    """uvicorn's HTTP protocol class (by its --http name) with the deadline and the bound."""
    if http == "auto":
        try:
            import httptools  # noqa: F401  # heavy: the C HTTP parser, asked for where it is installed
            http = "httptools"
        except ImportError:
            http = "h11"
    if http == "httptools":
        from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol as base  # heavy: uvicorn, to serve
    else:
        from uvicorn.protocols.http.h11_impl import H11Protocol as base  # heavy: uvicorn, to serve

    class Guarded(base):
        def connection_made(self, transport):
            super().connection_made(transport)
            self._opened = time.monotonic()
            self._served = 0
            self._deadline = None
            self._arm()
            if len(self.connections) > max_connections:
                waiting = [c for c in self.connections
                           if c is not self and getattr(c, "_deadline", None) is not None]
                # A client that has never had an answer goes first (an idle robot between
                # two posts has had many), then the oldest.
                victim = min(waiting, key=lambda c: (c._served > 0, c._opened), default=self)
                victim._cut_off()

        def data_received(self, data):
            super().data_received(data)
            cycle = self.cycle
            if cycle is not None and not cycle.more_body and not cycle.response_complete:
                self._disarm()  # the request is in; answering it has no deadline

        def on_response_complete(self):
            super().on_response_complete()
            self._served += 1
            if not self.transport.is_closing():
                self._arm()  # the next request, if any, must arrive in time too

        def connection_lost(self, exc):
            self._disarm()
            super().connection_lost(exc)

        def _arm(self):
            self._disarm()
            self._deadline = self.loop.call_later(request_timeout, self._cut_off)

        def _disarm(self):
            if getattr(self, "_deadline", None) is not None:
                self._deadline.cancel()
                self._deadline = None

        def _cut_off(self):
            self._deadline = None
            if not self.transport.is_closing():
                self.transport.close()

    Guarded.__name__ = f"Guarded{base.__name__}"
    return Guarded
