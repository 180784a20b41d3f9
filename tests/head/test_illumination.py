"""Protocol 3: FIRE flag bit 1 lights the head's illumination for the exposure (docs/head_protocol.md)."""
import struct

import pytest

from firmware_host.head import HeadLink, HeadProtocolError
from firmware_host.head.protocol import Cmd


def _events(emu):
    seen = []
    emu.add_trigger_listener(seen.append)
    return seen


def test_a_version_3_head_lights_its_illumination_for_the_exposure(make_emulator):
    emu = make_emulator(protocol_versions=(2, 3))
    seen = _events(emu)
    with HeadLink(emu.start()) as head:
        assert head.identity.protocol_version == 3
        head.fire(0b11, 1000, strobe=False, illuminate=True)
        head.expose(0b11, 1000, power_pct=50.0)
    assert [(e.illuminated, e.laser_on) for e in seen] == [(True, False), (False, True)]
    assert not emu.laser_on


def test_a_version_2_head_has_no_illumination_and_the_host_does_not_ask(make_emulator):
    emu = make_emulator()  # protocol 2 only
    seen = _events(emu)
    with HeadLink(emu.start()) as head:
        with pytest.raises(HeadProtocolError, match="protocol 2, which has no illumination"):
            head.fire(0b01, 1000, strobe=False, illuminate=True)
        assert not any(cmd == Cmd.FIRE for cmd, _ in emu.executed)  # nothing was sent
        # a host that sets the reserved bit anyway: a version-2 firmware ignores it
        head.request(Cmd.FIRE, struct.pack("<BIBH", 0b01, 1000, 0b10, 0), extra_wait_s=0.001)
    assert [e.illuminated for e in seen] == [False]
