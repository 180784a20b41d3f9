"""Profile flashing through the real pty: A/B slots, signatures, resets, power cuts."""
import struct
import zlib
from pathlib import Path

import pytest

from firmware_host.flash import Kind, SlotState
from firmware_host.head import ErrorCode, HeadDisconnected, HeadLink, HeadRefused, HeadReset
from firmware_host.head.protocol import Cmd
from firmware_host.profiles.flashing import FlashError, activate_slot, flash_profile, list_slots, pull_profile
from firmware_host.profiles.signing import SignatureError, sign_profile, split_signed
from scanner.paths import profiles_dir
from scanner.toml_schema import SchemaError

FAMILIES = profiles_dir() / "families"
D20 = (FAMILIES / "endmill-2f-d20.toml").read_bytes()
D12 = (FAMILIES / "endmill-4f-d12.toml").read_bytes()
HEAD = (profiles_dir() / "heads" / "EMU-0001.toml").read_bytes()


def slots(head, kind="family"):
    return {e.slot: e for e in list_slots(head) if e.kind == kind}


def test_flash_alternates_slots_and_pull_returns_the_bytes(link, trusted):
    a = flash_profile(link, "family", D20, trusted)
    assert (a.slot, a.active, a.state, a.crc32) == ("A", True, SlotState.VALID, zlib.crc32(D20))
    b = flash_profile(link, "family", D12, trusted)
    assert b.slot == "B" and b.active
    s = slots(link)
    assert s["A"].state is SlotState.VALID and not s["A"].active
    assert pull_profile(link, "family") == D12
    assert pull_profile(link, "family", "A") == D20
    activate_slot(link, "family", "A")  # roll back
    assert pull_profile(link, "family") == D20
    head = flash_profile(link, "head", HEAD, trusted)
    assert head.slot == "A" and pull_profile(link, "head") == HEAD
    assert pull_profile(link, "family") == D20  # kinds are independent


def test_active_profile_survives_reboot(make_emulator, trusted):
    emu = make_emulator()
    with HeadLink(emu.start()) as head:
        flash_profile(head, "family", D12, trusted)
    emu.close()
    again = make_emulator()  # same flash file, fresh firmware
    with HeadLink(again.start()) as head:
        assert pull_profile(head, "family") == D12


def test_no_activate_keeps_previous(link, trusted):
    flash_profile(link, "family", D20, trusted)
    e = flash_profile(link, "family", D12, trusted, activate=False)
    assert e.slot == "B" and not e.active
    assert pull_profile(link, "family") == D20


def test_host_refuses_unsigned_tampered_and_invalid(link, trusted, test_key):
    body = split_signed(D20)[0]
    with pytest.raises(SignatureError, match="not signed"):
        flash_profile(link, "family", body, trusted)
    tampered = D20.replace(b"diameter_mm = 19.29", b"diameter_mm = 19.92")
    with pytest.raises(SignatureError, match="does not match"):
        flash_profile(link, "family", tampered, trusted)
    broken = sign_profile(body.replace(b"flutes = 2", b"flutes = 0"), test_key)
    with pytest.raises(SchemaError, match="nominal.flutes: must be >= 1"):
        flash_profile(link, "family", broken, trusted)
    assert all(e.state is SlotState.EMPTY for e in list_slots(link))


def raw_transfer(head, data, crc=None):
    """Drive the firmware directly, as a host without our checks would."""
    slot, _ = struct.unpack("<BH", head.request(Cmd.PROFILE_BEGIN, struct.pack(
        "<BII", Kind.FAMILY, len(data), zlib.crc32(data) if crc is None else crc)))
    for off in range(0, len(data), 256):
        head.request(Cmd.PROFILE_WRITE, struct.pack("<BBI", Kind.FAMILY, slot, off) + data[off:off + 256])
    return slot


@pytest.mark.parametrize("data, code", [
    (split_signed(D20)[0], ErrorCode.SIGNATURE),                                    # unsigned
    (D20.replace(b"flutes = 2", b"flutes = 3"), ErrorCode.SIGNATURE),               # tampered
])
def test_firmware_never_activates_unsigned_or_tampered(link, trusted, data, code):
    flash_profile(link, "family", D12, trusted)
    slot = raw_transfer(link, data)
    with pytest.raises(HeadRefused) as err:
        link.request(Cmd.PROFILE_COMMIT, struct.pack("<BB", Kind.FAMILY, slot))
    assert err.value.code is code
    with pytest.raises(HeadRefused) as err:
        link.request(Cmd.PROFILE_ACTIVATE, struct.pack("<BB", Kind.FAMILY, slot))
    assert err.value.code is ErrorCode.SLOT
    assert pull_profile(link, "family") == D12


def test_firmware_checks_the_announced_crc(link):
    slot = raw_transfer(link, D20, crc=zlib.crc32(D20) ^ 1)
    with pytest.raises(HeadRefused) as err:
        link.request(Cmd.PROFILE_COMMIT, struct.pack("<BB", Kind.FAMILY, slot))
    assert err.value.code is ErrorCode.VERIFY


def test_active_slot_is_never_written(link, trusted):
    flash_profile(link, "family", D20, trusted)
    link.request(Cmd.PROFILE_BEGIN, struct.pack("<BII", Kind.FAMILY, len(D12), zlib.crc32(D12)))
    with pytest.raises(HeadRefused) as err:  # slot A is active, the session is for B
        link.request(Cmd.PROFILE_WRITE, struct.pack("<BBI", Kind.FAMILY, 0, 0) + b"x")
    assert err.value.code is ErrorCode.NO_SESSION


def test_reset_mid_transfer_restarts_and_completes(link, emu, trusted):
    flash_profile(link, "family", D20, trusted)
    emu.schedule_reset(after_requests=3)  # BEGIN, WRITE, then the reset
    e = flash_profile(link, "family", D12, trusted)
    assert e.active and pull_profile(link, "family") == D12


def test_reset_without_retry_gives_up_with_previous_active(emu, trusted):
    with HeadLink(emu.start(), heartbeat_period_s=0) as head:  # no heartbeat: request count is exact
        flash_profile(head, "family", D20, trusted)
        emu.schedule_reset(after_requests=2)  # BEGIN passes, the first WRITE is lost in the reset
        with pytest.raises(HeadReset):
            flash_profile(head, "family", D12, trusted, attempts=1)
        assert pull_profile(head, "family") == D20


def test_power_cut_mid_transfer_keeps_previous(make_emulator, trusted):
    emu = make_emulator()
    with HeadLink(emu.start()) as head:
        flash_profile(head, "family", D20, trusted)
        emu.cut_power_after(700)
        with pytest.raises(HeadDisconnected):
            flash_profile(head, "family", D12, trusted)
        assert not emu.laser_on
    emu.close()
    with HeadLink(make_emulator().start()) as head:
        assert pull_profile(head, "family") == D20
        assert slots(head)["B"].state is not SlotState.VALID


def test_pull_without_profile_is_a_clear_error(link):
    with pytest.raises(FlashError, match="no valid family profile active"):
        pull_profile(link, "family")
