"""The scanhead service: NC link, controller and station, running together.

:func:`open_station` opens the devices a station configuration names (the
only place that knows real from twin); :class:`Service` connects the NC's
commands to the state machine and the state machine's reports to the NC.
"""
from __future__ import annotations

import asyncio
import contextlib
import logging
from pathlib import Path
from typing import AsyncIterator

from machine_interface.axis import load_drive_profile, open_axis
from machine_interface.nc import (Command, CommandRefused, NcServer, load_nc_config, load_register_map)
from firmware_host.cameras import GenicamCamera, V4l2Camera
from firmware_host.head import HeadLink
from scanner.calibration import HeadCalibration
from scanner.controller.machine import ScanController, ScanRequest, Timeouts, Work
from scanner.controller.station import Station
from scanner.controller.station_config import StationConfig

log = logging.getLogger(__name__)

__all__ = ["open_station", "Service", "running_service"]


def _analyse_folder(folder: Path, **options) -> dict:
    from scanner.analysis import analyse_scan

    return analyse_scan(folder, **options)


@contextlib.contextmanager
def open_station(config: StationConfig, world=None):
    """Open the station's devices; ``world`` is the running :class:`SimulatedMachine` of a sim station.

    Devices are closed (laser off first, then the axis disabled) on exit.
    """
    from firmware_host.profiles.schemas import load_head_calibration

    ax = config.raw["axis"]
    head_cfg = config.raw["head"]
    if config.simulated:
        if world is None:
            raise ValueError(f"{config.source}: a simulated station needs its SimulatedMachine running")
        calibration = world.calibration
        port = world.head_port if head_cfg["port"] == "sim" else head_cfg["port"]
    else:
        head_profile = load_head_calibration(config.path(config.raw["calibration"]))
        calibration = HeadCalibration.from_dict(head_profile["laser"], head_profile["cameras"])
        port = head_cfg["port"]
    with contextlib.ExitStack() as stack:
        axis = open_axis(load_drive_profile(config.path(ax["drive_profile"])), interface=ax["interface"],
                         channel=ax["channel"])
        stack.callback(axis.close)
        head = HeadLink(port, baudrate=head_cfg["baudrate"])
        stack.callback(head.close)  # runs before axis.close: laser off first
        cameras = {}
        for name, cam in config.raw["cameras"].items():
            genicam = config.genicam_settings(name) if cam["device"] == "genicam" else None
            if config.simulated:
                cameras[name] = world.camera(name, cam["trigger_bit"], genicam)
            elif genicam is not None:
                cameras[name] = GenicamCamera(name, genicam, calibration.cameras[name].size_px)
            else:
                cameras[name] = V4l2Camera(name, cam["device"], calibration.cameras[name].size_px)
            stack.callback(cameras[name].close)
        bits = {n: c["trigger_bit"] for n, c in config.raw["cameras"].items()}
        yield Station(config, axis, head, cameras, bits, calibration, _analyse_folder,
                      tool_id=world.tool_id if world is not None else None)


class Service:
    """NC commands -> state machine triggers; state machine reports -> NC registers."""

    def __init__(self, station: Station, nc_config, register_map=None, timeouts: Timeouts | None = None):
        self.station = station
        self.map = register_map or load_register_map()
        self.nc = NcServer(nc_config, self.map, self._on_command)
        self.controller = ScanController(
            Work(station.home, station.scan, station.analyse, station.make_safe), self.nc,
            timeouts or Timeouts(), error_code_of=self._fault_code)
        self.strategy: str | None = None
        self._tasks: set[asyncio.Task] = set()

    def _fault_code(self, failure_code: str) -> int:
        """A ScanFailure code as the register map's ``fault`` enum value."""
        faults = self.map.enums["fault"]
        return faults.get(failure_code, faults["internal"])

    def _later(self, coro) -> None:
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _on_command(self, cmd: Command) -> None:
        """Short by contract (the NC's write waits for it): check, then fire the trigger.

        start, reset and ack run their transition before the write is answered:
        each only enters a state (the long work is a task), so when the NC reads
        the status next it already shows the new state, the new scan_seq and,
        after a start, no valid result. abort is only queued: stopping safely
        (laser off, axis quick stop) may take longer than the NC's write may
        wait; the state reaches ``aborted`` once that is done.
        """
        ctl = self.controller
        if cmd.kind == "start":
            if not ctl.can_start():
                raise CommandRefused("not_allowed_in_state")
            family = self.station.config.family_for(cmd.profile_number)
            if family is None or not family.exists():
                raise CommandRefused("unknown_profile")
            await ctl.start(ScanRequest(cmd.profile_number, self.strategy))
        elif cmd.kind == "abort":
            self._later(ctl.abort())
        elif cmd.kind == "reset":
            await ctl.reset()
        elif cmd.kind == "ack":
            if cmd.ack_seq != self.nc.result_seq:
                raise CommandRefused("stale_ack")
            await ctl.acknowledge()
        elif cmd.kind == "select_strategy":
            self.strategy = cmd.strategy

    async def start(self) -> None:
        await self.nc.start()
        await self.nc.set_status("idle", 0, 0.0, 0)

    async def stop(self) -> None:
        if self.controller.state in ("homing", "scanning", "analysing", "publishing"):
            await self.controller.abort()
        for t in list(self._tasks):
            t.cancel()
        await self.nc.stop()


@contextlib.asynccontextmanager
async def running_service(config: StationConfig, world=None, nc_port: int | None = None,
                          timeouts: Timeouts | None = None) -> AsyncIterator[Service]:
    """Devices opened, NC link listening, controller idle; everything safe and closed on exit."""
    nc_config = load_nc_config(config.path(config.raw["nc"]))
    if nc_port is not None:
        from dataclasses import replace

        nc_config = replace(nc_config, port=nc_port)
    from scanner.history import History
    from scanner.history.recorder import Recorder

    with open_station(config, world) as station:
        service = Service(station, nc_config, timeouts=timeouts)
        history = await asyncio.to_thread(History, config.history_url)  # migrated to the newest schema
        service.history, service.recorder = history, Recorder(history, station, service.controller)
        await service.start()
        try:
            yield service
        finally:
            await service.stop()
            await service.recorder.drain()
            history.close()
