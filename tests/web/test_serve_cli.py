"""``scanhead serve`` as the service unit runs it: it prints where its pages are, serves them from the running
station, and stops cleanly on SIGTERM (uvicorn inside must not keep the signal from the service)."""
from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx

from scanner.paths import profiles_dir
from scanner.web.background import free_port


def test_serve_prints_its_address_serves_the_pages_and_stops_on_sigterm(tmp_path):
    nc = (profiles_dir() / "nc" / "server.toml").read_text().replace("port = 502", f"port = {free_port()}")
    (tmp_path / "nc.toml").write_text(nc)
    station = (profiles_dir() / "stations" / "sim.toml").read_text()
    station = station.replace('nc = "nc/server.toml"', f'nc = "{tmp_path / "nc.toml"}"')
    station = station.replace('data_dir = "out/sim"', f'data_dir = "{tmp_path / "data"}"')
    station = station.replace("port = 8080", "port = 0").replace('channel = "scanhead-sim"', 'channel = "serve-cli"')
    (tmp_path / "station.toml").write_text(station)
    proc = subprocess.Popen([str(Path(sys.executable).parent / "scanhead"), "serve", "--station",
                             str(tmp_path / "station.toml")], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True)
    try:
        line = proc.stdout.readline()  # blocks until the pages are up (or the process ends)
        m = re.match(r"scanhead serve: pages on (http://127\.0\.0\.1:\d+)/ ", line)
        assert m, line
        page = httpx.get(m.group(1) + "/machine", timeout=30)
        assert page.status_code == 200 and "simulated grinder" in page.text
        assert httpx.get(m.group(1) + "/service", timeout=30).status_code == 303
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 0
        assert (tmp_path / "data" / "history.sqlite").exists()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
