"""The issue's load campaign (10 pollers, 20 Hz republish) as a test; SCANHEAD_SLOW=1 only.

The figures themselves come from bench/bench_modbus.py; this asserts the
correctness part of its output: no torn read, no error.
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench" / "bench_modbus.py"


@pytest.mark.skipif(not os.environ.get("SCANHEAD_SLOW"), reason="long load campaign: set SCANHEAD_SLOW=1")
def test_ten_pollers_no_torn_reads():
    out = subprocess.run([sys.executable, str(BENCH), "--clients", "10", "--seconds", "5"],
                         capture_output=True, text=True, timeout=120, check=True).stdout
    accepted, torn, errors = map(int, re.search(r"(\d+) accepted, \d+ retried, torn (\d+), errors (\d+)", out).groups())
    assert (torn, errors) == (0, 0) and accepted > 100, out
