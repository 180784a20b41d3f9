"""NcServer's Modbus RTU against the specification, by a raw serial client (pyserial on a pty, CRC by hand).

The same rules as test_modbus_conformance.py checks over TCP (exception function
code, only FC 3/4/6/16, listen-only refused), plus what the serial line adds
(Modbus over Serial Line v1.02, 2.1 and 2.4): a frame with a CRC error or for
another unit id gets no answer, a broadcast (unit 0) gets none either but its
write is carried out.
"""
from __future__ import annotations

import dataclasses
import struct

import pytest
import serial

from tests.nc.serving import serve_in_thread

UNIT = 3


def crc16(data: bytes) -> bytes:
    """Modbus CRC-16 (polynomial 0xA001 reflected, initial 0xFFFF), low byte first on the line."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
    return struct.pack("<H", crc)


def adu(pdu: bytes, unit: int = UNIT) -> bytes:
    head = bytes((unit,)) + pdu
    return head + crc16(head)


def read_pdu(fc: int, address: int, count: int) -> bytes:
    return struct.pack(">BHH", fc, address, count)


class RawMaster:
    """One request, then the answer frame the device sends (or nothing), and anything trailing it."""

    def __init__(self, port: str, baudrate: int):
        self.line = serial.Serial(port, baudrate=baudrate, parity="N", timeout=1.0)

    def _read(self, n: int, timeout_s: float) -> bytes:
        self.line.timeout = timeout_s
        return self.line.read(n)

    def send(self, raw: bytes, quiet_s: float = 5.0) -> bytes:
        """The answer, read as long as its own header says it is (a master knows the frame's end from
        the function code: waiting for silence after every answer cost 5 s a request on a pty), then
        whatever follows within 0.1 s, which a conforming device never sends."""
        self.line.reset_input_buffer()
        self.line.write(raw)
        got = self._read(2, quiet_s)                      # unit id, function code
        if len(got) == 2:
            fc = got[1]
            if fc & 0x80:
                got += self._read(3, quiet_s)             # exception code, CRC
            elif fc in (3, 4):
                got += self._read(1, quiet_s)             # byte count
                got += self._read(got[2] + 2, quiet_s) if len(got) == 3 else b""
            elif fc in (6, 16):
                got += self._read(6, quiet_s)             # address, value or quantity, CRC
        return got + self._read(512, 0.1)

    def request(self, pdu: bytes, unit: int = UNIT) -> bytes:
        """The answer's PDU, its unit id and CRC checked."""
        got = self.send(adu(pdu, unit))
        assert got, f"no answer to {pdu.hex()}"
        assert got[0] == unit and crc16(got[:-2]) == got[-2:], got.hex()
        return got[1:-2]

    def silent(self, raw: bytes) -> bool:
        return self.send(raw, quiet_s=0.3) == b""


@pytest.fixture
def rtu_device(nc_config, register_map, pty_pair):
    """A running NcServer on one end of the pty pair (unit 3), a RawMaster on the other; commands seen."""
    server_end, client_end = pty_pair
    cfg = dataclasses.replace(nc_config, transport="rtu", serial_port=server_end, parity="N", unit_id=UNIT)
    seen = []
    with serve_in_thread(cfg, register_map, seen.append):
        master = RawMaster(client_end, cfg.baudrate)
        try:
            yield master, seen
        finally:
            master.line.close()


def test_rtu_exception_function_code_is_the_request_plus_0x80(rtu_device, register_map):
    master, _ = rtu_device
    cases = [
        (read_pdu(3, 10, 0), b"\x83\x03"), (read_pdu(3, 10, 126), b"\x83\x03"),
        (read_pdu(4, 10, 0), b"\x84\x03"), (read_pdu(4, 10, 126), b"\x84\x03"),
        (read_pdu(3, register_map.end - 1, 2), b"\x83\x02"), (read_pdu(4, 65535, 1), b"\x84\x02"),
        (struct.pack(">BHHB", 16, 0, 124, 0), b"\x90\x03"),                # quantity over 123
        (struct.pack(">BHHB", 16, 0, 2, 2) + bytes(2), b"\x90\x03"),         # byte count != 2 x quantity
        (struct.pack(">BHH", 6, 10, 1), b"\x86\x02"),                        # a status register
        (struct.pack(">BHH", 6, 0, 999), b"\x86\x03"),                       # no such command
    ]
    for request, expected in cases:
        assert master.request(request) == expected, request.hex()


def test_rtu_only_3_4_6_16_are_answered(rtu_device, register_map):
    master, seen = rtu_device
    requests = [
        read_pdu(1, 0, 1), read_pdu(2, 0, 1), struct.pack(">BHH", 5, 0, 0xFF00),
        b"\x07", b"\x08\x00\x04\x00\x00",     # FC 8 sub-function 4: force listen-only mode
        b"\x08\x00\x00\x12\x34", b"\x0b", b"\x0c", b"\x11", b"\x14\x07\x06\x00\x01\x00\x00\x00\x01",
        b"\x2b\x0e\x01\x00", b"\x41", b"\x7f",
    ]
    for request in requests:
        assert master.request(request) == bytes(((request[0] | 0x80) & 0xFF, 1)), request.hex()
    # listen-only was refused, not entered: the device still answers
    assert master.request(read_pdu(3, 19, 1)) == struct.pack(">BBH", 3, 2, register_map.version)
    assert seen == []


def test_rtu_crc_errors_and_other_units_get_no_answer(rtu_device, register_map):
    master, seen = rtu_device
    good = adu(read_pdu(3, 19, 1))
    start = adu(struct.pack(">BHH", 6, 0, register_map.code("command", "start")), unit=4)
    for raw in (good[:-1] + bytes((good[-1] ^ 1,)),          # CRC error
                good[:-2],                                    # no CRC at all: a cut frame
                adu(read_pdu(3, 19, 1), unit=4), adu(read_pdu(3, 19, 1), unit=247),
                adu(b"\x08\x00\x04\x00\x00", unit=4),        # another slave's diagnostics
                start,                                        # a write to another slave: not ours
                adu(read_pdu(3, 19, 1), unit=0)):             # a broadcast read: not a thing
        assert master.silent(raw), raw.hex()
    assert master.request(read_pdu(3, 19, 1)) == struct.pack(">BBH", 3, 2, register_map.version)
    assert seen == []


def test_rtu_broadcast_write_is_carried_out_unanswered(rtu_device, register_map):
    master, seen = rtu_device
    m = register_map
    assert master.silent(adu(struct.pack(">BHHB", 16, 0, 2, 4) + struct.pack(">HH", m.code("command", "start"), 7),
                             unit=0))
    assert [(c.kind, c.profile_number) for c in seen] == [("start", 7)]
    # its outcome is where every command's is
    echo = master.request(read_pdu(3, m.by_name["status.command_count"].address, 3))
    assert echo == struct.pack(">BBHHH", 3, 6, 1, m.code("command", "start"), 0)
    assert master.silent(adu(struct.pack(">BHH", 6, 10, 1), unit=0))        # refused (status register): silent too
    assert master.request(read_pdu(3, m.by_name["status.command_count"].address, 1)) == b"\x03\x02\x00\x01"


def test_rtu_garbage_before_a_request_then_silence(rtu_device, register_map):
    master, _ = rtu_device
    # line noise ending in silence is one bad frame, dropped; the next request is answered
    assert master.silent(b"\x00\xff\x13\x37\x03")
    assert master.request(read_pdu(3, 19, 1)) == struct.pack(">BBH", 3, 2, register_map.version)
