"""The web pages of ``scanhead serve`` (docs/web.md): Starlette on uvicorn, in the service's own event loop.

:func:`running_web` serves :func:`~scanner.web.app.create_app` of a running
service on the station's ``[web]`` address until the block ends.
"""
from __future__ import annotations

import asyncio
import contextlib
import socket
from typing import AsyncIterator

__all__ = ["running_web", "WebServer"]


class WebServer:
    def __init__(self, app, sock: socket.socket):
        import uvicorn

        self.app, self.sock = app, sock
        host, port = sock.getsockname()[:2]
        self.url = f"http://{f'[{host}]' if ':' in host else host}:{port}"
        # lifespan off: the service around it owns start and stop; no access log per request (the scan's log);
        # open live views (event streams never end by themselves) are cut 1 s after a stop
        self.server = uvicorn.Server(uvicorn.Config(app, lifespan="off", log_level="warning", access_log=False,
                                                    timeout_graceful_shutdown=1))


def _bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((host, port))
    sock.listen(128)
    sock.setblocking(False)
    return sock


@contextlib.asynccontextmanager
async def running_web(service, host: str | None = None, port: int | None = None, **app_options) -> AsyncIterator[WebServer]:
    """The pages of ``service`` served on ``host:port`` (default: the station's ``[web]``) while the block runs."""
    from scanner.web.app import create_app

    web = service.station.config.raw["web"]
    sock = _bind(host or web["host"], web["port"] if port is None else port)
    app = create_app(service, **app_options)
    ws = WebServer(app, sock)
    task = asyncio.get_running_loop().create_task(ws.server.serve(sockets=[sock]), name="web")
    try:
        while not ws.server.started:
            if task.done():
                task.result()  # raises why it did not start
                raise OSError(f"web server on {ws.url} did not start")
            await asyncio.sleep(0.01)
        yield ws
    finally:
        app.state.live.close()
        ws.server.should_exit = True
        with contextlib.suppress(Exception):
            await task
        sock.close()
        app.state.detach()
