"""The scan state machine (``transitions``' asyncio machine).

    idle ─start─► homing ─homed─► scanning ─scanned─► analysing ─analysed─► publishing ─published─► done
      ▲                 └──────────── abort ──────────────┴──────────────────┘                      │
      └──────── reset (fault, aborted, done) / acknowledge (done) ◄────── fail (any state) ─► fault ─┘

Callbacks stay short: each busy state starts its work as an asyncio task that
reports back with a trigger (``homed``, ``scanned``, ...), so timeouts,
``abort`` and status reads are never blocked by a long await (ecosystem
notes, transitions 0.9). Blocking device calls run in worker threads.

Safety: leaving any busy state for ``fault`` or ``aborted`` cancels the work,
switches the laser off and stops the axis, in that order, before anything
else happens.
"""
from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import dataclass, field
from typing import Any, Awaitable, Callable, Protocol

from transitions.extensions.asyncio import AsyncMachine, AsyncTimeout
from transitions.extensions.states import add_state_features

log = logging.getLogger(__name__)

BUSY = ("homing", "scanning", "analysing", "publishing")
STATES = ("idle", *BUSY, "done", "fault", "aborted")


class StatusSink(Protocol):
    """Where the controller reports: the NC link (or a console in a demo)."""

    async def set_status(self, state: str, error_code: int = 0, progress_pct: float = 0.0,
                         scan_seq: int | None = None) -> None: ...

    async def publish_result(self, result: dict) -> None: ...

    async def invalidate_result(self) -> None: ...


class ScanFailure(Exception):
    """A scan could not complete; ``code`` is the status error code the NC sees."""

    def __init__(self, code: str, message: str):
        self.code = code
        super().__init__(message)


@dataclass
class ScanRequest:
    """What the NC asked for: a tool-family profile number and a regrind strategy."""

    profile_number: int
    strategy: str | None = None


@dataclass
class Work:
    """The station's long operations; each is a coroutine function.

    ``scan`` gets a progress callback (percent) and returns whatever
    ``analyse`` takes; ``analyse`` returns a ``regrind-result/1`` document.
    """

    home: Callable[[ScanRequest], Awaitable[None]]
    scan: Callable[[ScanRequest, Callable[[float], Awaitable[None]]], Awaitable[Any]]
    analyse: Callable[[ScanRequest, Any], Awaitable[dict]]
    make_safe: Callable[[], Awaitable[None]]  # laser off, axis stopped; must not raise


@add_state_features(AsyncTimeout)
class _Machine(AsyncMachine):
    pass


@dataclass
class Timeouts:
    homing_s: float = 120.0
    scanning_s: float = 900.0
    analysing_s: float = 120.0
    publishing_s: float = 10.0


