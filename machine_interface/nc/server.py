"""The NC link's Modbus server (TCP or RTU) on pymodbus' SimDevice datastore.

The server owns a register *image* (one word per address). Every request
passes through the device ``action``: reads copy the requested words from the
image into pymodbus' registers, writes are checked against the map and turn
into :class:`Command` objects for the controller. The controller's own updates
(``set_status``, ``publish_result``) change the image synchronously, between
two awaits, and the action copies without awaiting, so on the single asyncio
loop one request always answers from one consistent image. A result longer
than one request is protected by the handshake documented in docs/nc_link.md.
"""
from __future__ import annotations

import asyncio
import inspect
import ipaddress
import logging
from dataclasses import dataclass
from typing import Any, Awaitable, Callable, Mapping

from pymodbus.constants import ExcCodes
from pymodbus.framer import FramerType
from pymodbus.pdu import ExceptionResponse
from pymodbus.server import ModbusSerialServer, ModbusTcpServer
from pymodbus.server.requesthandler import ServerRequestHandler
from pymodbus.simulator import DataType, SimData, SimDevice
from pymodbus.transport import CommType

from .config import NcConfig
from .errors import CommandRefused, NcLinkError
from .image import RegisterImage
from .register_map import STRATEGIES, Register, RegisterMap

__all__ = ["Command", "NcServer"]

log = logging.getLogger(__name__)

_READ_FCS = (3, 4)
_WRITE_FCS = (6, 16)


@dataclass(frozen=True)
class Command:
    """One command the NC wrote.

    ``kind`` is "start", "abort", "reset", "ack" or "select_strategy";
    ``profile_number`` (start), ``strategy`` (select_strategy, a strategy name
    or None) and ``ack_seq`` (ack) are the parameter registers at that moment.
    """

    kind: str
    profile_number: int
    strategy: str | None
    ack_seq: int


