"""The scan state machine with fake work (unit level; the station tests use the real stacks)."""
import asyncio

import pytest

from scanner.controller import ScanController, ScanFailure, ScanRequest, Timeouts, Work


class Sink:
    def __init__(self):
        self.states, self.results, self.invalidated = [], [], 0

    async def set_status(self, state, error_code=0, progress_pct=0.0, scan_seq=None):
        self.states.append((state, error_code, round(progress_pct, 1), scan_seq))

    async def publish_result(self, result):
        self.results.append(result)

    async def invalidate_result(self):
        self.invalidated += 1


def make(scan_delay=0.0, fail_in=None, timeouts=None):
    log = []

    async def home(req):
        log.append("home")
        if fail_in == "home":
            raise ScanFailure("axis", "drive fault 0x7300")

    async def scan(req, progress):
        for i in range(4):
            await asyncio.sleep(scan_delay)
            await progress(25.0 * (i + 1))
        if fail_in == "scan":
            raise RuntimeError("camera exploded")
        return {"lines": 4}

    async def analyse(req, payload):
        assert payload == {"lines": 4}
        return {"format": "regrind-result/1", "profile": req.profile_number}

    async def make_safe():
        log.append("safe")

    sink = Sink()
    ctl = ScanController(Work(home, scan, analyse, make_safe), sink, timeouts or Timeouts(),
                         error_code_of={"axis": 10, "timeout": 20, "internal": 99}.get)
    return ctl, sink, log


def run(coro):
    return asyncio.run(coro)


def test_happy_path_publishes_and_reports_every_state():
    async def go():
        ctl, sink, log = make()
        await ctl.start(ScanRequest(3))
        await ctl.wait_for("done", timeout_s=5)
        assert sink.results == [{"format": "regrind-result/1", "profile": 3}]
        seen = [s for s, *_ in sink.states]
        for st in ("homing", "scanning", "analysing", "publishing", "done"):
            assert st in seen
        assert ("scanning", 0, 100.0, 1) in sink.states
        assert sink.invalidated == 1 and log == ["home"]
        await ctl.acknowledge()
        assert ctl.state == "idle"
    run(go())


def test_start_refused_while_busy():
    async def go():
        ctl, sink, _ = make(scan_delay=0.05)
        await ctl.start(ScanRequest(1))
        await ctl.wait_for("scanning")
        assert not ctl.can_start()
        from transitions import MachineError
        with pytest.raises(MachineError):
            await ctl.start(ScanRequest(2))
        await ctl.abort()
    run(go())


def test_failure_makes_safe_and_names_the_cause():
    async def go():
        ctl, sink, log = make(fail_in="home")
        await ctl.start(ScanRequest(1))
        await ctl.wait_for("fault")
        assert log == ["home", "safe"]
        assert ctl.error_code == 10 and "drive fault" in ctl.error_message
        assert sink.states[-1][:2] == ("fault", 10)
        assert sink.results == []
        await ctl.reset()
        assert ctl.state == "idle" and ctl.error_code == 0
        assert sink.states[-1][:2] == ("idle", 0)
    run(go())


def test_unexpected_exception_is_an_internal_fault():
    async def go():
        ctl, sink, log = make(fail_in="scan")
        await ctl.start(ScanRequest(1))
        await ctl.wait_for("fault")
        assert ctl.error_code == 99 and "camera exploded" in ctl.error_message
        assert log[-1] == "safe"
    run(go())


def test_abort_cancels_the_work_and_makes_safe():
    async def go():
        ctl, sink, log = make(scan_delay=0.2)
        await ctl.start(ScanRequest(1))
        await ctl.wait_for("scanning")
        await ctl.abort()
        assert ctl.state == "aborted" and log[-1] == "safe"
        await asyncio.sleep(0.5)  # the cancelled scan never reports back
        assert ctl.state == "aborted" and sink.results == []
        await ctl.start(ScanRequest(1))  # a new scan may start after an abort
        await ctl.abort()
    run(go())


def test_state_timeout_is_a_fault():
    async def go():
        ctl, sink, log = make(scan_delay=0.5, timeouts=Timeouts(scanning_s=0.2))
        await ctl.start(ScanRequest(1))
        await ctl.wait_for("fault", timeout_s=3)
        assert ctl.error_code == 20 and "scanning took longer" in ctl.error_message
        assert log[-1] == "safe"
    run(go())
