"""The scan history: a row per scan in a SQL database (SQLAlchemy, Alembic migrations).

SQLite in the station's data folder by default; a shop whose grinders share one
history names a PostgreSQL URL in the station file (docs/web.md). The schema is
migrated to the newest revision when the history is opened, so a station updated
to a newer scanhead keeps its rows.
"""
from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timezone
from importlib.resources import files
from pathlib import Path
from typing import Any, Iterable

from sqlalchemy import create_engine, func, make_url, select
from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session

from scanner.history.models import ScanRow

__all__ = ["History", "ScanRow", "HEAD_REVISION"]

HEAD_REVISION = "0002"


def _alembic_config(connection):
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(files("scanner.history") / "migrations"))
    cfg.attributes["connection"] = connection
    return cfg


@dataclass(frozen=True)
class Query:
    """A history search: every field optional; text fields match a part, case-insensitive."""

    tool_id: str | None = None
    family: str | None = None
    since: datetime | None = None
    until: datetime | None = None  # exclusive
    limit: int = 200
    offset: int = 0


class History:
    """The history database at ``url`` (an SQLAlchemy URL: ``sqlite:///...`` or ``postgresql+psycopg://...``)."""

    def __init__(self, url: str, migrate: bool = True):
        self.url = url
        args = {}
        parsed = make_url(url)
        if parsed.get_backend_name() == "sqlite":
            args = {"check_same_thread": False}  # used from the server's threads; SQLite serialises the writers
            if parsed.database and parsed.database != ":memory:":
                Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)  # a new station's data folder
        self.engine: Engine = create_engine(url, connect_args=args, pool_pre_ping=True)
        if migrate:
            self.upgrade()

    def upgrade(self, revision: str = "head") -> None:
        """Migrate the schema to ``revision`` (Alembic; the newest by default)."""
        from alembic import command

        with self.engine.begin() as conn:
            command.upgrade(_alembic_config(conn), revision)

    def revision(self) -> str | None:
        from alembic.runtime.migration import MigrationContext

        with self.engine.connect() as conn:
            return MigrationContext.configure(conn).get_current_revision()

    def close(self) -> None:
        self.engine.dispose()

    def add(self, **values: Any) -> int:
        """Record one scan; returns its id."""
        with Session(self.engine) as s, s.begin():
            row = ScanRow(**values)
            s.add(row)
            s.flush()
            return row.id

    def get(self, scan_id: int) -> ScanRow | None:
        with Session(self.engine, expire_on_commit=False) as s:
            return s.get(ScanRow, scan_id)

    def by_name(self, name: str) -> ScanRow | None:
        """The newest row of the scan folder ``name``."""
        with Session(self.engine, expire_on_commit=False) as s:
            return s.scalars(select(ScanRow).where(ScanRow.name == name).order_by(ScanRow.id.desc())).first()

    def _where(self, q: Query):
        stmt = select(ScanRow)
        if q.tool_id:
            stmt = stmt.where(func.lower(ScanRow.tool_id).contains(q.tool_id.lower(), autoescape=True))
        if q.family:
            stmt = stmt.where(func.lower(ScanRow.family).contains(q.family.lower(), autoescape=True))
        if q.since is not None:
            stmt = stmt.where(ScanRow.started_utc >= q.since)
        if q.until is not None:
            stmt = stmt.where(ScanRow.started_utc < q.until)
        return stmt

    def search(self, q: Query = Query()) -> tuple[list[ScanRow], int]:
        """The rows matching ``q``, newest first (one page of ``q.limit``), and how many match in all."""
        stmt = self._where(q)
        with Session(self.engine, expire_on_commit=False) as s:
            total = s.scalar(select(func.count()).select_from(stmt.subquery()))
            rows = list(s.scalars(stmt.order_by(ScanRow.started_utc.desc(), ScanRow.id.desc())
                                  .limit(q.limit).offset(q.offset)))
        return rows, int(total or 0)

    def tool_series(self, tool_id: str) -> list[ScanRow]:
        """Every finished scan of exactly this tool, oldest first: its regrinds."""
        with Session(self.engine, expire_on_commit=False) as s:
            return list(s.scalars(select(ScanRow).where(ScanRow.tool_id == tool_id, ScanRow.outcome == "done")
                                  .order_by(ScanRow.started_utc, ScanRow.id)))

    def recordings_deleted(self, recordings: Iterable[str], when: datetime | None = None) -> None:
        """Mark the rows of these recording folders as deleted by retention (the results stay)."""
        when = when or datetime.now(timezone.utc)
        folders = list(recordings)
        if not folders:
            return
        with Session(self.engine) as s, s.begin():
            for row in s.scalars(select(ScanRow).where(ScanRow.recording.in_(folders))):
                row.recording_deleted_utc = when
