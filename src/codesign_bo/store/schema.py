"""The store's SQLite schema and its version check.

Version history:

1. ``meta``, ``runs``, ``batches``, ``evaluations``, ``windows``.

Opening a store whose ``meta.schema_version`` is newer than :data:`SCHEMA_VERSION` (or not a
version at all) raises :class:`SchemaVersionError`; a future version of this module upgrades
older stores in :func:`ensure_schema`.
"""

from __future__ import annotations

import sqlite3

from ..errors import InvalidInputError

__all__ = ["SCHEMA_VERSION", "SchemaVersionError", "ensure_schema"]

#: The schema version this code writes and understands.
SCHEMA_VERSION = 1

APPLICATION = "codesign-bo store"

DDL = """
CREATE TABLE meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE runs (
    id         INTEGER PRIMARY KEY,
    name       TEXT NOT NULL UNIQUE,
    created_at TEXT NOT NULL,
    config     TEXT NOT NULL
);
CREATE TABLE batches (
    run_id      INTEGER NOT NULL REFERENCES runs(id),
    iteration   INTEGER NOT NULL CHECK (iteration >= 0),
    created_at  TEXT NOT NULL,
    diagnostics TEXT NOT NULL,
    PRIMARY KEY (run_id, iteration)
);
CREATE TABLE evaluations (
    id             INTEGER PRIMARY KEY,
    run_id         INTEGER NOT NULL,
    iteration      INTEGER NOT NULL,
    idx            INTEGER NOT NULL CHECK (idx >= 0),
    design         TEXT NOT NULL,
    state          TEXT NOT NULL
                   CHECK (state IN ('pending', 'running', 'complete', 'failed')),
    cost           REAL,
    control_best   TEXT,
    result         TEXT,
    failure_reason TEXT,
    created_at     TEXT NOT NULL,
    started_at     TEXT,
    finished_at    TEXT,
    wall_time_s    REAL CHECK (wall_time_s IS NULL OR wall_time_s >= 0),
    UNIQUE (run_id, iteration, idx),
    FOREIGN KEY (run_id, iteration) REFERENCES batches(run_id, iteration),
    CHECK (state <> 'complete' OR cost IS NOT NULL),
    CHECK (state <> 'failed' OR failure_reason IS NOT NULL)
);
CREATE INDEX evaluations_by_run_state ON evaluations(run_id, state);
CREATE TABLE windows (
    evaluation_id INTEGER NOT NULL REFERENCES evaluations(id),
    k             INTEGER NOT NULL CHECK (k >= 0),
    control       TEXT NOT NULL,
    cost          REAL,
    success       INTEGER NOT NULL CHECK (success IN (0, 1)),
    message       TEXT NOT NULL,
    info          TEXT NOT NULL,
    PRIMARY KEY (evaluation_id, k)
);
"""


class SchemaVersionError(InvalidInputError):
    """The file is not a codesign-bo store, or one of a schema version this code cannot read."""

    def __init__(self, problem: str) -> None:
        super().__init__("schema_version", problem)


def _tables(conn: sqlite3.Connection) -> set[str]:
    rows = conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'").fetchall()
    return {r[0] for r in rows}


#: The tables every store has had since schema version 1.
V1_TABLES = frozenset({"meta", "runs", "batches", "evaluations", "windows"})


def check_existing(conn: sqlite3.Connection, where: str) -> None:
    """Read-only check of an existing file: an empty database, or a codesign-bo store of a
    version this code reads with all its tables.  Raises :class:`SchemaVersionError`."""
    tables = _tables(conn)
    if not tables:
        return
    if "meta" not in tables:
        raise SchemaVersionError(
            f"{where} is an SQLite database but not a codesign-bo store (no meta table); "
            "it was left untouched"
        )
    _check_version(conn, where)
    missing = sorted(V1_TABLES - tables)
    if missing:
        raise SchemaVersionError(
            f"{where} is a damaged codesign-bo store: table {', '.join(missing)} is missing"
        )


def ensure_schema(conn: sqlite3.Connection, where: str) -> None:
    """Create the schema in an empty database, or check the version of an existing store.

    ``conn`` must be in autocommit mode (``isolation_level=None``); ``where`` names the store
    in error messages.
    """
    conn.execute("BEGIN IMMEDIATE")
    try:
        tables = _tables(conn)
        if not tables:
            for statement in DDL.split(";"):
                if statement.strip():
                    conn.execute(statement)
            conn.executemany(
                "INSERT INTO meta (key, value) VALUES (?, ?)",
                [("schema_version", str(SCHEMA_VERSION)), ("application", APPLICATION)],
            )
            conn.execute("COMMIT")
            return
        conn.execute("COMMIT")
    except BaseException:
        if conn.in_transaction:
            conn.execute("ROLLBACK")
        raise
    if "meta" not in tables:
        raise SchemaVersionError(
            f"{where} is an SQLite database but not a codesign-bo store (no meta table)"
        )
    _check_version(conn, where)


def _check_version(conn: sqlite3.Connection, where: str) -> None:
    row = conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
    if row is None:
        raise SchemaVersionError(f"{where} has a meta table without a schema_version")
    try:
        version = int(row[0])
    except ValueError:
        raise SchemaVersionError(f"{where} has an unreadable schema_version {row[0]!r}") from None
    if version > SCHEMA_VERSION:
        raise SchemaVersionError(
            f"{where} has schema version {version}, newer than the version {SCHEMA_VERSION} this "
            "codesign-bo understands; upgrade codesign-bo to open it"
        )
    if version < 1:
        raise SchemaVersionError(f"{where} has an unknown schema version {version}")
