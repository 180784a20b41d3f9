"""``scanhead camera list|grab`` against the GigE Vision fake camera on loopback."""
import cv2
import numpy as np

from scanner.cli import main


def test_list_at_loopback_shows_the_camera(fake_tool, capsys):
    serial, _ = fake_tool("TOOL-CLI")
    assert main(["camera", "list", "--address", "127.0.0.1"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split() == ["vendor", "model", "serial", "address", "protocol"]
    assert out[1].split() == ["Aravis", "Fake", serial, "127.0.0.1", "GigEVision"]


def test_grab_writes_the_cameras_frame_as_png(fake_tool, tmp_path, capsys):
    serial, _ = fake_tool("TOOL-GRAB")
    out = tmp_path / "frame.png"
    assert main(["camera", "grab", "--camera", serial, "--address", "127.0.0.1", "--out", str(out),
                 "--exposure-us", "10000"]) == 0
    frame = cv2.imread(str(out), cv2.IMREAD_UNCHANGED)
    fid = int(capsys.readouterr().out.split("frame id ")[1].split(",")[0])
    y, x = np.mgrid[0:frame.shape[0], 0:frame.shape[1]]
    assert frame.dtype == np.uint8 and np.array_equal(frame, ((x + y + fid) % 255).astype(np.uint8))


def test_grab_of_an_absent_camera_is_one_line_naming_it(capsys):
    assert main(["camera", "grab", "--camera", "NOBODY", "--address", "127.0.0.1", "--out", "x.png"]) == 1
    assert "camera NOBODY: no GenICam camera answers at '127.0.0.1'" in capsys.readouterr().err
