"""The whole grinder as twins in this process, for the demo and end-to-end tests.

- the rotary axis: :class:`~machine_interface.axis.SimulatedDrive` on a
  python-can ``virtual`` channel (the controller's ``CanopenAxis`` talks to it
  through canopen),
- the head MCU: :class:`~firmware_host.head.HeadEmulator` behind a
  pseudo-terminal (the controller's ``HeadLink`` opens the device path),
- the cameras: :class:`~firmware_host.cameras.TwinCamera`, rendering with the
  optical twin at the drive's *physical* shaft angle when the emulated head
  fires, lit only if the emulated laser really is on.

Only the station opener asks this object for anything; the controller and the
analysis see the same interfaces as on the grinder.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

from firmware_host.cameras.twin_camera import TwinCamera, TwinRenderPool
from firmware_host.head import HeadEmulator
from machine_interface.axis import SimulatedDrive, load_drive_profile
from scanner.controller.station_config import StationConfig

__all__ = ["SimulatedMachine"]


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

    def camera(self, name: str, trigger_bit: int) -> TwinCamera:
        if name not in self.calibration.cameras:
            raise ValueError(f"rig has no camera {name!r} (has {sorted(self.calibration.cameras)})")
        cam = TwinCamera(name, trigger_bit, self._pool, lambda: self.drive.true_position_deg,
                         seed=self._seed * 31 + trigger_bit, held=lambda: self.held)
        self.head.add_trigger_listener(cam.on_trigger)
        return cam

    def __enter__(self) -> "SimulatedMachine":
        self.drive.start()
        self.head_port = self.head.start()
        return self

    def __exit__(self, *exc) -> None:
        self.head.stop()
        self.drive.stop()
        self._pool.close()
        self._tmp.cleanup()
