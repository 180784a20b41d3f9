"""Fault campaigns over the emulated head: line corruption and power cuts.

Shared by ``bench/bench_head.py`` (full campaigns, printed counts) and the
tests (small versions). Everything runs through the real stack: HeadLink on a
pty served by :class:`~firmware_host.head.HeadEmulator`, DFU through the
``ctrl_transfer`` seam of its USB interface; after every cut a *fresh*
emulator boots from the flash file, as a head would after the supply returns.
"""
from __future__ import annotations

import os
import random
import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

from .dfu import DfuError, DfuUpdater, build_image
from .head import HeadEmulator, HeadError, HeadLink
from .head.protocol import MAX_PAYLOAD, PROTOCOL_VERSIONS, Cmd, Frame, FrameType, encode_frame
from .flash import PAGE_SIZE, Kind
from .profiles.flashing import FlashError, flash_profile, pull_profile
from .profiles.signing import TrustedKeys, sign_profile

__all__ = ["CorruptionCounts", "PowerCutCounts", "corruption_campaign", "power_cut_campaign"]


@dataclass
class CorruptionCounts:
    trials: int = 0           # frames with one byte flipped
    recovered: int = 0        # the call returned the right result
    failed: int = 0           # the call raised
    wrong_executed: int = 0   # commands the firmware executed that the host did not send
    missing: int = 0          # commands the host sent that did not execute
    duplicated: int = 0       # commands executed more than once
    by_direction: Counter = field(default_factory=Counter)


def corruption_campaign(flash_path: str | os.PathLike, repeats: int = 1) -> CorruptionCounts:
    """Flip every byte (delimiter included) of a set of request frames on their
    way to the head, and of their answers on the way back, once each."""
    emu = HeadEmulator(flash_path)
    counts = CorruptionCounts()
    commands = [  # (name, call that returns False on a wrong answer, what the head must execute once)
        ("laser", lambda h: h.laser(False, 37.5), (Cmd.LASER, struct.pack("<BHI", 0, 3750, 2000))),
        ("fire", lambda h: h.fire(0b10, 1234, strobe=False), (Cmd.FIRE, struct.pack("<BIBH", 2, 1234, 0, 10000))),
        ("status", lambda h: h.status().temperature_c == 35.0, (Cmd.STATUS, b"")),
        ("identify", lambda h: h.identify().serial == emu.serial, (Cmd.IDENTIFY, b"")),
        ("read", lambda h: h.request(Cmd.PROFILE_READ, _READ) == b"\xff" * 200, (Cmd.PROFILE_READ, _READ)),
        ("write", lambda h: h.request(Cmd.PROFILE_WRITE, _WRITE) == b"", (Cmd.PROFILE_WRITE, _WRITE)),
    ]
    try:
        with HeadLink(emu.start(), timeout_s=0.1, retries=4, heartbeat_period_s=0) as head:
            head.request(Cmd.PROFILE_BEGIN, struct.pack("<BII", Kind.FAMILY, 256, 0))  # opens slot A for _WRITE
            for _ in range(repeats):
                for direction in ("rx", "tx"):
                    for _name, call, expected in commands:
                        for i in range(_max_frame_len(expected[1])):
                            flips = emu.line_faults["flip"]
                            emu.inject(direction, flip_byte=i)
                            start = len(emu.executed)
                            try:
                                ok = call(head) is not False
                            except HeadError:
                                ok = False
                            if emu.line_faults["flip"] == flips:
                                emu.cancel_injections()  # frame shorter than i: no trial
                                continue
                            counts.trials += 1
                            counts.by_direction[direction] += 1
                            counts.recovered += ok
                            counts.failed += not ok
                            done = [(Cmd(c), p) for c, p in emu.executed[start:]]
                            hits = done.count(expected)
                            counts.wrong_executed += len(done) - hits
                            counts.missing += hits == 0
                            counts.duplicated += max(0, hits - 1)
    finally:
        emu.close()
    return counts


_READ = struct.pack("<BBIH", Kind.FAMILY, 1, 0, 200)  # 200 bytes of an erased slot
_WRITE = struct.pack("<BBI", Kind.FAMILY, 0, 0) + bytes(range(256))[::-1]  # a full chunk, zero byte included


def _max_frame_len(payload: bytes) -> int:
    # answers may be longer than requests; flips beyond a frame's end are not counted
    return len(encode_frame(Frame(PROTOCOL_VERSIONS[1], FrameType.ACK, 0, Cmd.STATUS,
                                  bytes(min(len(payload) + 220, MAX_PAYLOAD)), 0xFFFFFFFF)))


