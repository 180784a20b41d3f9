"""The web pages under load: page times with a tool of 1000 scans, the live view's latency during a scan, and
the scan's step time with and without five browsers watching the machine page.

    .venv/bin/python bench/bench_web.py [--scans 1000] [--steps 12] [--result out/demo/results/NAME.json]

Serves the sim station (ServedInThread) on 127.0.0.1. Pages are timed with httpx (median, p99 of 50 loads
each); the browsers are Debian's Chromium (Playwright), each on /machine, which reloads both cameras'
frames at every step. Step time: the seconds between the scan's progress reports (one per step).
"""
from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import threading
import time
from datetime import datetime, timedelta, timezone
from pathlib import Path

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from machine_interface.nc.sim_nc import SimulatedNc  # noqa: E402
from scanner.controller.station_config import load_station  # noqa: E402
from scanner.history.recorder import summary_of  # noqa: E402
from scanner.web.background import ServedInThread  # noqa: E402

TOOL = "BENCH-1"


def pct(values, q):
    return float(np.percentile(values, q))


def timed(client, path, n=50):
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        r = client.get(path)
        out.append(time.perf_counter() - t0)
        assert r.status_code == 200, (path, r.status_code)
    return f"median {statistics.median(out) * 1e3:7.1f} ms  p99 {pct(out, 99) * 1e3:7.1f} ms  ({n} loads)"


def seed(served, result: Path, scans: int) -> str:
    results = Path(served.cfg.raw["scan"]["data_dir"]) / "results"
    results.mkdir(parents=True, exist_ok=True)
    doc = json.loads(result.read_text())
    name = "20250101T000000-1"
    shutil.copy(result, results / f"{name}.json")
    plots = result.with_suffix(".plots")
    if plots.is_dir():
        shutil.copytree(plots, results / f"{name}.plots")
    t0 = datetime(2024, 1, 1, tzinfo=timezone.utc)
    h = served.service.history
    for k in range(scans):
        h.add(station="bench", scan_seq=k, name=name if k == scans - 1 else f"r{k}", started_utc=t0 + timedelta(hours=k),
              duration_s=300.0, outcome="done", fault_code=0, fault_message="", tool_id=TOOL, profile_number=1,
              family="bench", strategy=None, head_serial="EMU-0001", calibration="sim", software_version="0.1.0",
              recording=None, result=None, **{**summary_of(doc), "diameter_mm": 12.0 - 1e-4 * k})
    return name


def watch(url: str, browsers: int, stop: threading.Event, ready: threading.Event) -> None:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path="/usr/bin/chromium", args=[
            "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--no-first-run"])
        pages = [b.new_context().new_page() for _ in range(browsers)]
        for pg in pages:
            pg.goto(url + "/machine")
            pg.wait_for_function("document.body.dataset.state !== undefined")
        ready.set()
        while not stop.is_set():
            pages[0].wait_for_timeout(100)  # the browsers run on their own; this only keeps the driver alive
        b.close()


def scan_steps(served, profile: int, browsers: int) -> tuple[list[float], list[float]]:
    """Step times (s) of one scan and the live view's latencies (s) seen by an SSE reader meanwhile."""
    ctl = served.service.controller
    marks: list[float] = []
    listener = lambda c: marks.append(time.monotonic()) if c.state == "scanning" and c.progress_pct > 0 else None  # noqa: E731
    served.loop.call_soon_threadsafe(ctl.listeners.append, listener)
    latencies: list[float] = []
    stop, ready = threading.Event(), threading.Event()
    viewers = threading.Thread(target=watch, args=(served.url, browsers, stop, ready), daemon=True)
    if browsers:
        viewers.start()
        ready.wait(120)

    def sse():
        with httpx.Client(base_url=served.url, timeout=600) as c, c.stream("GET", "/machine/events") as r:
            for line in r.iter_lines():
                if line.startswith("data: "):
                    d = json.loads(line[6:])
                    latencies.append(time.time() - d["sent_s"])
                    if d["state"] in ("done", "fault", "aborted"):
                        return
    reader = threading.Thread(target=sse, daemon=True)
    reader.start()

    async def nc():
        async with SimulatedNc("127.0.0.1", served.service.nc.config.port) as n:
            await n.command("start", profile_number=profile)
            await n.wait_state("done", "fault", "aborted", timeout_s=900)
            await n.command("reset" if (await n.status()).state != "done" else "ack",
                            **({} if (await n.status()).state != "done" else {"ack_seq": (await n.result()).seq}))
            await n.wait_state("idle", timeout_s=30)
    served.call(nc(), timeout_s=1000)
    reader.join(30)
    stop.set()
    if browsers:
        viewers.join(60)
    served.loop.call_soon_threadsafe(ctl.listeners.remove, listener)
    return list(np.diff(marks)), latencies[1:]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scans", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=12)
    ap.add_argument("--browsers", type=int, default=5)
    ap.add_argument("--result", type=Path, help="a real result (with its .plots) for the result page "
                                                 "(default: the newest in out/demo/results)")
    args = ap.parse_args()
    result = args.result or max(Path("out/demo/results").glob("*-*[0-9].json"), key=lambda p: p.stat().st_mtime)
    tmp = Path(tempfile.mkdtemp(prefix="bench-web-"))
    demo = (Path(__file__).resolve().parents[1] / "profiles" / "families" / "demo-4f-d12.toml").read_text()
    (tmp / "bench.toml").write_text(demo.replace("step_deg = 2.0", f"step_deg = 6.0\nsweep_deg = {6.0 * args.steps}"))
    cfg = load_station("sim")
    cfg.raw["scan"]["data_dir"] = str(tmp / "data")
    cfg.raw["families"] = {"1": str(tmp / "bench.toml")}
    cfg.raw["sim"]["rig"] = "head_1280"
    cfg.raw["axis"]["channel"] = "bench-web"
    served = ServedInThread(cfg, render_workers=2).start()
    try:
        name = seed(served, result, args.scans)
        with httpx.Client(base_url=served.url, timeout=60) as c:
            print(f"result page ({result.name}):      {timed(c, f'/results/{name}')}")
            print(f"tool history, {args.scans} scans:     {timed(c, f'/history/tool/{TOOL}')}")
            print(f"  its plot (PNG):              {timed(c, f'/history/tool/{TOOL}/plot.png', 20)}")
            print(f"history search, page of 100:  {timed(c, f'/history?tool={TOOL}')}")
        for browsers in (0, args.browsers, 0):
            steps, lat = scan_steps(served, 1, browsers)
            print(f"scan of {args.steps} steps, {browsers} browsers watching: step median {statistics.median(steps):.3f} s "
                  f"p90 {pct(steps, 90):.3f} s; live view latency median {statistics.median(lat) * 1e3:.1f} ms "
                  f"p99 {pct(lat, 99) * 1e3:.1f} ms ({len(lat)} events)")
    finally:
        served.close()
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
