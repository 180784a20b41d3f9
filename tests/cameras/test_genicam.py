"""The GenICam backend against Aravis' GigE Vision fake camera on loopback (GVCP control, GVSP stream).

The Debian tool (a separate process) checks configuration, image data, packet loss and a camera that
dies; the in-process fake camera, fed from Python, checks the frame/trigger matching, since there a
test decides exactly which frame is sent when and with which timestamp."""
import os
import time

import numpy as np
import pytest

from firmware_host.cameras import CameraError, CameraLost, CameraTimeout, GenicamCamera, GenicamSettings
from firmware_host.cameras.genicam_camera import CameraIncomplete, SettingRefused, list_devices
from firmware_host.cameras.gige_twin import FakeGigECamera, GvcpPortTaken

SIZE = (512, 512)


def tool_camera(serial, **kw) -> GenicamCamera:
    kw = {"address": "127.0.0.1", "trigger_source": "Software", **kw}
    return GenicamCamera("cam0", GenicamSettings(id=serial, **kw), SIZE)


def test_software_triggered_frame_is_the_fake_cameras_ramp_through_gvsp(fake_tool):
    serial, _ = fake_tool("TOOL-1")
    cam = tool_camera(serial, exposure_us=10_000.0, gain_db=0.0)  # the ramp's scale is then exactly 1
    try:
        for _ in range(3):
            cam.arm()
            cam.software_trigger()
            frame = cam.grab(5.0)
            y, x = np.mgrid[0:SIZE[1], 0:SIZE[0]]
            assert frame.shape == (512, 512) and frame.dtype == np.uint8
            # the fake camera fills (x + y + frame id) % 255: every pixel crossed GVSP intact
            assert np.array_equal(frame, ((x + y + cam.last_frame_id) % 255).astype(np.uint8))
        stats = cam.stats()
        assert stats["frames"] == 3 and stats["incomplete"] == 0 and stats["received_packets"] > 3
    finally:
        cam.close()


def test_list_at_an_address_names_vendor_model_serial(fake_tool):
    serial, _ = fake_tool("TOOL-LIST")
    (dev,) = list_devices(("127.0.0.1",))
    assert (dev.vendor, dev.model, dev.serial, dev.address, dev.protocol) == (
        "Aravis", "Fake", serial, "127.0.0.1", "GigEVision")


@pytest.mark.parametrize("settings, refused", [
    ({"pixel_format": "Mono12"}, r"PixelFormat = 'Mono12' refused: the camera offers \["),
    ({"trigger_source": "Line7"}, r"TriggerSource = 'Line7' refused"),
    ({"exposure_us": 5e7}, r"ExposureTime = 50000000.0 refused: outside"),
    ({"roi_px": (0, 0, 4000, 512)}, r"region = \(0, 0, 4000, 512\) refused"),
])
def test_a_setting_the_camera_does_not_take_is_refused_at_open(fake_tool, settings, refused):
    serial, _ = fake_tool("TOOL-CFG")
    with pytest.raises(SettingRefused, match=r"camera cam0: " + refused):
        tool_camera(serial, **settings)


def test_the_camera_answering_must_be_the_one_asked_for(fake_tool):
    # Two GigE devices on one address (GVCP's port is fixed): the second one's name is answered by the
    # first. Opening "SIM-B" at 127.0.0.1 reached SIM-A's registers before the backend read the serial back.
    fake_tool("SIM-A")
    with pytest.raises(GvcpPortTaken, match="127.0.0.1:3956 is taken"):  # the sim's twin refuses to start
        FakeGigECamera("SIM-B", SIZE)
    with pytest.raises(CameraError, match=r"asked for 'SIM-B' at '127.0.0.1', but camera 'SIM-A' answered"):
        GenicamCamera("cam1", GenicamSettings(id="SIM-B", address="127.0.0.1", trigger_source="Software"), SIZE)


def test_a_second_simulated_station_on_the_machine_falls_back_saying_why(fake_tool, caplog):
    from scanner.controller.sim_machine import SimulatedMachine
    from scanner.controller.station_config import load_station

    fake_tool("OTHER-SIM")
    cfg = load_station("sim")
    cfg.raw["axis"]["channel"] = "cam-second-sim"
    with SimulatedMachine(cfg, render_workers=1) as world:
        assert not isinstance(world.camera("cam0", 0, cfg.genicam_settings("cam0")), GenicamCamera)
    assert "127.0.0.1:3956 is taken by another GigE Vision device" in caplog.text


def test_lost_packets_are_asked_again_and_an_incomplete_buffer_is_never_a_frame(fake_tool):
    serial, _ = fake_tool("TOOL-LOSS", lost_ratio=50)  # per thousand GVSP packets
    cam = tool_camera(serial)
    try:
        outcomes = []
        for _ in range(4):
            cam.arm()
            cam.software_trigger()
            try:
                frame = cam.grab(5.0)
                y, x = np.mgrid[0:SIZE[1], 0:SIZE[0]]
                assert np.array_equal(frame, ((x + y + cam.last_frame_id) % 255).astype(np.uint8))
                outcomes.append("frame")
            except CameraIncomplete as exc:
                assert "camera cam0: frame" in str(exc)
                outcomes.append("incomplete")
        stats = cam.stats()
        # ~10 of a frame's ~195 packets are dropped: Debian's 0.8.26 fake camera does not answer resend
        # requests, so each buffer ends incomplete; the backend asked, counted and refused them
        assert stats["resend_requests"] > 0 and stats["missing_packets"] > 0
        assert stats["incomplete"] == outcomes.count("incomplete") > 0
    finally:
        cam.close()


