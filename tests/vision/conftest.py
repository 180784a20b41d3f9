"""Twin frames shared by the extraction and fusion tests (rendered once per session)."""
import pytest

from scanner.tool_model import load_tool
from scanner.twin import load_rig, render_frame

@pytest.fixture(scope="session")
def twin():
    tool, rig = load_tool("endmill_4f_12"), load_rig("head_1280")
    frames = {(th, cam): render_frame(tool, rig, cam, th, seed=7)
              for th in (10.0, 55.0) for cam in rig.calibration.cameras}
    return tool, rig, frames
