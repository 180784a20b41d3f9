"""The camera twin: frames rendered by the optical twin when the emulated head fires.

The frame shows the tool at the simulated drive's *physical* shaft angle at
the moment of the trigger (not at the angle the controller asked for, nor at
the encoder reading it gets back), lit or not according to the emulated
laser's real state. Rendering runs in a process pool so both cameras of a
step render in parallel while the controller carries on.
"""
from __future__ import annotations

import concurrent.futures as cf
import queue
from typing import Callable

import numpy as np

RENDER_ALLOWANCE_S = 120.0  # what rendering a frame may take on a loaded PC: slower than a real camera
_worker_scene: tuple = ()


def _init_worker(tool, rig) -> None:
    global _worker_scene  # one scene per worker process, set once (pickled once)
    _worker_scene = (tool, rig)


def _render(camera: str, theta_deg: float, laser_on: bool, seed: int, illuminated: bool = False,
            held=None) -> np.ndarray:
    from scanner.twin import render_frame

    tool, rig = _worker_scene
    if hasattr(tool, "frame"):  # a calibration target, not a tool (scanner.twin.calib_render.CalibrationScene)
        return tool.frame(rig, camera, theta_deg, laser_on, illuminated, held, seed)
    return render_frame(tool, rig, camera, theta_deg, seed=seed, laser_on=laser_on)


class TwinRenderPool:
    """Worker processes holding one tool and rig; ``submit`` renders a frame."""

    def __init__(self, tool, rig, workers: int = 2):
        self._pool = cf.ProcessPoolExecutor(workers, initializer=_init_worker, initargs=(tool, rig))

    def submit(self, camera: str, theta_deg: float, laser_on: bool, seed: int, illuminated: bool = False,
               held=None) -> cf.Future:
        return self._pool.submit(_render, camera, theta_deg, laser_on, seed, illuminated, held)

    def close(self) -> None:
        self._pool.shutdown(cancel_futures=True)


class TwinCamera:
    """Sim backend of :class:`~firmware_host.cameras.CameraBackend`.

    ``trigger_bit`` is this camera's bit in the head's camera mask;
    ``shaft_angle_deg`` reads the simulated drive's physical angle. Subscribe
    :meth:`on_trigger` to the head emulator's trigger events.
    """

    def __init__(self, name: str, trigger_bit: int, pool: TwinRenderPool,
                 shaft_angle_deg: Callable[[], float], seed: int = 0, held: Callable[[], object] | None = None):
        self.name = name
        self._held = held  # what the engineer holds in front of the cameras (calibration), read per trigger
        self._bit = trigger_bit
        self._pool = pool
        self._angle = shaft_angle_deg
        self._seed = seed
        self._count = 0
        self._frames: queue.Queue[cf.Future] = queue.Queue()

    def render(self, event) -> cf.Future | None:
        """The frame this trigger exposes, rendering; None if the trigger is not for this camera."""
        if not event.camera_mask & (1 << self._bit):
            return None
        self._count += 1
        return self._pool.submit(self.name, self._angle(), bool(event.laser_on), self._seed * 1_000_003 + self._count,
                                 bool(event.illuminated), self._held() if self._held else None)

    def on_trigger(self, event) -> None:
        fut = self.render(event)
        if fut is not None:
            self._frames.put(fut)

    def arm(self) -> None:
        while True:
            try:
                self._frames.get_nowait().cancel()
            except queue.Empty:
                return

    def grab(self, timeout_s: float) -> np.ndarray:
        from firmware_host.cameras import CameraTimeout

        try:
            fut = self._frames.get(timeout=timeout_s)
        except queue.Empty:
            raise CameraTimeout(f"camera {self.name}: no trigger within {timeout_s} s") from None
        return fut.result(timeout=max(timeout_s, RENDER_ALLOWANCE_S))

    def close(self) -> None:
        self.arm()