class NcServer:
    """Modbus server the NC polls: commands in, status and results out.

    ``on_command(command)`` is called (and awaited if it returns an awaitable)
    before the NC's write is answered, so it must be short: queue the work,
    do not run it (past ``config.command_timeout_s`` it is cancelled and the
    NC told ``controller_failure``). It refuses a command by raising :class:`CommandRefused`.
    A command the map's state table does not allow in the current state is
    refused before ``on_command`` sees it. Call every method from the event
    loop the server runs on.
    """

    def __init__(self, config: NcConfig, register_map: RegisterMap,
                 on_command: Callable[[Command], Awaitable[None] | None]):
        self.config = config
        self.map = register_map
        self.image = RegisterImage(register_map)
        self._on_command = on_command
        self._writable = {r.address: r for r in register_map.writable()}
        self._server: _TcpServer | _SerialServer | None = None
        self._alive_task: asyncio.Task | None = None

    @property
    def result_seq(self) -> int:
        """Sequence number of the last published result (0 before the first)."""
        return self.image.result_seq

    # -------------------------------------------------------- lifecycle
    def _device(self) -> SimDevice:
        # One SimData per run of equal access; addresses the map leaves free
        # are reserved: readable (0), never writable.
        img = self.image
        access = ["r"] * len(img.words)
        for reg in self.map.writable():
            access[reg.address - img.lo] = "rw"
        runs: list[SimData] = []
        start = 0
        for i in range(1, len(access) + 1):
            if i == len(access) or access[i] != access[start]:
                runs.append(SimData(address=img.lo + start, values=img.words[start:i],
                                    datatype=DataType.REGISTERS, readonly=access[start] == "r"))
                start = i
        return SimDevice(id=self.config.unit_id, simdata=runs, action=self._action)

    async def start(self) -> None:
        """Listen (TCP) or open the serial port (RTU); raises NcLinkError when that fails."""
        cfg = self.config
        if cfg.transport == "tcp":
            allow = frozenset(ipaddress.ip_address(a) for a in cfg.allow)
            self._server = _TcpServer(self._device(), allow=allow, address=(cfg.host, cfg.port))
            where = f"{cfg.host}:{cfg.port}"
        else:
            self._server = _SerialServer(self._device(), framer=FramerType.RTU, port=cfg.serial_port,
                                              baudrate=cfg.baudrate, parity=cfg.parity, stopbits=cfg.stopbits,
                                              bytesize=cfg.bytesize)
            where = cfg.serial_port
        try:
            await self._server.serve_forever(background=True)
        except RuntimeError as exc:
            self._server = None
            raise NcLinkError(f"NC link cannot open {cfg.transport} {where}: {exc}") from None
        self._alive_task = asyncio.create_task(self._alive(), name="nc-alive")

    async def stop(self) -> None:
        if self._alive_task:
            self._alive_task.cancel()
            await asyncio.gather(self._alive_task, return_exceptions=True)
            self._alive_task = None
        if self._server:
            await self._server.shutdown()
            self._server = None

    async def __aenter__(self) -> NcServer:
        await self.start()
        return self

    async def __aexit__(self, *exc) -> None:
        await self.stop()

    async def _alive(self) -> None:
        while True:
            await asyncio.sleep(self.config.alive_period_s)
            self.image.put("status.alive", (self.image.get("status.alive") + 1) & 0xFFFF)

    # ------------------------------------------------- controller side
    async def set_status(self, state: str, error_code: int = 0, progress_pct: float = 0.0,
                         scan_seq: int | None = None) -> None:
        """Report the controller's state (a name of the map's state enum); ValueError if out of range."""
        self.image.set_status(state, error_code, progress_pct, scan_seq)

    async def publish_result(self, result: Mapping[str, Any]) -> int:
        """Publish a ``regrind-result/1`` document; returns its result sequence number.

        The handshake steps run without an await between them, so no request
        sees a partial block; a result that does not fit raises
        ResultDoesNotFit and leaves the published one.
        """
        return self.image.publish(result)

    async def invalidate_result(self) -> None:
        """Withdraw the published result: valid 0 and every value null (seq kept)."""
        self.image.invalidate()

    # ------------------------------------------------------ NC requests
    async def _action(self, function_code: int, start_address: int, address: int, count: int,
                      registers: list[int], set_values: list[int] | list[bool] | None) -> ExcCodes | None:
        if function_code not in _READ_FCS + _WRITE_FCS:
            return ExcCodes.ILLEGAL_FUNCTION
        if set_values is None:
            if function_code in _WRITE_FCS:
                return None  # pymodbus reading back what was just written, for the echo
            # no await before pymodbus reads `registers`: the answer is one image
            registers[address - start_address:address - start_address + count] = self.image.read(address, count)
            return None
        # pymodbus has refused writes to read-only addresses (illegal address) already
        new = {}
        for i, value in enumerate(set_values):
            reg = self._writable[address + i]
            if not self._legal(reg, int(value)):
                return ExcCodes.ILLEGAL_VALUE
            new[reg.name] = int(value)
        for name, value in new.items():
            self.image.put(name, value)
        code = new.get("cmd.command", 0)
        if code:
            self.image.put("cmd.command", 0)
            # pymodbus stores the written words after we return; reads come from the image
            return await self._take(code)
        return None

    def _legal(self, reg: Register, value: int) -> bool:
        if reg.enum:
            return value in self.map.enums[reg.enum].values()
        return reg.min <= value <= reg.max

    def _precheck(self, cmd: Command) -> str | None:
        if self.image.state not in self.map.allowed_in[cmd.kind]:
            return "not_allowed_in_state"
        if cmd.kind == "start" and cmd.profile_number == 0:
            return "missing_parameter"
        if cmd.kind == "select_strategy":
            if cmd.strategy is None:
                return "missing_parameter"
            if self.image.get("result.valid") and not self.image.get("result.strategy_mask") & (
                    1 << STRATEGIES.index(cmd.strategy)):
                return "strategy_not_available"
        if cmd.kind == "ack":
            if not self.image.get("result.valid"):
                return "no_result"
            if cmd.ack_seq != self.image.result_seq:
                return "stale_ack"
        return None

    async def _take(self, code: int) -> ExcCodes | None:
        strategy = self.image.get("cmd.strategy")
        cmd = Command(kind=self.map.name_of("command", code), profile_number=self.image.get("cmd.profile_number"),
                      strategy=self.map.name_of("strategy", strategy) if strategy else None,
                      ack_seq=self.image.get("cmd.ack_seq"))
        failed = False
        error = self._precheck(cmd)
        if error is None:
            try:
                outcome = self._on_command(cmd)
                if inspect.isawaitable(outcome):
                    await asyncio.wait_for(outcome, self.config.command_timeout_s)
                error = "ok"
            except CommandRefused as exc:
                error = exc.error if exc.error in self.map.enums["command_error"] else "controller_failure"
                log.info("NC command %s refused: %s", cmd.kind, exc)
            except Exception:  # a hung or broken controller: the NC still gets an answer, the log the traceback
                log.exception("controller failed on NC command %s", cmd)
                error, failed = "controller_failure", True
        if error == "ok" and cmd.kind == "select_strategy":
            self.image.put("status.strategy", strategy)
        self.image.put("status.command_echo", code)
        self.image.put("status.command_error", self.map.code("command_error", error))
        self.image.put("status.command_count", (self.image.get("status.command_count") + 1) & 0xFFFF)
        return ExcCodes.DEVICE_FAILURE if failed else None


class _Handler(ServerRequestHandler):
    """pymodbus' connection handler plus two things it has no hook for.

    Peers outside the allowlist are dropped on connect. Requests for another
    unit id are not handed to the SimDevice store (which would answer
    *device failure* for them): on a serial line they get no answer at all,
    as another slave on the RS-485 bus must answer them; over TCP they get
    *gateway target failed to respond*.
    """

    def connection_made(self, transport) -> None:
        super().connection_made(transport)
        allow = self.server.allow
        peer = transport.get_extra_info("peername")
        if allow and (not peer or ipaddress.ip_address(peer[0]) not in allow):
            log.warning("NC link: refused connection from %s (not in allow list)", peer and peer[0])
            self.close()

    async def handle_request(self) -> None:
        pdu = self.last_pdu
        if pdu and pdu.dev_id != self.server.unit_id:
            if self.server.comm_params.comm_type != CommType.SERIAL:
                self.server_send(ExceptionResponse(pdu.function_code, ExcCodes.GATEWAY_NO_RESPONSE,
                                                   device_id=pdu.dev_id, transaction=pdu.transaction_id),
                                 self.last_addr)
            return
        await super().handle_request()


class _Filtered:
    def __init__(self, device: SimDevice, *, allow: frozenset = frozenset(), **kwargs):
        super().__init__(device, **kwargs)
        self.allow, self.unit_id = allow, device.id

    def callback_new_connection(self):
        return _Handler(self, self.trace_packet, self.trace_pdu, self.trace_connect)


class _TcpServer(_Filtered, ModbusTcpServer):
    pass


class _SerialServer(_Filtered, ModbusSerialServer):
    pass
