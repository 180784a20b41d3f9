"""DFU 1.1 update against the head's simulated DFU interface (ctrl_transfer seam)."""
import errno

import pytest
import usb.core

from firmware_host.dfu import DfuDisconnected, DfuError, DfuRefused, DfuUpdater, SimDfuDevice, build_image
from firmware_host.dfu.protocol import Functional, Request, State
from firmware_host.flash import Kind
from firmware_host.head import HeadLink

HWID = "scanhead-r2"


@pytest.fixture
def image(test_key):
    def make(version=(2, 0, 0), size=9000, hwid=HWID, key=test_key):
        return build_image(bytes(i * 7 % 251 for i in range(size)), hwid, version, key)
    return make


def firmware_of(emu):
    with HeadLink(emu.start() if emu._master < 0 else _reopen(emu), heartbeat_period_s=0) as head:
        return head.identity.firmware_version


def _reopen(emu):
    emu.disconnect()
    return emu.start()


def test_update_detaches_downloads_manifests_and_boots_new_firmware(emu, trusted, image):
    with HeadLink(emu.start()) as head:
        assert head.identity.firmware_version == (1, 0, 0)
    up = DfuUpdater(emu.usb, trusted, HWID)
    installed = up.update(image((2, 3, 4)))
    assert installed.version == (2, 3, 4) and up.restarts == 0
    seq = [r for _, r, _ in emu.usb.requests]
    assert seq[:2] == [Request.GETSTATUS, Request.DETACH]
    dn = [r for r in seq if r is Request.DNLOAD]
    assert len(dn) == -(-len(image((2, 3, 4))) // 1024) + 1  # blocks + zero-length manifest request
    assert emu.usb.early_polls == 0  # every bwPollTimeout honoured
    assert emu.usb.state is State.APP_IDLE
    assert firmware_of(emu) == (2, 3, 4)


def test_poll_timeout_is_waited(emu, trusted, image):
    emu.usb.poll_ms = 15
    img = image(size=3000)
    DfuUpdater(emu.usb, trusted, HWID).update(img)
    reqs = emu.usb.requests
    busy_gaps = [reqs[i + 1][0] - reqs[i][0] for i in range(len(reqs) - 1)
                 if reqs[i][1] is Request.GETSTATUS and reqs[i + 1][2] is State.DFU_DNBUSY]
    assert len(busy_gaps) == -(-len(img) // 1024) and min(busy_gaps) >= 0.015


def test_host_ignoring_poll_timeout_is_caught_by_the_sim(emu, trusted, image):
    emu.usb.poll_ms = 50
    up = DfuUpdater(emu.usb, trusted, HWID, sleep=lambda s: None, attempts=2)
    with pytest.raises(DfuError):
        up.update(image(size=3000))
    assert emu.usb.early_polls > 0
    assert firmware_of(emu) == (1, 0, 0)


@pytest.mark.parametrize("request_, fault", [(Request.DNLOAD, "stall"), (Request.GETSTATUS, "stall"),
                                             (Request.GETSTATUS, "error")])
def test_stall_or_write_error_is_cleared_and_download_restarted(emu, trusted, image, request_, fault):
    emu.usb.inject(request_, fault, block=4)
    up = DfuUpdater(emu.usb, trusted, HWID)
    assert up.update(image((3, 0, 0))).version == (3, 0, 0)
    assert up.restarts == 1
    assert Request.CLRSTATUS in [r for _, r, _ in emu.usb.requests]
    assert firmware_of(emu) == (3, 0, 0)


def test_persistent_errors_give_up_and_keep_old_firmware(emu, trusted, image):
    emu.usb.error_rate = 1.0
    with pytest.raises(DfuError, match="failed 3 times"):
        DfuUpdater(emu.usb, trusted, HWID).update(image())
    assert emu.usb.state is State.APP_IDLE  # the updater reset it back to the application
    assert emu.store.active_slot(Kind.FIRMWARE) is None and firmware_of(emu) == (1, 0, 0)


def test_random_stalls(make_emulator, trusted, image):
    emu = make_emulator()
    emu.usb.stall_rate = 0.02
    DfuUpdater(emu.usb, trusted, HWID, attempts=20).update(image((4, 0, 0), size=20000))
    assert firmware_of(emu) == (4, 0, 0)


def test_host_refuses_bad_signature_and_wrong_hardware(emu, trusted, image):
    from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
    up = DfuUpdater(emu.usb, trusted, HWID)
    with pytest.raises(DfuRefused, match="unknown key"):
        up.update(image(key=Ed25519PrivateKey.generate()))
    with pytest.raises(DfuRefused, match="hardware"):
        up.update(image(hwid="scanhead-r1"))
    good = bytearray(image())
    good[100] ^= 1
    with pytest.raises(DfuRefused, match="CRC"):
        up.update(bytes(good))
    assert emu.usb.requests == []  # the device was never touched


def test_bootloader_refuses_wrong_hardware_itself(emu, trusted, image):
    # a host that believes the head is an r1 passes its own check; the bootloader does not
    up = DfuUpdater(emu.usb, trusted, "scanhead-r1")
    with pytest.raises(DfuRefused, match="bootloader refused the image: ERR_FILE"):
        up.update(image(hwid="scanhead-r1"))
    assert emu.usb.state is State.APP_IDLE
    assert emu.store.active_slot(Kind.FIRMWARE) is None


def test_manifestation_intolerant_device_is_reset(make_emulator, trusted, image):
    emu = make_emulator()
    emu.usb.functional = Functional(0x01 | 0x08, 500, 2048)  # will detach, not manifestation tolerant
    up = DfuUpdater(emu.usb, trusted, HWID)
    assert up.update(image((5, 1, 0))).version == (5, 1, 0)
    states = [s for _, _, s in emu.usb.requests]
    assert State.DFU_MANIFEST in states and Request.DETACH in [r for _, r, _ in emu.usb.requests]
    assert emu.usb.state is State.APP_IDLE and firmware_of(emu) == (5, 1, 0)


def test_laser_is_off_in_the_bootloader(emu, trusted, image):
    with HeadLink(emu.start(), heartbeat_period_s=0) as head:
        head.laser(True, max_on_s=5)
        emu.usb.ctrl_transfer(0x21, Request.DETACH, 1000, 0, b"")
        emu.usb.reset()
        assert emu.usb.state is State.DFU_IDLE and not emu.laser_on
        emu.usb.reset()  # back to the application
    assert not emu.laser_on


def test_power_cut_during_download_keeps_old_firmware(emu, trusted, image):
    DfuUpdater(emu.usb, trusted, HWID).update(image((2, 0, 0)))
    emu.cut_power_after(5000)
    with pytest.raises(DfuDisconnected):
        DfuUpdater(emu.usb, trusted, HWID).update(image((2, 1, 0)))
    with pytest.raises(usb.core.USBError) as err:
        emu.usb.ctrl_transfer(0xA1, Request.GETSTATUS, 0, 0, 6)
    assert err.value.errno == errno.ENODEV
    emu.power_on()
    assert firmware_of(emu) == (2, 0, 0)


def test_functional_descriptor_parsing():
    f = Functional(0x0D, 250, 2048)
    extra = bytes([5, 0x24, 0, 0, 0]) + f.to_bytes()  # another class descriptor first
    got = Functional.find(extra)
    assert got == f and got.will_detach and got.manifestation_tolerant and got.can_download
    with pytest.raises(ValueError):
        Functional.find(bytes([5, 0x24, 0, 0, 0]))
    with pytest.raises(ValueError, match="multiple of"):
        SimDfuDevice(None, transfer_size=1000)
