"""The scan history on SQLite and on a real PostgreSQL server: migrations, rows, searches, a tool's regrinds."""
from __future__ import annotations

from datetime import datetime, timedelta, timezone

import pytest
from sqlalchemy import inspect, text

from scanner.history import HEAD_REVISION, History, Query

T0 = datetime(2026, 3, 1, 8, 0, tzinfo=timezone.utc)


def row(**over):
    values = dict(station="grinder 1", scan_seq=1, name="20260301T080000-1", started_utc=T0, duration_s=300.0,
                  outcome="done", fault_code=0, fault_message="", tool_id="T-100", profile_number=1,
                  family="endmill-4f-d12", strategy=None, head_serial="EMU-0001", calibration="heads/EMU-0001.toml",
                  software_version="0.1.0", recording="/data/scans/20260301T080000-1",
                  result="/data/results/20260301T080000-1.json", flutes=4, diameter_mm=12.0, runout_mm=0.004,
                  helix_deg=30.0, wear_mm=0.02, warnings=0)
    values.update(over)
    return values


def test_a_new_database_is_migrated_to_the_newest_schema(db_url):
    h = History(db_url)
    try:
        assert h.revision() == HEAD_REVISION
        cols = {c["name"] for c in inspect(h.engine).get_columns("scans")}
        assert {"tool_id", "family", "started_utc", "head_serial", "calibration", "software_version", "recording",
                "result", "duration_s", "fault_code", "fault_message", "strategy", "wear_mm"} <= cols
        History(db_url).close()  # opening it again migrates nothing and keeps it at head
        assert h.revision() == HEAD_REVISION
    finally:
        h.close()


def test_an_older_schema_is_upgraded_and_keeps_its_rows(db_url):
    h = History(db_url, migrate=False)
    try:
        h.upgrade("0001")
        assert h.revision() == "0001"
        with h.engine.begin() as conn:  # a row written by the scanhead of revision 0001 (no wear column yet)
            conn.execute(text(
                "INSERT INTO scans (station, scan_seq, name, started_utc, duration_s, outcome, fault_code, "
                "fault_message, tool_id, profile_number, software_version, warnings) VALUES ('g', 7, 'old', "
                ":t, 12.5, 'done', 0, '', 'T-1', 1, '0.0.9', 2)"), {"t": T0})
        h.upgrade()
        assert h.revision() == HEAD_REVISION
        (old,), total = h.search()
        assert total == 1 and old.name == "old" and old.scan_seq == 7 and old.wear_mm is None
        assert old.started_utc == T0
    finally:
        h.close()


def test_rows_round_trip_with_aware_utc_times(db_url):
    h = History(db_url)
    try:
        local = T0.astimezone(timezone(timedelta(hours=2)))
        sid = h.add(**row(started_utc=local))
        got = h.get(sid)
        assert got.started_utc == T0 and got.started_utc.tzinfo is not None
        assert got.diameter_mm == 12.0 and got.tool_id == "T-100" and got.head_serial == "EMU-0001"
        assert h.by_name("20260301T080000-1").id == sid
        with pytest.raises(Exception):  # a naive time is refused: nobody can tell which zone it meant
            h.add(**row(started_utc=datetime(2026, 3, 1, 8, 0)))
    finally:
        h.close()


def test_search_by_tool_family_and_date_newest_first(db_url):
    h = History(db_url)
    try:
        for k, (tool, fam) in enumerate([("T-100", "endmill-4f-d12"), ("T-200", "endmill-2f-d20"),
                                         ("t-100b", "endmill-4f-d12"), ("X_1%", "drill")]):
            h.add(**row(name=f"s{k}", tool_id=tool, family=fam, started_utc=T0 + timedelta(days=k)))
        rows, total = h.search(Query(tool_id="t-100"))
        assert total == 2 and [r.name for r in rows] == ["s2", "s0"]  # part of the id, any case, newest first
        assert h.search(Query(family="2F"))[1] == 1
        assert h.search(Query(tool_id="_"))[1] == 1  # LIKE's wildcards are matched as themselves
        assert h.search(Query(tool_id="%"))[1] == 1
        rows, total = h.search(Query(since=T0 + timedelta(days=1), until=T0 + timedelta(days=3)))
        assert [r.name for r in rows] == ["s2", "s1"]
        rows, total = h.search(Query(limit=2, offset=2))
        assert total == 4 and [r.name for r in rows] == ["s1", "s0"]
    finally:
        h.close()


def test_a_tools_regrinds_are_its_finished_scans_oldest_first(db_url):
    h = History(db_url)
    try:
        h.add(**row(name="b", started_utc=T0 + timedelta(days=30), diameter_mm=11.9, wear_mm=0.0))
        h.add(**row(name="a", started_utc=T0, diameter_mm=12.0))
        h.add(**row(name="f", started_utc=T0 + timedelta(days=31), outcome="fault", fault_code=10))
        h.add(**row(name="other", tool_id="T-1000"))
        assert [r.name for r in h.tool_series("T-100")] == ["a", "b"]
    finally:
        h.close()


def test_retention_marks_deleted_recordings(db_url):
    h = History(db_url)
    try:
        a = h.add(**row(name="a", recording="/d/scans/a"))
        b = h.add(**row(name="b", recording="/d/scans/b"))
        h.recordings_deleted(["/d/scans/a"], when=T0)
        assert h.get(a).recording_deleted_utc == T0 and h.get(b).recording_deleted_utc is None
    finally:
        h.close()
