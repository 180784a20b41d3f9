"""The whole grinder as twins in this process, for the demo and end-to-end tests.

- the rotary axis: :class:`~machine_interface.axis.SimulatedDrive` on a
  python-can ``virtual`` channel (the controller's ``CanopenAxis`` talks to it
  through canopen),
- the head MCU: :class:`~firmware_host.head.HeadEmulator` behind a
  pseudo-terminal (the controller's ``HeadLink`` opens the device path),
- the cameras: :class:`~firmware_host.cameras.TwinCamera`, rendering with the
  optical twin at the drive's *physical* shaft angle when the emulated head
  fires, lit only if the emulated laser really is on. A ``device = "genicam"``
  camera's frames then go out through Aravis' fake GigE Vision camera on
  loopback (:mod:`firmware_host.cameras.gige_twin`) and the controller takes
  them with :class:`~firmware_host.cameras.GenicamCamera`, GVCP and GVSP
  included; without Aravis installed it falls back to the in-process twin,
  saying so.

Only the station opener asks this object for anything; the controller and the
analysis see the same interfaces as on the grinder.
"""
from __future__ import annotations

import logging
import tempfile
from pathlib import Path

from firmware_host.cameras.genicam_camera import AravisUnavailable, GenicamCamera, GenicamSettings
from firmware_host.cameras.gige_twin import LOOPBACK, FakeGigECamera, GigETwinFeed
from firmware_host.cameras.twin_camera import RENDER_ALLOWANCE_S, TwinCamera, TwinRenderPool
from firmware_host.head import HeadEmulator
from machine_interface.axis import SimulatedDrive, load_drive_profile
from scanner.controller.station_config import StationConfig

__all__ = ["SimulatedMachine"]

log = logging.getLogger(__name__)


class SimulatedMachine:
    def __init__(self, config: StationConfig, render_workers: int = 2, scene=None):
        """``scene``: what the cameras see instead of the station's tool (a
        :class:`scanner.twin.calib_render.CalibrationScene` for ``capture-calibration``)."""
        from scanner.tool_model import load_tool
        from scanner.twin import load_rig

        sim = config.raw["sim"]
        ax = config.raw["axis"]
        if ax["interface"] != "virtual":
            raise ValueError(f"{config.source}: axis.interface: a simulated station uses 'virtual'")
        self.tool_id = f"twin:{sim['tool']}"
        self.tool = load_tool(sim["tool"])
        self.rig = load_rig(sim["rig"])
        self.calibration = self.rig.calibration
        self._seed = sim["seed"]
        self._tmp = tempfile.TemporaryDirectory(prefix="scanhead-sim-")
        self.drive = SimulatedDrive(ax["channel"], load_drive_profile(config.path(ax["drive_profile"])),
                                    seed=self._seed)
        # protocol 3: the head's illumination for calibration frames (docs/head_protocol.md)
        self.head = HeadEmulator(Path(self._tmp.name) / "head-flash.bin", seed=self._seed, protocol_versions=(2, 3))
        self._pool = TwinRenderPool(scene if scene is not None else self.tool, self.rig, workers=render_workers)
        self.held = None  # the free view the simulated engineer holds up (scene's index), None: nothing held
        self.head_port: str | None = None
        self.gige_feeds: dict[str, GigETwinFeed] = {}  # camera name -> its GigE twin, for tests

    def camera(self, name: str, trigger_bit: int, genicam: GenicamSettings | None = None):
        """The controller's backend for this twin camera: GenICam over loopback if ``genicam``, else in-process."""
        if name not in self.calibration.cameras:
            raise ValueError(f"rig has no camera {name!r} (has {sorted(self.calibration.cameras)})")
        cam = TwinCamera(name, trigger_bit, self._pool, lambda: self.drive.true_position_deg,
                         seed=self._seed * 31 + trigger_bit, held=lambda: self.held)
        if genicam is not None:
            try:
                return self._gige_camera(name, cam, genicam)
            except AravisUnavailable as exc:
                log.warning("camera %s: GenICam twin transport unavailable (%s): its frames come from the "
                            "in-process twin", name, exc)
        self.head.add_trigger_listener(cam.on_trigger)
        return cam

    def _gige_camera(self, name: str, twin: TwinCamera, settings: GenicamSettings) -> GenicamCamera:
        if settings.address != LOOPBACK or self.gige_feeds:
            # GVCP's port is fixed: one GigE device per address, and the twin only serves on 127.0.0.1
            raise ValueError(f"camera {name}: a simulated station has one GenICam camera, at {LOOPBACK}")
        size = self.calibration.cameras[name].size_px
        feed = GigETwinFeed(twin, FakeGigECamera(settings.id, sensor_px=size))
        self.gige_feeds[name] = feed
        self.head.add_trigger_listener(feed.on_trigger)
        return GenicamCamera(name, settings, size, latency_allowance_s=RENDER_ALLOWANCE_S)

    def __enter__(self) -> "SimulatedMachine":
        self.drive.start()
        self.head_port = self.head.start()
        return self

    def __exit__(self, *exc) -> None:
        self.head.stop()
        for feed in self.gige_feeds.values():
            feed.close()
        self.drive.stop()
        self._pool.close()
        self._tmp.cleanup()
