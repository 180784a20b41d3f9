"""Recording a ``regrind-calib/1`` capture on the machine (``scanhead capture-calibration``).

The station's own devices, as a scan opens them (:func:`scanner.controller.service.open_station`):
the axis is homed, the engineer presents the target for the free views (on
the sim station a simulated engineer holds it up), then the target clamped on
the axis is stepped through the readings; per step one frame with the head's
illumination and the laser off, one with the laser strobed and the
illumination off (head protocol 3, ``docs/head_protocol.md``). Frames go to
disk as they come; ``capture.json`` appears when the capture is complete.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from scanner.calibrate.capture import CaptureWriter

__all__ = ["record_capture"]


async def record_capture(station, out: Path, target_doc: dict, target_origin_z_mm: float, thetas_deg,
                         free_views: int, present: Callable[[int | None], None], exposure_us: int,
                         power_pct: float, say: Callable[[str], None] = lambda msg: None,
                         intrinsics: dict | None = None) -> Path:
    """Record the capture into ``out`` with ``station``; ``present(k)`` shows free view ``k`` (None: done).

    ``intrinsics``: known ``K``/``dist`` written into the capture (``--intrinsics-from``).
    """
    sizes = {name: station.calibration.cameras[name].size_px for name in station.cameras}
    writer = CaptureWriter(out, target_doc, sizes, target_origin_z_mm, intrinsics)
    try:
        await station.home_axis()
        for k in range(free_views):
            present(k)
            writer.add_free(await station._exposure(exposure_us, power_pct, laser=False, illuminate=True))
            say(f"free view {k + 1}/{free_views} recorded")
        present(None)
        for i, theta in enumerate(np.asarray(thetas_deg, float)):
            measured = await station._device("axis", station.axis.move_to, float(theta))
            lit = await station._exposure(exposure_us, power_pct, laser=False, illuminate=True)
            laser = await station._exposure(exposure_us, power_pct, laser=True)
            writer.add_step(measured, lit, laser)  # the axis reading, not the reading asked for
            say(f"axis step {i + 1}/{len(thetas_deg)} at {measured:.3f} deg recorded")
    finally:
        await station.make_safe()
    return writer.close()
