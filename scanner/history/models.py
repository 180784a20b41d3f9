"""The history's one table: a row per scan, written when the scan ends (done, fault or aborted)."""
from __future__ import annotations

from datetime import datetime, timezone


from sqlalchemy import DateTime, Float, Integer, String, Text
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column
from sqlalchemy.types import TypeDecorator

__all__ = ["Base", "ScanRow"]


class UtcDateTime(TypeDecorator):
    """Aware UTC times in and out: SQLite keeps no zone, PostgreSQL converts to the session's."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value, dialect):
        if value is not None and value.tzinfo is None:
            raise ValueError("history times must be timezone-aware")
        return None if value is None else value.astimezone(timezone.utc)

    def process_result_value(self, value, dialect):
        if value is None:
            return None
        return value.replace(tzinfo=timezone.utc) if value.tzinfo is None else value.astimezone(timezone.utc)


class Base(DeclarativeBase):
    pass


class ScanRow(Base):
    __tablename__ = "scans"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    station: Mapped[str] = mapped_column(String(200))  # several grinders may share one PostgreSQL history
    scan_seq: Mapped[int] = mapped_column(Integer)
    name: Mapped[str] = mapped_column(String(200), index=True)  # the scan's folder name (its results' stem)
    started_utc: Mapped[datetime] = mapped_column(UtcDateTime, index=True)
    duration_s: Mapped[float] = mapped_column(Float)
    outcome: Mapped[str] = mapped_column(String(16))  # done, fault, aborted
    fault_code: Mapped[int] = mapped_column(Integer, default=0)
    fault_message: Mapped[str] = mapped_column(Text, default="")
    tool_id: Mapped[str | None] = mapped_column(String(200), index=True)
    profile_number: Mapped[int] = mapped_column(Integer)
    family: Mapped[str | None] = mapped_column(String(200), index=True)  # the family profile's stem
    strategy: Mapped[str | None] = mapped_column(String(32))
    head_serial: Mapped[str | None] = mapped_column(String(100))
    calibration: Mapped[str | None] = mapped_column(String(500))
    software_version: Mapped[str] = mapped_column(String(50))
    recording: Mapped[str | None] = mapped_column(Text)  # the regrind-scan/1 folder; None if not recorded
    recording_deleted_utc: Mapped[datetime | None] = mapped_column(UtcDateTime)  # by retention
    result: Mapped[str | None] = mapped_column(Text)  # the regrind-result/1 (or refusal) file
    flutes: Mapped[int | None] = mapped_column(Integer)
    diameter_mm: Mapped[float | None] = mapped_column(Float)
    runout_mm: Mapped[float | None] = mapped_column(Float)
    helix_deg: Mapped[float | None] = mapped_column(Float)
    wear_mm: Mapped[float | None] = mapped_column(Float)  # the largest flank wear of any tooth
    warnings: Mapped[int] = mapped_column(Integer, default=0)