def test_resend_off_asks_for_nothing(fake_tool):
    serial, _ = fake_tool("TOOL-NORESEND", lost_ratio=50)
    cam = tool_camera(serial, packet_resend=False)
    try:
        cam.arm()
        cam.software_trigger()
        with pytest.raises(CameraIncomplete):
            cam.grab(5.0)
        assert cam.stats()["resend_requests"] == 0
    finally:
        cam.close()


@pytest.mark.skipif(not os.environ.get("SCANHEAD_SLOW"), reason="12 s (Aravis releases a lost device by waiting out "
                    "its timeouts); test_sim_station covers the loss in the default run: set SCANHEAD_SLOW=1")
def test_camera_vanishing_is_camera_lost_not_a_missed_frame(fake_tool):
    serial, proc = fake_tool("TOOL-DIES")
    cam = tool_camera(serial)
    try:
        cam.arm()
        cam.software_trigger()
        cam.grab(5.0)
        proc.kill()
        proc.wait()
        with pytest.raises(CameraLost, match=r"camera cam0 \(127.0.0.1\) stopped answering"):
            cam.arm()
            cam.grab(0.5)
    finally:
        cam.close()


# -- frame/trigger matching, through the in-process fake camera -------------------------------------------
@pytest.fixture
def fed():
    fake = FakeGigECamera("SIM-MATCH", SIZE)
    cam = GenicamCamera("cam0", GenicamSettings(id="SIM-MATCH", address="127.0.0.1", trigger_source="Software"),
                        SIZE)
    yield fake, cam
    cam.close()
    fake.close()


def frame_of(step: int) -> np.ndarray:
    return np.full(SIZE[::-1], step, np.uint8)


def first_step(fake, cam) -> int:
    """Step 0 taken; returns the packets a frame takes."""
    cam.arm()
    fake.serve(frame_of(0))
    assert cam.grab(5.0)[0, 0] == 0
    return cam.stats()["received_packets"]


def test_each_trigger_gets_its_own_frame(fed):
    fake, cam = fed
    for step in range(4):
        cam.arm()
        fake.serve(frame_of(step))
        assert cam.grab(5.0)[0, 0] == step
    assert cam.stats()["frames"] == 4 and cam.stats()["lost_frame_ids"] == 0


def test_trigger_with_no_frame_times_out_and_the_next_step_is_not_shifted(fed):
    fake, cam = fed
    first_step(fake, cam)
    cam.arm()  # step 1: the camera never exposes
    with pytest.raises(CameraTimeout, match="camera cam0: no frame within 0.3 s"):
        cam.grab(0.3)
    cam.arm()
    fake.serve(frame_of(2))
    assert cam.grab(5.0)[0, 0] == 2
    assert cam.stats()["timeouts"] == 1


def test_frame_with_no_trigger_is_dropped_at_arm(fed):
    fake, cam = fed
    packets = first_step(fake, cam)
    fake.serve(frame_of(99))  # between two steps, no trigger: a glitch on the line
    deadline = time.monotonic() + 30
    while cam.stats()["received_packets"] < 2 * packets:  # all its packets are in: the buffer is complete
        assert time.monotonic() < deadline, "the extra frame never arrived"
        time.sleep(0.005)
    cam.arm()
    fake.serve(frame_of(1))
    assert cam.grab(5.0)[0, 0] == 1
    assert cam.stats()["extra_frames"] == 1


def test_late_frame_of_an_earlier_trigger_is_never_paired_with_this_step(fed):
    fake, cam = fed
    first_step(fake, cam)
    cam.arm()
    exposed_ns = time.time_ns()  # step 1's trigger: its frame is held back past the step's timeout
    with pytest.raises(CameraTimeout):
        cam.grab(0.3)
    cam.arm()
    fake.serve(frame_of(1), timestamp_ns=exposed_ns)  # arrives after step 2's trigger, first
    fake.serve(frame_of(2))
    assert cam.grab(5.0)[0, 0] == 2
    assert cam.stats()["late_frames"] == 1


def test_frame_ids_wrapping_past_65535_lose_no_frame(fed):
    # GVSP's 16-bit block id skips 0 when it wraps (65535 -> 1): counted as a lost frame before
    fake, cam = fed
    ids = []
    while len(ids) < 2 or ids[-1] > ids[-2]:
        assert len(ids) < 1000, "no wrap"
        cam.arm()
        fake.serve(frame_of(len(ids) % 256))
        assert cam.grab(5.0)[0, 0] == len(ids) % 256
        ids.append(cam.last_frame_id)
    assert ids[-2:] == [65535, 1] and cam.stats()["lost_frame_ids"] == 0
