"""NC link configuration, loaded from ``profiles/nc/server.toml``."""
from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from pathlib import Path

from scanner.paths import profiles_dir
from scanner.toml_schema import Field, SchemaError, Table, load_toml

__all__ = ["NcConfig", "PushConfig", "load_nc_config", "load_push_config"]


@dataclass(frozen=True)
class NcConfig:
    """Our Modbus server: ``transport`` "tcp" (host, port, allow) or "rtu" (serial_*)."""

    transport: str = "tcp"
    unit_id: int = 1
    host: str = "127.0.0.1"
    port: int = 502
    allow: tuple[str, ...] = ()
    max_connections: int = 16
    serial_port: str = ""
    baudrate: int = 19200
    parity: str = "E"
    stopbits: int = 1
    bytesize: int = 8
    alive_period_s: float = 0.5
    command_timeout_s: float = 1.0


@dataclass(frozen=True)
class PushConfig:
    """The NC's own Modbus TCP server that push mode writes into."""

    host: str = "127.0.0.1"
    port: int = 502
    unit_id: int = 1
    base_address: int = 0
    timeout_s: float = 0.5
    retries: int = 3
    retry_delay_s: float = 0.2


_IP = Field(str, doc="an IP address literal")
_SCHEMA = Table({
    "server": Table({
        "transport": Field(str, choices=("tcp", "rtu")),
        "unit_id": Field(int, min=1, max=247),
        "alive_period_s": Field(float, gt=0, max=60),
        "command_timeout_s": Field(float, gt=0, max=10),
        "tcp": Table({
            "host": _IP,
            "port": Field(int, min=1, max=65535),
            "allow": Field(list, item=str, default=[]),
            "max_connections": Field(int, min=1, max=256, default=16),
        }),
        "rtu": Table({
            "port": Field(str),
            "baudrate": Field(int, choices=(1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200)),
            "parity": Field(str, choices=("N", "E", "O")),
            "stopbits": Field(int, choices=(1, 2)),
            "bytesize": Field(int, choices=(7, 8)),
        }),
    }),
    "push": Table({
        "host": _IP,
        "port": Field(int, min=1, max=65535),
        "unit_id": Field(int, min=0, max=247),
        "base_address": Field(int, min=0, max=65535),
        "timeout_s": Field(float, gt=0, max=30),
        "retries": Field(int, min=0, max=20),
        "retry_delay_s": Field(float, min=0, max=30),
    }),
})


def _default(path):
    return Path(path) if path is not None else profiles_dir() / "nc" / "server.toml"


def _load(path) -> tuple[dict, str]:
    path = _default(path)
    doc = load_toml(path, _SCHEMA)
    for key, value in [("server.tcp.host", doc["server"]["tcp"]["host"]), ("push.host", doc["push"]["host"])] + [
            (f"server.tcp.allow[{i}]", a) for i, a in enumerate(doc["server"]["tcp"]["allow"])]:
        try:
            ipaddress.ip_address(value)
        except ValueError:
            raise SchemaError(str(path), key, f"must be an IP address, got {value!r}") from None
    return doc, str(path)


def load_nc_config(path: str | Path | None = None) -> NcConfig:
    """The server section of ``profiles/nc/server.toml`` (or ``path``)."""
    doc, _ = _load(path)
    s, tcp, rtu = doc["server"], doc["server"]["tcp"], doc["server"]["rtu"]
    return NcConfig(transport=s["transport"], unit_id=s["unit_id"], alive_period_s=s["alive_period_s"],
                    command_timeout_s=s["command_timeout_s"],
                    host=tcp["host"], port=tcp["port"], allow=tuple(tcp["allow"]),
                    max_connections=tcp["max_connections"],
                    serial_port=rtu["port"], baudrate=rtu["baudrate"], parity=rtu["parity"],
                    stopbits=rtu["stopbits"], bytesize=rtu["bytesize"])


def load_push_config(path: str | Path | None = None) -> PushConfig:
    """The push section of ``profiles/nc/server.toml`` (or ``path``)."""
    doc, _ = _load(path)
    return PushConfig(**doc["push"])
