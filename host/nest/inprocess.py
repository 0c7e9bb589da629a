"""The nest app served by uvicorn on a loopback port in a thread of this process.

For `harvester robot --virtual` and the robot app's tests: stop() and start() again keep the
port, so a client sees an outage as one.
"""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path


def free_loopback_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class InProcessServer:
    def __init__(self, db_path: Path, port: int = 0, clock=None, sync: str = "full"):
        self.db_path = Path(db_path)
        self.clock = clock  # unix seconds; a virtual trial's runs follow its simulated clock
        self.sync = sync  # the writer's commits (host.nest.db.connect)
        self.port = port or free_loopback_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self._server = self._thread = None

    def start(self, timeout: float = 30.0) -> "InProcessServer":
        # heavy: uvicorn and the app (FastAPI, pydantic), when the server starts
        import uvicorn

        from host.nest.app import create_app

        self._server = uvicorn.Server(uvicorn.Config(create_app(self.db_path, sync=self.sync, **({"clock": self.clock} if self.clock else {})), host="127.0.0.1", port=self.port,
                                                     log_level="warning", lifespan="on"))
        self._thread = threading.Thread(target=self._server.run, name="nest-server", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout
        while not self._server.started:
            if time.monotonic() > deadline or not self._thread.is_alive():
                raise RuntimeError("the nest server did not start")
            time.sleep(0.02)
        return self

    def stop(self) -> None:
        if self._server is not None:
            self._server.should_exit = True
            self._thread.join(timeout=20)
            self._server = None
