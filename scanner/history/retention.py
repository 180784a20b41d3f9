"""Disk: the recordings' retention policy and the guard that keeps a scan from starting on a full disk.

Results (``data_dir/results``) are kept for ever; recordings (``data_dir/scans/<name>``,
gigabytes each) are deleted oldest first once older than ``recordings_days`` or
while all of them together exceed ``recordings_max_gb``. The newest recording
is never deleted by the size limit (it is the one just made).
"""
from __future__ import annotations

import logging
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger(__name__)

__all__ = ["RetentionPolicy", "apply_retention", "folder_bytes", "DiskTooFull", "check_free_space"]

GB = 1e9


@dataclass(frozen=True)
class RetentionPolicy:
    recordings_days: float = 0.0  # 0: no age limit
    recordings_max_gb: float = 0.0  # 0: no size limit
    reserve_gb: float = 1.0  # free space a scan must leave beyond its own estimated recording

    @classmethod
    def from_station(cls, table: dict) -> "RetentionPolicy":
        return cls(table["recordings_days"], table["recordings_max_gb"], table["reserve_gb"])


def folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def _recordings(data_dir: Path) -> list[Path]:
    scans = data_dir / "scans"
    folders = [p for p in scans.iterdir() if p.is_dir()] if scans.is_dir() else []
    return sorted(folders, key=lambda p: (p.stat().st_mtime, p.name))  # oldest first


def apply_retention(data_dir: Path, policy: RetentionPolicy, now_s: float | None = None) -> list[Path]:
    """Delete the recordings the policy no longer keeps; returns the folders deleted, oldest first."""
    now_s = time.time() if now_s is None else now_s
    folders = _recordings(Path(data_dir))
    doomed: list[Path] = []
    if policy.recordings_days > 0:
        cutoff = now_s - policy.recordings_days * 86400.0
        doomed = [p for p in folders if p.stat().st_mtime < cutoff]
    if policy.recordings_max_gb > 0:
        kept = [p for p in folders if p not in doomed]
        sizes = {p: folder_bytes(p) for p in kept}
        total = sum(sizes.values())
        for p in kept[:-1]:  # never the newest
            if total <= policy.recordings_max_gb * GB:
                break
            doomed.append(p)
            total -= sizes[p]
    for p in doomed:
        shutil.rmtree(p)
        log.info("retention: recording %s deleted", p)
    return doomed


class DiskTooFull(Exception):
    """The data folder's disk cannot hold the next recording."""


def check_free_space(data_dir: Path, needed_bytes: int, policy: RetentionPolicy) -> int:
    """Raise :class:`DiskTooFull` unless the disk of ``data_dir`` has ``needed_bytes`` plus the reserve free.

    Returns the free bytes. The folder need not exist yet (its nearest existing parent is asked)."""
    probe = Path(data_dir).absolute()
    while not probe.exists():
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    want = needed_bytes + int(policy.reserve_gb * GB)
    if free < want:
        raise DiskTooFull(f"{free / GB:.2f} GB free on the disk of {data_dir}, the scan needs {want / GB:.2f} GB "
                          f"({needed_bytes / GB:.2f} GB of recording + {policy.reserve_gb:g} GB reserve)")
    return free
