"""``scanhead serve``'s pages on the simulated station, served by the real uvicorn server on 127.0.0.1.

The service (NC link, controller, twin devices) and the web server run in one
event loop in a background thread (ServedInThread), as ``scanhead serve`` runs
them; the tests are the browsers (httpx, Chromium) and the NC (SimulatedNc).
Results shown are small synthetic result files with their history rows: no
scan is rendered for them.
"""
from __future__ import annotations

import json
from datetime import datetime, timedelta, timezone
from pathlib import Path

import httpx
import pytest

from scanner.controller.station_config import load_station
from tests.controller.test_service_e2e import FAMILY
from scanner.web.auth import Users
from scanner.web.background import ServedInThread

USER, PASSWORD = "service", "correct horse battery"
TOOL = "T-4711"

TINY_FAMILY = FAMILY.format(step=20.0, sweep=40.0)  # two steps


def result_doc(diameter_mm: float, wear_mm: float) -> dict:
    """A small regrind-result/1 document of a worn 2-flute tool, as the analysis writes it."""
    teeth = [{"index": i, "edge_angle_deg": 10.0 + 180 * i, "edge_distance_mm": diameter_mm / 2, "rake_deg": 8.0,
              "clearance_deg": 8.0 + i, "wedge_deg": 74.0, "helix_deg": 30.0} for i in range(2)]
    strategies = {name: {"new_diameter_mm": diameter_mm - d, "teeth": [
        {"index": i, "rake_depth_mm": 0.01 * (i + 1), "clearance_depth_mm": 0.02 * (i + 1)} for i in range(2)]}
        for name, d in (("keep_length", 0.02), ("keep_diameter", 0.0), ("min_removal", 0.01))}
    return {"format": "regrind-result/1",
            "tool": {"flutes": 2, "diameter_mm": diameter_mm, "runout_mm": 0.004, "helix_deg": 30.0},
            "teeth": teeth,
            "sections": [{"z_mm": 45.0, "diameter_mm": diameter_mm, "envelope_diameter_mm": diameter_mm - 0.01,
                          "runout_mm": 0.004, "teeth": teeth}],
            "stock_removal": {"reference": "family tiny", "strategies": strategies},
            "wear": {"teeth": [{"index": i, "flank_wear_mm": wear_mm * (i + 1), "rake_wear_mm": 0.01,
                                "chipped_zones_mm": [[44.0, 46.0]] if i else []} for i in range(2)]},
            "warnings": ["tooth 1: the clearance face is short at z 45 mm: its angle is less certain"],
            "analysis": {"step_deg": 1.0, "turn_deg": 359.0, "noise_mm": 0.002}}


def seed_results(cfg, history) -> list[str]:
    """Three scans of one tool (two regrinds and a fault) and one of another, with result files."""
    results = Path(cfg.raw["scan"]["data_dir"]) / "results"
    results.mkdir(parents=True, exist_ok=True)
    t0 = datetime(2025, 6, 2, 9, 30, tzinfo=timezone.utc)  # before the live tests' scans of today
    names = []
    for k, (tool, outcome, dia, wear) in enumerate([(TOOL, "done", 12.0, 0.03), (TOOL, "done", 11.96, 0.05),
                                                    (TOOL, "fault", None, None), ("T-9", "done", 20.0, 0.01)]):
        name = f"2025060{2 + k}T093000-2"
        doc = result_doc(dia, wear) if outcome == "done" else None
        if doc is not None:
            (results / f"{name}.json").write_text(json.dumps(doc))
            plots = results / f"{name}.plots"
            plots.mkdir()
            (plots / "edges_unrolled.png").write_bytes(_png())
            (results / f"{name}.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")
        from scanner.history.recorder import summary_of

        history.add(station=cfg.raw["name"], scan_seq=k + 1, name=name, started_utc=t0 + timedelta(days=30 * k),
                    duration_s=300.0, outcome=outcome, fault_code=10 if outcome == "fault" else 0,
                    fault_message="untrusted: reflections" if outcome == "fault" else "", tool_id=tool,
                    profile_number=2, family="tiny", strategy=None, head_serial="EMU-0001", calibration="sim",
                    software_version="0.1.0", recording=None,
                    result=str(results / f"{name}.json") if doc else None, **summary_of(doc))
        names.append(name)
    return names


def _png() -> bytes:
    import cv2
    import numpy as np

    return cv2.imencode(".png", np.full((20, 30), 200, np.uint8))[1].tobytes()


@pytest.fixture(scope="package")
def served(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("web")
    (tmp / "tiny.toml").write_text(TINY_FAMILY)
    (tmp / "live.toml").write_text(TINY_FAMILY)  # the live tests' scans: their own family in the history
    cfg = load_station("sim")
    cfg.raw["scan"]["data_dir"] = str(tmp / "data")
    cfg.raw["families"] = {"1": str(tmp / "live.toml"), "2": str(tmp / "tiny.toml")}
    cfg.raw["sim"]["rig"] = "head_1280"
    cfg.raw["axis"]["channel"] = "web-tests"
    cfg.raw["web"]["credentials"] = str(tmp / "users.toml")
    cfg.raw["web"]["login_attempts_per_min"] = 3
    Users(tmp / "users.toml").set(USER, PASSWORD)
    s = ServedInThread(cfg).start()
    s.names = seed_results(cfg, s.service.history)
    yield s
    s.close()


@pytest.fixture(autouse=True)
def a_minute_later(served):
    """Each test starts a minute after the last one's failed logins (the rate limit counts per address and
    every test client is 127.0.0.1)."""
    yield
    served.clock_skew_s += 61.0


@pytest.fixture
def client(served):
    with httpx.Client(base_url=served.url, timeout=30.0, follow_redirects=True) as c:
        yield c


def login(client, user: str = USER, password: str = PASSWORD) -> httpx.Response:
    page = client.get("/login")
    return client.post("/login", data={"user": user, "password": password, "csrf": csrf_of(page.text)})


def csrf_of(html: str) -> str:
    import re

    return re.search(r'name="csrf" value="([^"]+)"', html).group(1)
