"""Writes each scan into the history when it ends, then applies the retention policy.

Watches the controller (its ``listeners``): a scan starts at ``homing`` and ends
at ``done``, ``fault`` or ``aborted``. The row and the retention run in a worker
thread, so neither the NC link nor the next scan waits for the database.
"""
from __future__ import annotations

import asyncio
import logging
import time
from datetime import datetime, timezone
from importlib.metadata import version
from typing import Any

from scanner.history import History
from scanner.history.retention import apply_retention

log = logging.getLogger(__name__)

__all__ = ["Recorder", "summary_of"]

ENDS = ("done", "fault", "aborted")


def summary_of(result: dict | None) -> dict[str, Any]:
    """The history's columns from a regrind-result/1 document (None: all empty)."""
    tool = (result or {}).get("tool") or {}
    wear = [t.get("flank_wear_mm") for t in ((result or {}).get("wear") or {}).get("teeth", [])]
    wear = [w for w in wear if w is not None]
    return {"flutes": tool.get("flutes"), "diameter_mm": tool.get("diameter_mm"),
            "runout_mm": tool.get("runout_mm"), "helix_deg": tool.get("helix_deg"),
            "wear_mm": max(wear) if wear else None, "warnings": len((result or {}).get("warnings") or [])}


class Recorder:
    """One per service: ``attach`` it to the controller; ``drain`` waits for the rows still being written."""

    def __init__(self, history: History, station, controller):
        self.history, self.station, self.controller = history, station, controller
        self._started: tuple[datetime, float] | None = None
        self._software = version("scanhead")
        self._pending: set[asyncio.Task] = set()
        controller.listeners.append(self._on_change)

    def _on_change(self, ctl) -> None:
        if ctl.state == "homing" and self._started is None:
            self._started = (datetime.now(timezone.utc), time.monotonic())
        elif ctl.state in ENDS and self._started is not None:
            values = self._row(ctl)
            self._started = None
            task = asyncio.get_running_loop().create_task(asyncio.to_thread(self._write, values))
            self._pending.add(task)
            task.add_done_callback(self._pending.discard)

    def _row(self, ctl) -> dict[str, Any]:
        st = self.station
        started, t0 = self._started
        family = st.config.family_for(ctl.request.profile_number)
        folder = st.data_dir / "scans" / st.scan_name if st.scan_name else None
        fault_code = ctl.error_code if ctl.state == "fault" else 0
        return {
            "station": st.config.raw["name"], "scan_seq": ctl.scan_seq, "name": st.scan_name or "",
            "started_utc": started, "duration_s": time.monotonic() - t0, "outcome": ctl.state,
            "fault_code": fault_code, "fault_message": ctl.error_message if ctl.state == "fault" else "",
            "tool_id": st.tool_id, "profile_number": ctl.request.profile_number,
            "family": family.stem if family is not None else None, "strategy": ctl.request.strategy,
            "head_serial": st.head.identity.serial, "calibration": st.config.raw["calibration"], "software_version": self._software,
            "recording": str(folder) if folder is not None and folder.is_dir() else None,  # partial after a fault
            "result": str(st.result_path) if st.result_path is not None else None,
            **summary_of(ctl.result if ctl.state == "done" else None),
        }

    def _write(self, values: dict[str, Any]) -> None:
        try:
            self.history.add(**values)
        except Exception:  # the scan is done and its files are on disk: a database outage loses one row
            log.exception("history: scan %s not recorded", values["name"])
        try:
            deleted = apply_retention(self.station.data_dir, self.station.retention)
            self.history.recordings_deleted(str(p) for p in deleted)
        except Exception:
            log.exception("retention failed")

    async def drain(self) -> None:
        if self._pending:
            await asyncio.gather(*self._pending, return_exceptions=True)
