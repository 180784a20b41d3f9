"""The NC link's Modbus server: TCP (modbus_tcp.py) or RTU (modbus_rtu.py).

The server owns a register *image* (one word per address). Every request, on
either transport, passes through :meth:`NcServer.execute`: reads copy the
requested words from the image, writes are checked against the map and turn
into :class:`Command` objects for the controller. The controller's own updates
(``set_status``, ``publish_result``) change the image synchronously, between
two awaits, and ``execute`` reads it without awaiting, so on the single asyncio
loop one request always answers from one consistent image. A result longer
than one request is protected by the handshake documented in docs/nc_link.md.
"""
from __future__ import annotations

import asyncio
import inspect
import logging
from dataclasses import dataclass
from typing import Any, Awaitable, Callable, Mapping

from .config import NcConfig
from .errors import CommandRefused, NcLinkError
from .image import RegisterImage
from .modbus_pdu import READ_FCS, WRITE_FCS, ExceptionCode
from .modbus_rtu import ModbusRtuLine
from .modbus_tcp import ModbusTcpListener
from .register_map import STRATEGIES, Register, RegisterMap

__all__ = ["Command", "NcServer"]

log = logging.getLogger(__name__)

# Over TCP the unit identifier is not significant for a device addressed by its IP address: the
# Messaging Implementation Guide v1.0b (4.4.2) has such a device take 0xFF, and 0 too, beside its own.
_TCP_DIRECT_UNITS = frozenset({0, 0xFF})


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
        self._server: ModbusTcpListener | ModbusRtuLine | None = None
        self._alive_task: asyncio.Task | None = None

    @property
    def result_seq(self) -> int:
        """Sequence number of the last published result (0 before the first)."""
        return self.image.result_seq

    @property
    def connections(self) -> int:
        """NC connections open now (TCP; 0 on RTU)."""
        return self._server.connections if isinstance(self._server, ModbusTcpListener) else 0

    # -------------------------------------------------------- lifecycle
    async def start(self) -> None:
        """Listen (TCP) or open the serial port (RTU); raises NcLinkError when that fails."""
        cfg = self.config
        if cfg.transport == "tcp":
            self._server = ModbusTcpListener(self.execute, host=cfg.host, port=cfg.port, allow=frozenset(cfg.allow),
                                             units=_TCP_DIRECT_UNITS | {cfg.unit_id},
                                             max_connections=cfg.max_connections)
            try:
                await self._server.start()
            except OSError as exc:
                self._server = None
                raise NcLinkError(f"NC link cannot open tcp {cfg.host}:{cfg.port}: {exc.strerror or exc}") from None
            # A link that accepts connections but cannot answer (as a library release once made it) must
            # fail the service at start, where a supervisor sees it, not sit there looking healthy.
            version = self.map.by_name["status.map_version"]
            try:
                await self._server.self_check((cfg.unit_id, version.address, 1), [self.map.version])
            except (OSError, asyncio.TimeoutError) as exc:
                await self._server.stop()
                self._server = None
                raise NcLinkError(f"NC link self-check failed on tcp {cfg.host}:{cfg.port}: {exc}") from None
        else:
            self._server = ModbusRtuLine(self.execute, port=cfg.serial_port, unit=cfg.unit_id,
                                         baudrate=cfg.baudrate, parity=cfg.parity, stopbits=cfg.stopbits,
                                         bytesize=cfg.bytesize)
            try:
                await self._server.start()
            except OSError as exc:
                self._server = None
                raise NcLinkError(f"NC link cannot open rtu {cfg.serial_port}: {exc}") from None
        self._alive_task = asyncio.create_task(self._alive(), name="nc-alive")

    async def stop(self) -> None:
        if self._alive_task:
            self._alive_task.cancel()
            await asyncio.gather(self._alive_task, return_exceptions=True)
            self._alive_task = None
        if self._server:
            await self._server.stop()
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
    async def execute(self, function_code: int, address: int, count: int,
                      values: list[int] | None) -> list[int] | ExceptionCode | None:
        """One NC request, whatever the transport: the words read, None for a write done, or the exception.

        Reads copy from the image without an await, so one request is always
        answered from one consistent image.
        """
        img = self.image
        if function_code in READ_FCS:
            if address < img.lo or address + count > img.lo + len(img.words):
                return ExceptionCode.ILLEGAL_ADDRESS
            return img.read(address, count)
        if function_code not in WRITE_FCS:
            return ExceptionCode.ILLEGAL_FUNCTION
        regs = [self._writable.get(address + i) for i in range(count)]
        if None in regs:
            return ExceptionCode.ILLEGAL_ADDRESS
        if not all(self._legal(reg, int(v)) for reg, v in zip(regs, values)):
            return ExceptionCode.ILLEGAL_VALUE
        for reg, value in zip(regs, values):
            img.put(reg.name, int(value))
        code = img.get("cmd.command")
        if code:
            img.put("cmd.command", 0)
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

    async def _take(self, code: int) -> ExceptionCode | None:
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
        return ExceptionCode.DEVICE_FAILURE if failed else None
