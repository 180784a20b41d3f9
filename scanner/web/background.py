"""The service and its pages in a background thread (one event loop, as ``scanhead serve`` runs them), for the
tests and bench/bench_web.py: they are the browsers and the NC around it."""
from __future__ import annotations

import asyncio
import logging
import socket
import threading
import time

__all__ = ["ServedInThread", "free_port"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ServedInThread:
    """A simulated station's service and pages on 127.0.0.1 (free ports); ``clock_skew_s`` moves the pages'
    wall clock (session expiry, login rate limit)."""

    def __init__(self, cfg, render_workers: int = 1):
        self.cfg = cfg
        self.render_workers = render_workers
        self.clock_skew_s = 0.0
        self.ready = threading.Event()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._thread, name="served", daemon=True)

    def _thread(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # raised again by start()
            self.error = exc
            self.ready.set()

    async def _main(self) -> None:
        from scanner.controller.service import running_service
        from scanner.controller.sim_machine import SimulatedMachine
        from scanner.web import running_web

        self.loop = asyncio.get_running_loop()
        self.stop = asyncio.Event()
        with SimulatedMachine(self.cfg, render_workers=self.render_workers) as world:
            async with running_service(self.cfg, world, nc_port=free_port()) as service:
                async with running_web(service, port=0, clock=lambda: time.time() + self.clock_skew_s) as web:
                    self.world, self.service, self.url = world, service, web.url
                    self.ready.set()
                    await self.stop.wait()

    def start(self) -> "ServedInThread":
        self._root_level = logging.getLogger().level
        logging.getLogger().setLevel(logging.INFO)  # as scanhead serve logs (the log page shows INFO)
        self.thread.start()
        self.ready.wait(120)
        if self.error is not None:
            raise self.error
        return self

    def call(self, coro, timeout_s: float = 60.0):
        """Run ``coro`` in the service's loop (the NC twin talks from there, like any other client)."""
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout_s)

    def close(self) -> None:
        self.loop.call_soon_threadsafe(self.stop.set)
        self.thread.join(30)
        logging.getLogger().setLevel(self._root_level)
