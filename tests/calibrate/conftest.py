"""A twin capture rendered once per session, and helpers that edit copies of it.

Small on purpose (rendering is the slow part): head_1280_tilted (strong
distortion, tilted and offset sheet) at 0.4 scale, a 9x6 chessboard, 7 free
views and 9 axis readings, 2x2 sub-pixel rays (the squares are area-sampled exactly).
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

CHESS = {"type": "chessboard", "inner_corners": [9, 6], "square_mm": 2.5}


def _fail(key, problem):
    raise ValueError(f"{key}: {problem}")


@pytest.fixture(scope="session")
def capture_dir(tmp_path_factory) -> Path:
    from scanner.calibrate.target import target_from_doc
    from scanner.twin.calib_render import render_capture, scaled_rig
    from scanner.twin.rig import load_rig

    rig = scaled_rig(load_rig("head_1280_tilted"), 0.5)
    out = tmp_path_factory.mktemp("calib") / "capture"
    return render_capture(rig, target_from_doc(CHESS, _fail), CHESS, out, n_free=7,
                          thetas_deg=np.arange(-40.0, 40.1, 10.0), ss=2, seed=3)


@pytest.fixture
def edited(capture_dir, tmp_path):
    """``edited(change)``: a copy of the session capture whose capture.json ``change(doc)`` edited in place."""
    def make(change) -> Path:
        out = tmp_path / "edited"
        shutil.copytree(capture_dir, out)
        doc = json.loads((out / "capture.json").read_text())
        change(doc)
        (out / "capture.json").write_text(json.dumps(doc))
        return out
    return make


@pytest.fixture
def scanhead():
    """``scanhead([...])``: the scanhead command line in this process; its exit code."""
    from scanner.cli import main
    return main
