"""scanhead scan/serve on the command line: clear one-line errors, nothing half-started."""
import subprocess
import sys
from pathlib import Path

import pytest

from scanner.cli import main


@pytest.mark.skipif(Path("/sys/class/net/can0").exists(), reason="this machine has a real CAN interface")
def test_scan_on_a_station_whose_devices_are_absent_is_one_line_and_exit_1():
    r = subprocess.run([sys.executable, "-m", "scanner.cli", "scan", "--station", "grinder"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("scanhead scan: BusError: cannot open CAN socketcan:can0")


def test_sim_options_on_a_real_station_are_refused(capsys):
    assert main(["scan", "--station", "grinder", "--tool", "endmill_4f_12"]) == 2
    assert "need a simulated station" in capsys.readouterr().err


def test_unknown_station_file(capsys, tmp_path):
    assert main(["serve", "--station", str(tmp_path / "nope.toml")]) == 2
    assert "file not found" in capsys.readouterr().err