@dataclass
class PowerCutCounts:
    cuts: int = 0
    kept_previous: int = 0           # the head boots with what was active before
    took_new: int = 0                # the cut came after the activation completed
    no_valid_profile: int = 0        # a head that boots without a valid active profile
    no_valid_firmware: int = 0
    unexpected: int = 0              # valid, but neither the previous nor the new content
    laser_left_on: int = 0           # after a failed write (the laser is on when it starts)
    by_phase: Counter = field(default_factory=Counter)


def power_cut_campaign(workdir: str | os.PathLike, cuts: int, key: Ed25519PrivateKey, trusted: TrustedKeys,
                       profiles: tuple[bytes, bytes], seed: int = 1, what: tuple[str, ...] = ("profile", "firmware"),
                       activation_share: float = 0.25) -> PowerCutCounts:
    """Cut the supply at random byte offsets of profile flashes and firmware
    updates; boot a fresh head from the flash each time and check it.

    ``profiles`` are two different family profiles (signed here); a share of
    the cuts lands in the last bytes (slot header and boot record), where a
    uniform draw over a large write would rarely go.
    """
    rng = random.Random(seed)
    work = Path(workdir)
    flash_file = work / "campaign-flash.bin"
    signed = [sign_profile(p, key) for p in profiles]
    images = [build_image(rng.randbytes(20_000 + 1000 * i), "scanhead-r2", (2, i, 0), key) for i in range(2)]
    ops: dict[str, tuple[Callable, list[bytes]]] = {
        "profile": (lambda emu, head, data: flash_profile(head, "family", data, trusted), signed),
        "firmware": (lambda emu, head, data: DfuUpdater(emu.usb, trusted, emu.hardware_id).update(data), images),
    }
    # install generation 0 of everything, and learn how many flash bytes each operation writes
    sizes: dict[str, int] = {}
    with _Head(flash_file, trusted) as (emu, head):
        for name, (run, payloads) in ops.items():
            run(emu, head, payloads[0])
            before = emu.flash.bytes_written
            run(emu, head, payloads[1])
            sizes[name] = emu.flash.bytes_written - before
            run(emu, head, payloads[0])
    record = PAGE_SIZE + 20          # boot-record page erase + record
    tail = 20 + record               # slot header + record
    counts = PowerCutCounts()
    generation = {name: 0 for name in ops}
    for n in range(cuts):
        name = what[n % len(what)]
        run, payloads = ops[name]
        old, new = generation[name], 1 - generation[name]
        total = sizes[name]
        # a few tail draws fall just after the end: the cut comes when all is written
        at = rng.randrange(total - tail, total + 5) if rng.random() < activation_share else rng.randrange(total)
        phase = ("data" if at < total - tail else "commit" if at < total - record
                 else "activate" if at < total else "after")
        counts.by_phase[f"{name}:{phase}"] += 1
        with _Head(flash_file, trusted) as (emu, head):
            head.laser(True, 5.0, max_on_s=5)  # alignment laser on while flashing: the cut must darken it
            emu.cut_power_after(at)
            try:
                run(emu, head, payloads[new])
            except (HeadError, DfuError, FlashError):
                counts.laser_left_on += emu.laser_on
        counts.cuts += 1
        with _Head(flash_file, trusted) as (emu, head):  # supply back: a fresh boot from flash
            profile = _active(head, emu, "profile")
            firmware = _active(head, emu, "firmware")
        counts.no_valid_profile += profile is None
        counts.no_valid_firmware += firmware is None
        data = profile if name == "profile" else firmware
        if data in payloads:
            state = payloads.index(data)
            counts.kept_previous += state == old
            counts.took_new += state == new
            generation[name] = state
        elif data is not None:
            counts.unexpected += 1
    return counts


def _active(head: HeadLink, emu: HeadEmulator, what: str) -> bytes | None:
    """The active, valid profile (family) or firmware image of a freshly booted head."""
    if what == "firmware":
        return emu.store.active_data(Kind.FIRMWARE)
    try:
        return pull_profile(head, "family")
    except FlashError:
        return None


class _Head:
    """A head booted from ``flash_file`` with a link on it (no heartbeat)."""

    def __init__(self, flash_file: Path, trusted: TrustedKeys):
        self.emu = HeadEmulator(flash_file, trusted_keys=trusted)
        self.head: HeadLink | None = None

    def __enter__(self):
        self.head = HeadLink(self.emu.start(), timeout_s=0.1, retries=2, heartbeat_period_s=0)
        return self.emu, self.head

    def __exit__(self, *exc):
        self.head.close()
        self.emu.close()
