"""Camera tests run against Aravis' GigE Vision fake camera on loopback: the arv-fake-gv-camera-0.8
process (Debian aravis-tools) or the in-process one the sim station feeds (firmware_host.cameras.gige_twin).

Without Aravis they skip, saying what is missing; under CI=true that skip is a failure, so a CI
machine that lost the packages cannot pass by testing nothing."""
import os
import shutil
import subprocess
import time

import pytest

from firmware_host.cameras.gige_twin import gvcp_port_free

FAKE_TOOL = "arv-fake-gv-camera-0.8"


def _unavailable(why: str):
    if os.environ.get("CI") == "true":
        pytest.fail(f"camera tests need Aravis in CI: {why} (.ci/run installs it)", pytrace=False)
    pytest.skip(why)


@pytest.fixture(autouse=True)
def aravis_module():
    from firmware_host.cameras.genicam_camera import AravisUnavailable, aravis

    try:
        module = aravis()
    except AravisUnavailable as exc:
        _unavailable(str(exc))
    if not gvcp_port_free():  # these tests start GigE cameras there
        _unavailable("127.0.0.1:3956 (GVCP) is held by another process, e.g. a simulated station running")
    return module


@pytest.fixture
def fake_tool():
    """Start ``arv-fake-gv-camera-0.8 -i 127.0.0.1 -s SERIAL [-r RATIO]``; returns (serial, process)."""
    if shutil.which(FAKE_TOOL) is None:
        _unavailable(f"{FAKE_TOOL} is not installed (Debian: aravis-tools)")
    procs = []

    def start(serial: str = "TOOL-1", lost_ratio: float = 0.0):
        assert gvcp_port_free(), "127.0.0.1:3956 is taken"
        args = [FAKE_TOOL, "-i", "127.0.0.1", "-s", serial] + (["-r", str(lost_ratio)] if lost_ratio else [])
        proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        procs.append(proc)
        deadline = time.monotonic() + 20
        while gvcp_port_free():  # bound: it answers
            assert proc.poll() is None and time.monotonic() < deadline, f"{FAKE_TOOL} did not start"
            time.sleep(0.02)
        return serial, proc

    yield start
    for proc in procs:
        proc.kill()
        proc.wait()
