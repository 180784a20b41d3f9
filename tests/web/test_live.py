"""The machine page's live view while the NC runs a (two-step) scan: server-sent events through the real
server, the latest frame with its extracted line, the fault in words, and the scan's row in the history."""
from __future__ import annotations

import json
import threading
import time

import cv2
import httpx
import numpy as np

from machine_interface.nc.sim_nc import SimulatedNc


def _listen(url: str, events: list, stop: threading.Event, frames: dict) -> None:
    """An EventSource's reading of /machine/events; grabs cam0's picture once a step has been extracted."""
    with httpx.Client(base_url=url, timeout=60.0) as c, c.stream("GET", "/machine/events") as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if line.startswith("data: "):
                doc = json.loads(line[6:])
                doc["received_s"] = time.time()
                events.append(doc)
                if doc["step"] and "cam0" not in frames:
                    frames["cam0"] = c.get("/machine/frame/cam0.png")
                if doc["state"] in ("done", "fault", "aborted") or stop.is_set():
                    return


def test_an_operator_watches_a_scan_live(served):
    events: list[dict] = []
    frames: dict = {}
    stop = threading.Event()
    listener = threading.Thread(target=_listen, args=(served.url, events, stop, frames), daemon=True)
    listener.start()
    while not events:  # the stream opens with the state as it is
        time.sleep(0.01)
    assert events[0]["state"] == "idle"

    async def nc_runs_a_scan():
        async with SimulatedNc("127.0.0.1", served.service.nc.config.port) as nc:
            await nc.command("start", profile_number=1)
            st = await nc.wait_state("done", "fault", "aborted", timeout_s=120)
            return st

    try:
        st = served.call(nc_runs_a_scan(), timeout_s=150)
        listener.join(30)
    finally:
        stop.set()
    states = [e["state"] for e in events]
    assert states[-1] == st.state and {"homing", "scanning", "analysing"} <= set(states), states
    steps = [(e["step"], e["steps"]) for e in events if e["state"] == "scanning" and e["step"]]
    assert steps and steps[-1] == (2, 2)
    assert max(e["progress_pct"] for e in events) == 100.0
    latency_s = [e["received_s"] - e["sent_s"] for e in events[1:]]
    print(f"live view: {len(events)} events, latency median {sorted(latency_s)[len(latency_s) // 2] * 1e3:.1f} ms")

    png = frames["cam0"]
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    img = cv2.imdecode(np.frombuffer(png.content, np.uint8), cv2.IMREAD_COLOR)
    red = (img[..., 2] > 200) & (img[..., 1] < 60) & (img[..., 0] < 60)
    assert red.sum() > 20, "the extracted line is drawn over the frame"

    last = events[-1]
    if st.state == "fault":  # two steps rarely back a result: the operator reads why and what to do
        assert last["fault_what"] and last["fault_todo"] and last["fault_detail"]
    else:
        assert last["result"]

    def row():
        rows, _ = served.service.history.search()
        return next((r for r in rows if r.family == "live"), None)

    deadline = time.monotonic() + 20
    while row() is None and time.monotonic() < deadline:  # written in a worker thread after the scan
        time.sleep(0.05)
    r = row()
    assert r.outcome == st.state and r.fault_code == st.error_code and r.head_serial == "EMU-0001"
    assert r.recording and r.duration_s > 0 and r.tool_id == "twin:endmill_4f_12"

    async def back_to_idle():
        async with SimulatedNc("127.0.0.1", served.service.nc.config.port) as nc:
            if st.state == "done":
                await nc.command("ack", ack_seq=(await nc.result()).seq)
            else:
                await nc.command("reset")
            await nc.wait_state("idle", timeout_s=10)

    served.call(back_to_idle())

