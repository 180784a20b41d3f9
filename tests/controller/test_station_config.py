"""The station configuration's corner responses: checked at load, picked by the scan's step."""
from __future__ import annotations

from pathlib import Path

import pytest

from scanner.controller.station_config import load_station
from scanner.paths import profiles_dir
from scanner.toml_schema import SchemaError

SIM = profiles_dir() / "stations" / "sim.toml"


def test_the_sim_station_applies_the_response_of_the_scan_s_step():
    cfg = load_station(SIM)
    assert cfg.corner_response_for(2.0).name == "default_endmill_4f_12_2deg.toml"
    assert cfg.corner_response_for(1.0).name == "default_endmill_4f_12_1deg.toml"
    assert cfg.corner_response_for(0.5) is None


def _station(tmp_path: Path, responses: str) -> Path:
    lines = SIM.read_text(encoding="utf-8").splitlines()
    k = next(i for i, line in enumerate(lines) if line.startswith("corner_responses"))
    lines[k:k + 2] = [f"corner_responses = {responses}"]
    path = tmp_path / "station.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_a_bad_or_doubled_response_is_refused_at_load(tmp_path: Path):
    two = '["corner_response/default_endmill_4f_12_2deg.toml", "corner_response/default_endmill_4f_12_2deg.toml"]'
    with pytest.raises(SchemaError, match=r"corner_responses\[1\]: .* both for a 2 deg step"):
        load_station(_station(tmp_path, two))
    bad = tmp_path / "bad.toml"
    bad.write_text("step_deg = 2.0\n", encoding="utf-8")
    with pytest.raises(SchemaError, match=r"station.toml: corner_responses\[0\]: .*bad.toml: edge_blur_mm: missing"):
        load_station(_station(tmp_path, f'["{bad}"]'))
    assert load_station(_station(tmp_path, "[]")).corner_response_for(2.0) is None
