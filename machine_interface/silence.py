"""A supervisor's clock: how long a peer has been silent while we listened.

A monitor in a user-space process measures two things at once: the peer's
silence and its own scheduling latency. When the process is not scheduled (a
loaded PC, a long call holding the GIL), the peer's heartbeats wait in the bus
queue and are handled late; a check that runs first after the stall would see a
silence the peer never had. So each check counts at most one check period of
elapsed time: a stall of ours costs the peer one period, not a fault, and a
peer that is really silent is still declared so after ``timeout_s`` of checks
that ran on time (after ``timeout_s / step_s`` checks under any load).
Heartbeat consumers use it, and so do the axis's waits for a drive's answer
(a target reached, a state): that answer, too, may be queued behind a stall.
"""
from __future__ import annotations


class SilenceClock:
    """Silence of a peer, in seconds of our own checks (``heard`` resets it).

    ``timeout_s``: the consumer heartbeat time; ``step_s``: the nominal check
    period, the most one check may count. Times are ``time.monotonic()`` s.
    Not thread-safe: call under the caller's lock.
    """

    def __init__(self, timeout_s: float, step_s: float):
        if not 0 < step_s <= timeout_s:
            raise ValueError(f"need 0 < step_s <= timeout_s, got {step_s} and {timeout_s}")
        self.timeout_s, self.step_s = timeout_s, step_s
        self._silent_s, self._since = 0.0, None

    def heard(self, now: float) -> None:
        self._silent_s, self._since = 0.0, now

    def check(self, now: float) -> bool:
        """Count the time since the last call; True once the peer is silent beyond the timeout."""
        if self._since is None:
            self._since = now
        self._silent_s += min(max(now - self._since, 0.0), self.step_s)
        self._since = now
        return self._silent_s > self.timeout_s

    @property
    def silent_s(self) -> float:
        return self._silent_s
