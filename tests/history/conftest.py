"""The history's databases: SQLite in a temp folder, and PostgreSQL as a real server this session starts.

The PostgreSQL cluster is Debian's ``postgresql`` (initdb and pg_ctl on a temp
folder, listening only on a unix socket in it). Without the binaries the
PostgreSQL cases skip, except under CI=true, where they fail: CI installs them.
"""
from __future__ import annotations

import glob
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest


def _pg_bin() -> Path | None:
    for cand in [os.path.dirname(shutil.which("pg_ctl") or "")] + sorted(glob.glob("/usr/lib/postgresql/*/bin"),
                                                                        reverse=True):
        if cand and Path(cand, "initdb").exists() and Path(cand, "pg_ctl").exists():
            return Path(cand)
    return None


@pytest.fixture(scope="session")
def postgres_url():
    """A throwaway PostgreSQL cluster: its SQLAlchemy URL (one database per test comes from ``db_url``)."""
    bindir = _pg_bin()
    if bindir is None:
        if os.environ.get("CI") == "true":
            pytest.fail("PostgreSQL binaries (initdb, pg_ctl) missing: .ci/run installs Debian's postgresql")
        pytest.skip("PostgreSQL binaries (initdb, pg_ctl) not installed")
    # not under pytest's temp folder: that is private to the user running the tests, and the server runs as
    # postgres when the tests run as root
    root = Path(tempfile.mkdtemp(prefix="scanhead-pg-"))
    data, sock = root / "data", root / "sock"
    sock.mkdir()
    run_as: list[str] = []
    if os.geteuid() == 0:  # postgres refuses to run as root: the cluster belongs to Debian's postgres user
        run_as = ["runuser", "-u", "postgres", "--"]
        shutil.chown(root, "postgres")
        shutil.chown(sock, "postgres")

    def pg(*args: str) -> None:
        subprocess.run(run_as + [str(bindir / args[0]), *args[1:]], check=True, capture_output=True, timeout=120)

    pg("initdb", "-D", str(data), "-U", "scanhead", "--auth=trust", "-E", "UTF8", "--no-sync")
    pg("pg_ctl", "-D", str(data), "-l", str(root / "log"), "-w", "-t", "60", "start",
       "-o", f"-c listen_addresses='' -c unix_socket_directories={sock} -c fsync=off")
    try:
        yield f"postgresql+psycopg://scanhead@/postgres?host={sock}"
    finally:
        pg("pg_ctl", "-D", str(data), "-m", "immediate", "-w", "stop")
        shutil.rmtree(root, ignore_errors=True)


_DB_COUNTER = [0]


@pytest.fixture(params=["sqlite", "postgresql"])
def db_url(request, tmp_path):
    """An empty database of each kind."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'history.sqlite'}"
    from sqlalchemy import create_engine, text

    base = request.getfixturevalue("postgres_url")
    _DB_COUNTER[0] += 1
    name = f"h{_DB_COUNTER[0]}"
    engine = create_engine(base, isolation_level="AUTOCOMMIT")
    with engine.connect() as conn:
        conn.execute(text(f"CREATE DATABASE {name}"))
    engine.dispose()
    return base.replace("/postgres?", f"/{name}?")