@dataclass
class ScanController:
    """The model of the state machine: owns the current scan and its task."""

    work: Work
    status: StatusSink
    timeouts: Timeouts = field(default_factory=Timeouts)
    error_code_of: Callable[[str], int] = lambda code: 1  # maps ScanFailure codes to NC codes

    def __post_init__(self) -> None:
        states = [{"name": "idle"}, {"name": "done"}, {"name": "fault"}, {"name": "aborted"}]
        for name in BUSY:
            states.append({"name": name, "timeout": getattr(self.timeouts, f"{name}_s"),
                           "on_timeout": "_on_state_timeout"})
        self.machine = _Machine(
            model=self, states=states, initial="idle", queued=True, auto_transitions=False,
            transitions=[
                {"trigger": "start", "source": ["idle", "done", "aborted"], "dest": "homing",
                 "before": "_accept"},
                {"trigger": "homed", "source": "homing", "dest": "scanning"},
                {"trigger": "scanned", "source": "scanning", "dest": "analysing", "before": "_keep"},
                {"trigger": "analysed", "source": "analysing", "dest": "publishing", "before": "_keep"},
                {"trigger": "published", "source": "publishing", "dest": "done"},
                {"trigger": "abort", "source": list(BUSY), "dest": "aborted"},
                {"trigger": "fail", "source": list(STATES), "dest": "fault", "before": "_record_failure"},
                {"trigger": "reset", "source": ["fault", "aborted", "done"], "dest": "idle"},
                {"trigger": "acknowledge", "source": "done", "dest": "idle"},
            ],
            after_state_change="_report",
        )
        self.request: ScanRequest | None = None
        self.scan_seq = 0
        self.progress_pct = 0.0
        self.error_code = 0
        self.error_message = ""
        self.result: dict | None = None
        self._payload: Any = None
        self._task: asyncio.Task | None = None
        self.history: list[tuple[float, str]] = []
        # called (synchronously, so keep them short) after every state change and progress report: the web
        # pages' live view and the scan history watch the machine through these
        self.listeners: list[Callable[["ScanController"], None]] = []

    # -- triggers' helpers -------------------------------------------------
    def can_start(self) -> bool:
        return self.state in ("idle", "done", "aborted")

    def _accept(self, request: ScanRequest) -> None:
        self.request = request
        self.scan_seq += 1
        self.progress_pct = 0.0
        self.error_code, self.error_message = 0, ""
        self.result = None

    def _keep(self, payload: Any) -> None:
        self._payload = payload

    def _record_failure(self, exc: BaseException) -> None:
        code = exc.code if isinstance(exc, ScanFailure) else "internal"
        self.error_code = self.error_code_of(code)
        self.error_message = f"{code}: {exc}"
        log.error("scan %d failed in %s: %s", self.scan_seq, self.state, self.error_message)

    async def _report(self, *_: Any) -> None:
        state = self.state
        await self.status.set_status(state, self.error_code, self.progress_pct, self.scan_seq)
        self.history.append((time.monotonic(), state))  # after the report: wait_for counts on it
        self._notify()

    def _notify(self) -> None:
        for listener in list(self.listeners):
            try:
                listener(self)
            except Exception:  # a watcher's bug must not stop the scan
                log.exception("controller listener %r failed", listener)

    # -- state entries: start the work as a task, come back with a trigger --
    async def on_enter_homing(self, *_: Any) -> None:
        await self.status.invalidate_result()
        self._spawn(self.work.home(self.request), self.homed)

    async def on_enter_scanning(self, *_: Any) -> None:
        self._spawn(self.work.scan(self.request, self._progress), self.scanned)

    async def on_enter_analysing(self, *_: Any) -> None:
        self._spawn(self.work.analyse(self.request, self._payload), self.analysed)

    async def on_enter_publishing(self, *_: Any) -> None:
        self.result = self._payload
        self._spawn(self._publish(self._payload), self.published)

    def on_enter_idle(self, *_: Any) -> None:
        self.error_code, self.error_message = 0, ""

    async def on_enter_fault(self, *_: Any) -> None:
        await self._cancel_and_make_safe()

    async def on_enter_aborted(self, *_: Any) -> None:
        await self._cancel_and_make_safe()

    async def _on_state_timeout(self, *_: Any) -> None:
        await self.fail(ScanFailure("timeout", f"{self.state} took longer than "
                                               f"{getattr(self.timeouts, f'{self.state}_s')} s"))

    # -- the work ----------------------------------------------------------
    def _spawn(self, work: Awaitable[Any], then: Callable[..., Awaitable[Any]]) -> None:
        """Run ``work`` as a task; its outcome is reported by a trigger fired from a
        new task, never from inside the work (whose task may be cancelled by it)."""
        loop = asyncio.get_running_loop()
        task = loop.create_task(work)
        self._task = task

        def done(t: asyncio.Task) -> None:
            if t.cancelled() or t is not self._task:
                return  # aborted, failed or superseded: the machine has moved on
            exc = t.exception()
            loop.create_task(self.fail(exc) if exc is not None else then(t.result()))

        task.add_done_callback(done)

    async def _progress(self, pct: float) -> None:
        self.progress_pct = pct
        await self.status.set_status(self.state, 0, pct, self.scan_seq)
        self._notify()

    async def _publish(self, result: dict) -> None:
        try:
            await self.status.publish_result(result)
        except Exception as exc:  # e.g. a value the register map cannot encode
            raise ScanFailure("publish", f"{type(exc).__name__}: {exc}") from exc
        self.progress_pct = 100.0

    async def _cancel_and_make_safe(self) -> None:
        task, self._task = self._task, None
        if task is not None and not task.done():
            task.cancel()
            try:
                await task
            except (asyncio.CancelledError, Exception):
                pass
        await self.work.make_safe()

    async def wait_for(self, *states: str, timeout_s: float = 60.0) -> str:
        """Wait until the machine is in one of ``states`` and has reported it (for callers and tests).

        The state changes before its entry callback reports it to the status sink; a caller that saw
        the state alone could read the sink before the report (seen on a loaded PC: 'done' missing)."""
        deadline = time.monotonic() + timeout_s
        while self.state not in states or (self.history and self.history[-1][1] != self.state):
            if time.monotonic() > deadline:
                raise TimeoutError(f"controller still {self.state} after {timeout_s} s, wanted {states}")
            await asyncio.sleep(0.01)
        return self.state
