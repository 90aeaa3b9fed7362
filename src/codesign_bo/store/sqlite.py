"""The SQLite run and campaign store (standard library ``sqlite3``).

See the package docstring (:mod:`codesign_bo.store`) for the data model and the resume recipe.
"""

from __future__ import annotations

import contextlib
import math
import os
import sqlite3
import threading
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InvalidInputError, StateError
from . import _json
from .records import (
    BatchRecord,
    EvaluationRecord,
    EvaluationState,
    RunRecord,
    Window,
    WindowRecord,
)
from .schema import check_existing, ensure_schema

__all__ = ["Store", "TransitionError", "utc_now"]

#: How long a writer waits for another writer's lock before giving up (s).
BUSY_TIMEOUT_S = 30.0

#: SQLite's words for a write the file system refused (full disk, I/O error, read-only).
_STORAGE_FAILURES = ("disk is full", "disk I/O error", "readonly database")

#: SQLite's largest integer (ids, iterations and indices are refused beyond it).
_MAX_INTEGER = 2**63 - 1

_EVAL_COLUMNS = (
    "id, run_id, iteration, idx, design, state, cost, control_best, result, failure_reason, "
    "created_at, started_at, finished_at, wall_time_s"
)


class TransitionError(InvalidInputError, StateError):
    """An evaluation cannot make the requested state change (for example: already complete).

    It is an :class:`InvalidInputError` (field ``evaluation_id``, so the CLI reports it as a
    user error) and a :class:`StateError`.
    """

    def __init__(self, evaluation_id: int, problem: str) -> None:
        self.evaluation_id = evaluation_id
        super().__init__("evaluation_id", f"evaluation {evaluation_id} {problem}")


def utc_now() -> str:
    """The current time as a UTC ISO 8601 string with microseconds.

    >>> utc_now().endswith("+00:00")
    True
    """
    return datetime.now(UTC).isoformat(timespec="microseconds")


def _timestamp(value: datetime | str | None, field: str) -> str:
    if value is None:
        return utc_now()
    if isinstance(value, str):
        try:
            value = datetime.fromisoformat(value)
        except ValueError:
            raise InvalidInputError(field, f"not an ISO 8601 time: {value!r}") from None
    if not isinstance(value, datetime):
        raise InvalidInputError(field, f"expected a datetime or ISO string, got {value!r}")
    if value.tzinfo is None:
        raise InvalidInputError(field, f"needs a time zone (UTC is stored), got {value!r}")
    return value.astimezone(UTC).isoformat(timespec="microseconds")


def _finite_cost(value: Any, field: str = "cost") -> float:
    if isinstance(value, bool):
        raise InvalidInputError(field, f"must be a finite number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(field, f"must be a finite number, got {value!r}") from None
    if not math.isfinite(v):
        raise InvalidInputError(field, f"must be a finite number, got {v!r}")
    return v


def _wall_time(value: Any) -> float | None:
    if value is None:
        return None
    v = _finite_cost(value, "wall_time_s")
    if v < 0:
        raise InvalidInputError("wall_time_s", f"must be non-negative, got {v!r}")
    return v


def _index(value: Any, field: str) -> int:
    if isinstance(value, np.integer):
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise InvalidInputError(field, f"must be a non-negative integer, got {value!r}")
    if value > _MAX_INTEGER:
        raise InvalidInputError(field, f"{value} is beyond SQLite's integers (at most 2**63 - 1)")
    return value


class Store:
    """The embedded store of runs, batches, evaluations and inner-loop windows.

    ``Store(path)`` opens (creating if needed) an SQLite file in WAL mode with foreign keys
    on; :meth:`memory` gives a throw-away in-memory store.  Every write is one atomic
    transaction (``BEGIN IMMEDIATE`` ... ``COMMIT``, rolled back on any exception); a second
    writer waits up to :data:`BUSY_TIMEOUT_S` for the lock instead of failing or corrupting.
    Only the orchestrator should write; any number of processes may read.

    >>> store = Store.memory()
    >>> run = store.create_run("demo", {"batch_size": 2, "seed": 0})
    >>> a, b = store.add_batch(run, 0, [{"x": 0.1}, {"x": 0.7}], {"L_hat": 3.5})
    >>> store.complete(b, cost=1.25, control_best={"theta_sp": 0.1})
    >>> store.fail(a, "slack tether at t = 31.2 s")
    >>> [(e.index, e.state.value, e.cost) for e in store.evaluations(run)]
    [(0, 'failed', None), (1, 'complete', 1.25)]
    >>> store.complete(b, cost=2.0)
    Traceback (most recent call last):
    ...
    codesign_bo.store.sqlite.TransitionError: evaluation_id: evaluation 2 is already complete with cost 1.25; refusing to overwrite it with cost 2.0
    >>> store.close()
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = str(path)
        self._memory = self.path == ":memory:"
        if not self._memory:
            parent = Path(self.path).parent
            if not parent.is_dir():
                raise InvalidInputError("path", f"directory {str(parent)!r} does not exist")
        self._lock = threading.RLock()
        self._depth = 0  # nesting of _write() inside transaction()
        try:
            conn = sqlite3.connect(
                self.path,
                timeout=BUSY_TIMEOUT_S,
                isolation_level=None,  # explicit BEGIN IMMEDIATE / COMMIT in _write()
                check_same_thread=False,  # guarded by self._lock
            )
        except sqlite3.OperationalError as exc:
            raise InvalidInputError("path", f"cannot open store {self.path!r}: {exc}") from None
        self._conn: sqlite3.Connection | None = conn
        try:
            self._configure(conn)
        except sqlite3.OperationalError as exc:  # locked beyond the busy timeout, read-only ...
            conn.close()
            self._conn = None
            raise InvalidInputError("path", f"cannot open store {self.path!r}: {exc}") from None
        except sqlite3.DatabaseError as exc:  # "file is not a database"
            conn.close()
            self._conn = None
            raise InvalidInputError(
                "path", f"{self.path!r} is not an SQLite database: {exc}"
            ) from None
        except BaseException:
            conn.close()
            self._conn = None
            raise

    def _configure(self, conn: sqlite3.Connection) -> None:
        """Pragmas and schema, retried while another process holds the file.

        Switching a brand-new file to WAL and creating the schema can report "database is
        locked" at once, without waiting for the busy timeout, when several processes open
        the same new store together; those attempts are retried until the timeout.
        """
        deadline = time.monotonic() + BUSY_TIMEOUT_S
        delay = 0.005
        while True:
            try:
                conn.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
                conn.execute("PRAGMA foreign_keys = ON")
                if not self._memory and os.path.getsize(self.path) > 0:
                    # a file that is not ours is refused before anything is written to it
                    # (switching to WAL rewrites its header)
                    check_existing(conn, repr(self.path))
                if not self._memory:
                    mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
                    if mode.lower() != "wal":  # pragma: no cover - e.g. network file systems
                        raise InvalidInputError(
                            "path", f"cannot use WAL mode on {self.path!r} (got {mode!r})"
                        )
                    # durable commits: a lab campaign must survive a power cut, not only a crash
                    conn.execute("PRAGMA synchronous = FULL")
                ensure_schema(conn, repr(self.path))
                return
            except sqlite3.OperationalError as exc:
                if "locked" not in str(exc) or time.monotonic() > deadline:
                    raise
                if conn.in_transaction:
                    conn.rollback()
                time.sleep(delay)
                delay = min(2 * delay, 0.1)

    @classmethod
    def memory(cls) -> Store:
        """A new, empty store that lives in memory only (tests, dry runs)."""
        return cls(":memory:")

    # --- connection management ------------------------------------------------------
    def close(self) -> None:
        with self._lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Store({self.path!r})"

    @property
    def conn(self) -> sqlite3.Connection:
        if self._conn is None:
            raise StateError(f"store {self.path!r} is closed")
        return self._conn

    @contextlib.contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        """One atomic write transaction: commit on success, roll back on any exception.

        Inside :meth:`transaction` it joins the enclosing transaction instead.
        """
        with self._lock:
            conn = self.conn
            if self._depth:
                self._depth += 1
                try:
                    yield conn
                finally:
                    self._depth -= 1
                return
            conn.execute("BEGIN IMMEDIATE")
            self._depth = 1
            try:
                with conn:  # commits, or rolls back and re-raises
                    yield conn
            except sqlite3.OperationalError as exc:
                if any(k in str(exc) for k in _STORAGE_FAILURES):
                    # rolled back: the store holds everything committed before
                    raise InvalidInputError(
                        "store",
                        f"cannot write {self.path!r}: {exc}; everything before is kept: free "
                        "space (or fix the file system), then resume",
                    ) from None
                raise
            finally:
                self._depth = 0

    @contextlib.contextmanager
    def transaction(self) -> Iterator[Store]:
        """Hold the write lock: every read and write inside is one atomic transaction.

        Other writers wait (up to :data:`BUSY_TIMEOUT_S`) until it ends; readers see the
        state before it until it commits.  A campaign's ``suggest`` reads the books, chooses
        a batch and records it inside one, so two at once cannot make two batches.

        >>> s = Store.memory(); r = s.create_run("r")
        >>> with s.transaction():
        ...     _ = s.add_batch(r, 0, [{"x": 1.0}])
        ...     s.counts(r)["pending"]
        1
        """
        with self._write():
            yield self

    def _read(self, sql: str, params: Sequence[Any] = ()) -> list[sqlite3.Row]:
        with self._lock:
            cur = self.conn.execute(sql, params)
            cur.row_factory = sqlite3.Row
            return cur.fetchall()

    @staticmethod
    def backup_partial(target: str | os.PathLike[str]) -> Path:
        """Where this process writes a :meth:`backup` to ``target`` before renaming it."""
        dest = Path(target)
        return dest.with_name(f".{dest.name}.{os.getpid()}.backup")

    def backup(
        self, target: str | os.PathLike[str], run: int | str | Sequence[int | str] | None = None
    ) -> int:
        """Write a consistent copy of the store (or of one ``run``, or several, only) to
        ``target``.

        SQLite's online backup (:meth:`sqlite3.Connection.backup`) copies one snapshot of the
        file while other processes go on writing it (a tuner committing windows is not held
        up).  The copy is written beside ``target``, checked (``PRAGMA integrity_check``),
        synced and renamed into place, so ``target`` is either the old file or the whole copy.
        With ``run``, the other runs are left out of the copy.  Returns the copy's size in
        bytes.

        >>> import tempfile, pathlib
        >>> d = pathlib.Path(tempfile.mkdtemp())
        >>> s = Store(d / "a.sqlite"); r = s.create_run("keep"); _ = s.create_run("other")
        >>> _ = s.backup(d / "b.sqlite", run="keep"); s.close()
        >>> [x.name for x in Store(d / "b.sqlite").runs()]
        ['keep']
        """
        if run is None:
            keep_ids = None
        elif isinstance(run, int | str):
            keep_ids = [self._run_id(run)]
        else:
            keep_ids = [self._run_id(r) for r in run]
        dest = Path(target)
        if not self._memory and dest.exists() and os.path.samefile(dest, self.path):
            raise InvalidInputError("to", "is the store itself; give another file")
        tmp = self.backup_partial(dest)
        try:
            copy = sqlite3.connect(tmp, isolation_level=None)
            try:
                with self._lock:
                    self.conn.backup(copy)
                copy.execute("PRAGMA journal_mode = DELETE")  # one self-contained file
                if keep_ids is not None:
                    keep = tuple(keep_ids)
                    marks = ", ".join("?" * len(keep))
                    evals = f"SELECT id FROM evaluations WHERE run_id NOT IN ({marks})"
                    copy.execute("BEGIN IMMEDIATE")
                    for table in ("windows", "attempts", "flights"):
                        copy.execute(f"DELETE FROM {table} WHERE evaluation_id IN ({evals})", keep)
                    for table, col in (
                        ("evaluations", "run_id"),
                        ("batches", "run_id"),
                        ("runs", "id"),
                    ):
                        copy.execute(f"DELETE FROM {table} WHERE {col} NOT IN ({marks})", keep)
                    copy.execute("COMMIT")
                    copy.execute("VACUUM")
                check = copy.execute("PRAGMA integrity_check").fetchone()[0]
                if check != "ok":  # pragma: no cover - a damaged source
                    raise StateError(f"the copy of {self.path!r} is damaged: {check}")
            finally:
                copy.close()
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
            os.replace(tmp, dest)
        except sqlite3.Error as exc:  # a full disk, an I/O error, a read-only folder...
            raise InvalidInputError("to", f"cannot write {str(dest)!r}: {exc}") from None
        except OSError as exc:
            raise InvalidInputError("to", f"cannot write {str(dest)!r}: {exc.strerror}") from None
        finally:
            with contextlib.suppress(OSError):
                tmp.unlink()
        with contextlib.suppress(OSError):  # the rename itself survives a power cut
            fd = os.open(dest.parent, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        return dest.stat().st_size

    # --- runs -----------------------------------------------------------------------
    def create_run(self, name: str, config: Mapping[str, Any] | None = None) -> int:
        """Create a run (or campaign) with a unique ``name``; return its id.

        ``config`` is any JSON-able mapping (spaces, batch size, seed, settings); a
        :class:`~codesign_bo.space.Space` inside it is stored in its JSON form.
        """
        if not isinstance(name, str) or not name.strip():
            raise InvalidInputError("name", f"a run needs a non-empty name, got {name!r}")
        config = {} if config is None else config
        if not isinstance(config, Mapping):
            raise InvalidInputError("config", f"must be a mapping, got {config!r}")
        text = _json.dumps(dict(config), field="config")
        with self._write() as conn:
            existing = conn.execute("SELECT id FROM runs WHERE name = ?", (name,)).fetchone()
            if existing is not None:
                raise InvalidInputError(
                    "name",
                    f"a run named {name!r} already exists (id {existing[0]}); "
                    "resume it (get_run/find_run) or choose another name",
                )
            cur = conn.execute(
                "INSERT INTO runs (name, created_at, config) VALUES (?, ?, ?)",
                (name, utc_now(), text),
            )
            return int(cur.lastrowid)

    def find_run(self, name: str) -> RunRecord | None:
        """The run called ``name``, or None."""
        rows = self._read("SELECT * FROM runs WHERE name = ?", (name,))
        return self._run(rows[0]) if rows else None

    def get_run(self, run: int | str) -> RunRecord:
        """The run with this id or name; unknown raises :class:`InvalidInputError` (``run``)."""
        if isinstance(run, str):
            rec = self.find_run(run)
        elif isinstance(run, int) and not isinstance(run, bool):
            rows = self._read("SELECT * FROM runs WHERE id = ?", (run,))
            rec = self._run(rows[0]) if rows else None
        else:
            raise InvalidInputError("run", f"expected a run id or name, got {run!r}")
        if rec is None:
            known = [r.name for r in self.runs()]
            raise InvalidInputError("run", f"no run {run!r} in {self.path!r}; known: {known}")
        return rec

    def runs(self) -> list[RunRecord]:
        return [self._run(r) for r in self._read("SELECT * FROM runs ORDER BY id")]

    def _run_id(self, run: int | str) -> int:
        return self.get_run(run).id

    @staticmethod
    def _run(row: sqlite3.Row) -> RunRecord:
        config = _json.loads(row["config"], f"run {row['name']!r} config")
        return RunRecord(row["id"], row["name"], row["created_at"], config)

    # --- batches --------------------------------------------------------------------
    def add_batch(
        self,
        run: int | str,
        iteration: int,
        designs: Sequence[Mapping[str, Any]],
        diagnostics: Mapping[str, Any] | None = None,
    ) -> list[int]:
        """Record batch ``iteration`` of ``run`` and its designs as pending evaluations.

        One transaction: either the batch and all its evaluations are stored, or nothing is.
        Returns the evaluation ids in the order of ``designs`` (index in batch 0, 1, ...).
        """
        run_id = self._run_id(run)
        iteration = _index(iteration, "iteration")
        if isinstance(designs, Mapping) or not isinstance(designs, Sequence) or not designs:
            raise InvalidInputError(
                "designs", f"expected a non-empty sequence of design mappings, got {designs!r}"
            )
        diag_text = _json.dumps(
            {} if diagnostics is None else dict(diagnostics), field="diagnostics", allow_nan=True
        )
        now = utc_now()
        ids: list[int] = []
        with self._write() as conn:
            if conn.execute(
                "SELECT 1 FROM batches WHERE run_id = ? AND iteration = ?", (run_id, iteration)
            ).fetchone():
                raise InvalidInputError("iteration", f"run {run_id} already has batch {iteration}")
            conn.execute(
                "INSERT INTO batches (run_id, iteration, created_at, diagnostics) "
                "VALUES (?, ?, ?, ?)",
                (run_id, iteration, now, diag_text),
            )
            for idx, design in enumerate(designs):
                if not isinstance(design, Mapping):
                    raise InvalidInputError(
                        f"designs[{idx}]", f"expected a mapping of names to values, got {design!r}"
                    )
                text = _json.dumps(dict(design), field=f"designs[{idx}]")
                cur = conn.execute(
                    "INSERT INTO evaluations (run_id, iteration, idx, design, state, created_at) "
                    "VALUES (?, ?, ?, ?, 'pending', ?)",
                    (run_id, iteration, idx, text, now),
                )
                ids.append(int(cur.lastrowid))
        return ids

    def add_to_batch(
        self,
        run: int | str,
        iteration: int,
        designs: Sequence[Mapping[str, Any]],
        replacement: Mapping[str, Any] | None = None,
    ) -> list[int]:
        """Add pending evaluations to an existing batch (replacements of abandoned designs),
        after its last index; ``replacement`` (the diagnostics of their choice) is appended
        to the batch's ``replacements`` list.  One transaction; returns the new ids."""
        run_id = self._run_id(run)
        iteration = _index(iteration, "iteration")
        if isinstance(designs, Mapping) or not isinstance(designs, Sequence) or not designs:
            raise InvalidInputError(
                "designs", f"expected a non-empty sequence of design mappings, got {designs!r}"
            )
        texts = [_json.dumps(dict(d), field=f"designs[{i}]") for i, d in enumerate(designs)]
        now = utc_now()
        with self._write() as conn:
            row = conn.execute(
                "SELECT diagnostics FROM batches WHERE run_id = ? AND iteration = ?",
                (run_id, iteration),
            ).fetchone()
            if row is None:
                raise InvalidInputError("iteration", f"run {run_id} has no batch {iteration}")
            diagnostics = _json.loads(row[0])
            if replacement is not None:
                diagnostics.setdefault("replacements", []).append(dict(replacement))
                conn.execute(
                    "UPDATE batches SET diagnostics = ? WHERE run_id = ? AND iteration = ?",
                    (
                        _json.dumps(diagnostics, field="diagnostics", allow_nan=True),
                        run_id,
                        iteration,
                    ),
                )
            top = conn.execute(
                "SELECT MAX(idx) FROM evaluations WHERE run_id = ? AND iteration = ?",
                (run_id, iteration),
            ).fetchone()[0]
            ids = []
            for j, text in enumerate(texts):
                cur = conn.execute(
                    "INSERT INTO evaluations (run_id, iteration, idx, design, state, created_at) "
                    "VALUES (?, ?, ?, ?, 'pending', ?)",
                    (run_id, iteration, (-1 if top is None else int(top)) + 1 + j, text, now),
                )
                ids.append(int(cur.lastrowid))
        return ids

    def batches(self, run: int | str) -> list[BatchRecord]:
        run_id = self._run_id(run)
        rows = self._read("SELECT * FROM batches WHERE run_id = ? ORDER BY iteration", (run_id,))
        return [
            BatchRecord(r["run_id"], r["iteration"], r["created_at"], _json.loads(r["diagnostics"]))
            for r in rows
        ]

    def next_iteration(self, run: int | str) -> int:
        """The iteration index the next batch of ``run`` should get (0 for a new run)."""
        run_id = self._run_id(run)
        row = self._read("SELECT MAX(iteration) AS m FROM batches WHERE run_id = ?", (run_id,))
        return 0 if row[0]["m"] is None else int(row[0]["m"]) + 1

    # --- evaluations ----------------------------------------------------------------
    def get_evaluation(self, evaluation_id: int) -> EvaluationRecord:
        """One evaluation; an unknown id raises :class:`InvalidInputError` (``evaluation_id``)."""
        evaluation_id = _index(evaluation_id, "evaluation_id")
        rows = self._read(f"SELECT {_EVAL_COLUMNS} FROM evaluations WHERE id = ?", (evaluation_id,))
        if not rows:
            raise InvalidInputError(
                "evaluation_id", f"no evaluation {evaluation_id} in {self.path!r}"
            )
        return self._evaluation(rows[0])

    def evaluations(
        self,
        run: int | str,
        state: EvaluationState | str | Iterable[EvaluationState | str] | None = None,
        iteration: int | None = None,
    ) -> list[EvaluationRecord]:
        """Evaluations of ``run`` in (iteration, index) order, optionally filtered by state(s)."""
        run_id = self._run_id(run)
        sql = f"SELECT {_EVAL_COLUMNS} FROM evaluations WHERE run_id = ?"
        params: list[Any] = [run_id]
        if state is not None:
            states = [state] if isinstance(state, str) else list(state)
            try:
                values = [EvaluationState(s).value for s in states]
            except ValueError:
                raise InvalidInputError(
                    "state",
                    f"unknown state in {states!r}; known: {[s.value for s in EvaluationState]}",
                ) from None
            sql += f" AND state IN ({', '.join('?' * len(values))})"
            params += values
        if iteration is not None:
            sql += " AND iteration = ?"
            params.append(_index(iteration, "iteration"))
        rows = self._read(sql + " ORDER BY iteration, idx", params)
        return [self._evaluation(r) for r in rows]

    @staticmethod
    def _evaluation(row: sqlite3.Row) -> EvaluationRecord:
        return EvaluationRecord(
            id=row["id"],
            run_id=row["run_id"],
            iteration=row["iteration"],
            index=row["idx"],
            design=_json.loads(row["design"]),
            state=EvaluationState(row["state"]),
            cost=row["cost"],
            control_best=_json.loads(row["control_best"]),
            result=_json.loads(row["result"]),
            failure_reason=row["failure_reason"],
            created_at=row["created_at"],
            started_at=row["started_at"],
            finished_at=row["finished_at"],
            wall_time_s=row["wall_time_s"],
        )

    def _locked_state(
        self, conn: sqlite3.Connection, evaluation_id: int
    ) -> tuple[EvaluationState, sqlite3.Row]:
        cur = conn.execute(
            f"SELECT {_EVAL_COLUMNS} FROM evaluations WHERE id = ?", (evaluation_id,)
        )
        cur.row_factory = sqlite3.Row
        row = cur.fetchone()
        if row is None:
            raise InvalidInputError(
                "evaluation_id", f"no evaluation {evaluation_id} in {self.path!r}"
            )
        return EvaluationState(row["state"]), row

    def mark_running(self, evaluation_id: int, started_at: datetime | str | None = None) -> None:
        """``pending`` (or ``running``, when re-dispatched after a resume) → ``running``."""
        evaluation_id = _index(evaluation_id, "evaluation_id")
        ts = _timestamp(started_at, "started_at")
        with self._write() as conn:
            state, _ = self._locked_state(conn, evaluation_id)
            if state.final:
                raise TransitionError(
                    evaluation_id, f"is already {state.value}; it cannot run again"
                )
            conn.execute(
                "UPDATE evaluations SET state = 'running', started_at = ? WHERE id = ?",
                (ts, evaluation_id),
            )

    def requeue_running(self, run: int | str) -> list[int]:
        """Put every ``running`` evaluation of ``run`` back to ``pending`` (resume after a crash).

        Returns their ids.  Windows already recorded for them are kept (and may be
        overwritten only by identical values), so call this only when no worker still runs them.
        """
        run_id = self._run_id(run)
        with self._write() as conn:
            ids = [
                r[0]
                for r in conn.execute(
                    "SELECT id FROM evaluations WHERE run_id = ? AND state = 'running' ORDER BY id",
                    (run_id,),
                )
            ]
            conn.execute(
                "UPDATE evaluations SET state = 'pending', started_at = NULL "
                "WHERE run_id = ? AND state = 'running'",
                (run_id,),
            )
        return ids

    def complete(
        self,
        evaluation_id: int,
        cost: float,
        control_best: Any = None,
        result: Any = None,
        wall_time_s: float | None = None,
        *,
        windows: Iterable[Window | Mapping[str, Any]] | None = None,
        finished_at: datetime | str | None = None,
    ) -> None:
        """Record the outcome of an evaluation: state ``complete`` with its cost ``J``.

        ``pending`` or ``running`` → ``complete``.  Completing an already complete evaluation
        with identical ``cost``, ``control_best`` and ``result`` does nothing (idempotent; a
        retried report is harmless); different values, or a ``failed`` evaluation, raise
        :class:`TransitionError`.  A NaN or infinite ``cost`` raises
        :class:`InvalidInputError` (``cost``) and changes nothing.  ``windows`` are recorded
        in the same transaction.  ``finished_at`` (timezone-aware) overrides "now" for
        results reported by hand after the fact.
        """
        evaluation_id = _index(evaluation_id, "evaluation_id")
        cost = _finite_cost(cost)
        control_text = (
            None if control_best is None else _json.dumps(control_best, field="control_best")
        )
        result_text, wall, ts, window_rows = self._finish_args(
            result, wall_time_s, finished_at, windows
        )
        with self._write() as conn:
            state, row = self._locked_state(conn, evaluation_id)
            if state is EvaluationState.COMPLETE:
                same = (
                    row["cost"] == cost
                    and _json.loads(row["control_best"]) == _json.loads(control_text)
                    and _json.loads(row["result"]) == _json.loads(result_text)
                )
                if not same:
                    raise TransitionError(
                        evaluation_id,
                        f"is already complete with cost {row['cost']!r}; refusing to overwrite "
                        f"it with cost {cost!r}"
                        + ("" if row["cost"] != cost else " and different control_best/result"),
                    )
                self._insert_windows(conn, evaluation_id, window_rows)
                return
            if state is EvaluationState.FAILED:
                raise TransitionError(
                    evaluation_id,
                    f"has failed ({row['failure_reason']}); a failed evaluation cannot be "
                    "completed",
                )
            self._insert_windows(conn, evaluation_id, window_rows)
            conn.execute(
                "UPDATE evaluations SET state = 'complete', cost = ?, control_best = ?, "
                "result = ?, failure_reason = NULL, finished_at = ?, wall_time_s = ? WHERE id = ?",
                (cost, control_text, result_text, ts, wall, evaluation_id),
            )

    def _finish_args(
        self,
        result: Any,
        wall_time_s: float | None,
        finished_at: datetime | str | None,
        windows: Iterable[Window | Mapping[str, Any]] | None,
    ) -> tuple[str | None, float | None, str, list[tuple]]:
        """The validated columns :meth:`complete` and :meth:`fail` both write."""
        result_text = (
            None if result is None else _json.dumps(result, field="result", allow_nan=True)
        )
        return (
            result_text,
            _wall_time(wall_time_s),
            _timestamp(finished_at, "finished_at"),
            self._window_rows(windows or ()),
        )

    def fail(
        self,
        evaluation_id: int,
        reason: str,
        result: Any = None,
        wall_time_s: float | None = None,
        *,
        windows: Iterable[Window | Mapping[str, Any]] | None = None,
        finished_at: datetime | str | None = None,
    ) -> None:
        """Record that an evaluation failed, with a human-readable ``reason``.

        ``pending`` or ``running`` → ``failed``.  Failing an already failed evaluation with the
        same reason and result does nothing; anything else on a finished evaluation raises
        :class:`TransitionError`.
        """
        evaluation_id = _index(evaluation_id, "evaluation_id")
        if not isinstance(reason, str) or not reason.strip():
            raise InvalidInputError("reason", f"a failure needs a non-empty reason, got {reason!r}")
        result_text, wall, ts, window_rows = self._finish_args(
            result, wall_time_s, finished_at, windows
        )
        with self._write() as conn:
            state, row = self._locked_state(conn, evaluation_id)
            if state is EvaluationState.FAILED:
                if row["failure_reason"] != reason or _json.loads(row["result"]) != _json.loads(
                    result_text
                ):
                    raise TransitionError(
                        evaluation_id,
                        f"has already failed ({row['failure_reason']}); refusing to overwrite",
                    )
                self._insert_windows(conn, evaluation_id, window_rows)
                return
            if state is EvaluationState.COMPLETE:
                raise TransitionError(
                    evaluation_id, f"is already complete with cost {row['cost']!r}; cannot fail it"
                )
            self._insert_windows(conn, evaluation_id, window_rows)
            conn.execute(
                "UPDATE evaluations SET state = 'failed', cost = NULL, failure_reason = ?, "
                "result = ?, finished_at = ?, wall_time_s = ? WHERE id = ?",
                (reason, result_text, ts, wall, evaluation_id),
            )

    def retry(self, evaluation_id: int) -> int:
        """Put a ``failed`` evaluation back to ``pending`` (a crashed flight to be flown again).

        The failed attempt (reason, result, times, windows) is moved to the ``attempts``
        archive in the same transaction, so nothing is lost; the evaluation starts again
        with no windows.  Returns the number of the archived attempt (0 for the first).
        Anything but a failed evaluation raises :class:`TransitionError`.

        >>> s = Store.memory(); r = s.create_run("r"); (a,) = s.add_batch(r, 0, [{"x": 1.0}])
        >>> s.fail(a, "slack tether"); s.retry(a), s.get_evaluation(a).state.value
        (0, 'pending')
        >>> [t["failure_reason"] for t in s.attempts(a)]
        ['slack tether']
        """
        evaluation_id = _index(evaluation_id, "evaluation_id")
        with self._write() as conn:
            state, row = self._locked_state(conn, evaluation_id)
            if state is not EvaluationState.FAILED:
                raise TransitionError(
                    evaluation_id, f"is {state.value}, not failed; only a failed design is retried"
                )
            windows = [
                {
                    "k": w[0],
                    "control": _json.loads(w[1]),
                    "cost": w[2],
                    "success": bool(w[3]),
                    "message": w[4],
                    "info": _json.loads(w[5]),
                }
                for w in conn.execute(
                    "SELECT k, control, cost, success, message, info FROM windows "
                    "WHERE evaluation_id = ? ORDER BY k",
                    (evaluation_id,),
                )
            ]
            attempt = conn.execute(
                "SELECT COUNT(*) FROM attempts WHERE evaluation_id = ?", (evaluation_id,)
            ).fetchone()[0]
            note = conn.execute(
                "SELECT note FROM flights WHERE evaluation_id = ? AND flight = 0",
                (evaluation_id,),
            ).fetchone()
            archived = row["result"]
            if note is not None and note[0]:  # the failed flight's note goes with it
                old = _json.loads(archived)
                old = old if isinstance(old, dict) else {"result": old} if old else {}
                archived = _json.dumps(old | {"note": note[0]}, field="result", allow_nan=True)
                conn.execute(
                    "UPDATE flights SET note = '' WHERE evaluation_id = ? AND flight = 0",
                    (evaluation_id,),
                )
            conn.execute(
                "INSERT INTO attempts (evaluation_id, attempt, failure_reason, result, started_at, "
                "finished_at, wall_time_s, windows, retried_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    evaluation_id,
                    attempt,
                    row["failure_reason"],
                    archived,
                    row["started_at"],
                    row["finished_at"],
                    row["wall_time_s"],
                    _json.dumps(windows, field="windows", allow_nan=True),
                    utc_now(),
                ),
            )
            conn.execute("DELETE FROM windows WHERE evaluation_id = ?", (evaluation_id,))
            conn.execute(
                "UPDATE evaluations SET state = 'pending', cost = NULL, control_best = NULL, "
                "result = NULL, failure_reason = NULL, started_at = NULL, finished_at = NULL, "
                "wall_time_s = NULL WHERE id = ?",
                (evaluation_id,),
            )
        return int(attempt)

    def attempts(self, evaluation_id: int) -> list[dict[str, Any]]:
        """The archived failed attempts of an evaluation (see :meth:`retry`), oldest first."""
        self.get_evaluation(evaluation_id)
        rows = self._read(
            "SELECT * FROM attempts WHERE evaluation_id = ? ORDER BY attempt", (evaluation_id,)
        )
        return [
            {
                "attempt": r["attempt"],
                "failure_reason": r["failure_reason"],
                "result": _json.loads(r["result"]),
                "started_at": r["started_at"],
                "finished_at": r["finished_at"],
                "wall_time_s": r["wall_time_s"],
                "windows": _json.loads(r["windows"]),
                "retried_at": r["retried_at"],
            }
            for r in rows
        ]

    # --- windows --------------------------------------------------------------------
    @staticmethod
    def _window_rows(windows: Iterable[Window | Mapping[str, Any]]) -> list[tuple[Any, ...]]:
        rows: list[tuple[Any, ...]] = []
        seen: set[int] = set()
        for i, w in enumerate(windows):
            if isinstance(w, Mapping):
                unknown = set(w) - {"k", "control", "cost", "success", "message", "info"}
                if unknown:
                    raise InvalidInputError(f"windows[{i}]", f"unknown keys {sorted(unknown)}")
                try:
                    w = Window(**w)
                except TypeError as exc:
                    raise InvalidInputError(f"windows[{i}]", str(exc)) from None
            if not isinstance(w, Window):
                raise InvalidInputError(f"windows[{i}]", f"expected a Window or mapping, got {w!r}")
            k = _index(w.k, f"windows[{i}].k")
            if k in seen:
                raise InvalidInputError(f"windows[{i}].k", f"window {k} given twice")
            seen.add(k)
            success = bool(w.success)
            if w.cost is None or (
                isinstance(w.cost, int | float) and not math.isfinite(w.cost) and not success
            ):
                if success:
                    raise InvalidInputError(
                        f"windows[{i}].cost", "a successful window needs a cost"
                    )
                cost = None
            else:
                cost = _finite_cost(w.cost, f"windows[{i}].cost")
            rows.append(
                (
                    k,
                    _json.dumps(dict(w.control), field=f"windows[{i}].control"),
                    cost,
                    int(success),
                    str(w.message),
                    _json.dumps(dict(w.info), field=f"windows[{i}].info", allow_nan=True),
                )
            )
        return rows

    @staticmethod
    def _insert_windows(
        conn: sqlite3.Connection, evaluation_id: int, rows: list[tuple[Any, ...]]
    ) -> None:
        for k, control, cost, success, message, info in rows:
            old = conn.execute(
                "SELECT control, cost, success, message, info FROM windows "
                "WHERE evaluation_id = ? AND k = ?",
                (evaluation_id, k),
            ).fetchone()
            if old is None:
                conn.execute(
                    "INSERT INTO windows (evaluation_id, k, control, cost, success, message, info) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?)",
                    (evaluation_id, k, control, cost, success, message, info),
                )
            elif (
                _json.loads(old[0]) != _json.loads(control)
                or old[1] != cost
                or old[2] != success
                or old[3] != message
                or _json.loads(old[4]) != _json.loads(info)
            ):
                raise TransitionError(
                    evaluation_id, f"already has a different window {k}; windows are write-once"
                )

    def record_windows(
        self, evaluation_id: int, windows: Iterable[Window | Mapping[str, Any]]
    ) -> None:
        """Append inner-loop windows (``k``, control, cost, success, message, info) atomically.

        Windows are write-once: re-recording window ``k`` with identical values does nothing,
        different values raise :class:`TransitionError`.  New windows cannot be added to a
        finished evaluation.
        """
        evaluation_id = _index(evaluation_id, "evaluation_id")
        rows = self._window_rows(windows)
        with self._write() as conn:
            state, _ = self._locked_state(conn, evaluation_id)
            if state.final:
                have = {
                    r[0]
                    for r in conn.execute(
                        "SELECT k FROM windows WHERE evaluation_id = ?", (evaluation_id,)
                    )
                }
                new = sorted({r[0] for r in rows} - have)
                flying = conn.execute(
                    "SELECT first_window FROM flights WHERE evaluation_id = ? AND state = "
                    "'running'",
                    (evaluation_id,),
                ).fetchone()
                if new and flying is not None and min(new) >= flying[0]:
                    new = []  # the windows of a repeat flight (start_flight)
                if new:
                    raise TransitionError(
                        evaluation_id, f"is already {state.value}; cannot add windows {new}"
                    )
            self._insert_windows(conn, evaluation_id, rows)

    # --- flights: repeat flights, notes and as-built values ---------------------------
    @staticmethod
    def _flight(row: sqlite3.Row) -> dict[str, Any]:
        return {
            "flight": row["flight"],
            "state": row["state"],
            "cost": row["cost"],
            "control_best": _json.loads(row["control_best"]),
            "result": _json.loads(row["result"]),
            "failure_reason": row["failure_reason"],
            "note": row["note"],
            "as_built": _json.loads(row["as_built"]),
            "first_window": row["first_window"],
            "started_at": row["started_at"],
            "finished_at": row["finished_at"],
        }

    def flights(self, evaluation_id: int) -> list[dict[str, Any]]:
        """The flight rows of an evaluation (``flights`` table), by flight number; empty for
        an evaluation with one flight and no note or as-built values."""
        self.get_evaluation(evaluation_id)
        rows = self._read(
            "SELECT * FROM flights WHERE evaluation_id = ? ORDER BY flight", (evaluation_id,)
        )
        return [self._flight(r) for r in rows]

    def run_flights(self, run: int | str) -> dict[int, list[dict[str, Any]]]:
        """:meth:`flights` of every evaluation of ``run`` that has flight rows, by id."""
        run_id = self._run_id(run)
        rows = self._read(
            "SELECT f.* FROM flights f JOIN evaluations e ON e.id = f.evaluation_id "
            "WHERE e.run_id = ? ORDER BY f.evaluation_id, f.flight",
            (run_id,),
        )
        out: dict[int, list[dict[str, Any]]] = {}
        for r in rows:
            out.setdefault(int(r["evaluation_id"]), []).append(self._flight(r))
        return out

    def set_flight_facts(
        self,
        evaluation_id: int,
        flight: int = 0,
        *,
        note: str | None = None,
        as_built: Mapping[str, float] | None = None,
    ) -> None:
        """Record a flight's ``note`` and (flight 0) the prototype's ``as_built`` values.

        Both are written once: the same value again does nothing, another value raises
        :class:`TransitionError` and changes nothing.  An evaluation must exist; flight 0's
        row is made when needed, a repeat flight's must exist (:meth:`start_flight`).
        """
        evaluation_id = _index(evaluation_id, "evaluation_id")
        flight = _index(flight, "flight")
        if note is not None and not isinstance(note, str):
            raise InvalidInputError("note", f"must be text, got {note!r}")
        if as_built is not None and flight != 0:
            raise InvalidInputError("as_built", "is recorded on flight 0 (once per prototype)")
        built = None if as_built is None else _json.dumps(dict(as_built), field="as_built")
        with self._write() as conn:
            self._locked_state(conn, evaluation_id)
            row = conn.execute(
                "SELECT note, as_built FROM flights WHERE evaluation_id = ? AND flight = ?",
                (evaluation_id, flight),
            ).fetchone()
            if row is None:
                if flight != 0:
                    raise InvalidInputError(
                        "flight", f"evaluation {evaluation_id} has no flight {flight}"
                    )
                conn.execute(
                    "INSERT INTO flights (evaluation_id, flight) VALUES (?, 0)", (evaluation_id,)
                )
                row = ("", None)
            if note:
                if row[0] and row[0] != note:
                    raise TransitionError(
                        evaluation_id,
                        f"flight {flight} already has the note {row[0]!r}; notes are written once",
                    )
                conn.execute(
                    "UPDATE flights SET note = ? WHERE evaluation_id = ? AND flight = ?",
                    (note, evaluation_id, flight),
                )
            if built is not None:
                old = _json.loads(row[1])
                if old is not None and old != _json.loads(built):
                    raise TransitionError(
                        evaluation_id,
                        f"already has the as-built values {old}; they are written once",
                    )
                conn.execute(
                    "UPDATE flights SET as_built = ? WHERE evaluation_id = ? AND flight = 0",
                    (built, evaluation_id),
                )

    def start_flight(self, evaluation_id: int) -> tuple[int, int, bool]:
        """Begin a repeat flight of a complete evaluation (or find the one under way).

        One transaction: the first flight's result is kept in flight 0's row (once), and a
        row ``running`` is added with the next flight number, its windows to follow the
        evaluation's last window.  Returns ``(flight, first_window, resumed)``; ``resumed``
        when a repeat flight was already running (an interrupted one: continue it).
        """
        evaluation_id = _index(evaluation_id, "evaluation_id")
        with self._write() as conn:
            state, row = self._locked_state(conn, evaluation_id)
            if state is not EvaluationState.COMPLETE:
                raise TransitionError(
                    evaluation_id, f"is {state.value}; only a complete design is flown again"
                )
            running = conn.execute(
                "SELECT flight, first_window FROM flights WHERE evaluation_id = ? AND state = "
                "'running'",
                (evaluation_id,),
            ).fetchone()
            if running is not None:
                return int(running[0]), int(running[1]), True
            first = conn.execute(
                "SELECT state FROM flights WHERE evaluation_id = ? AND flight = 0",
                (evaluation_id,),
            ).fetchone()
            if first is None:
                conn.execute(
                    "INSERT INTO flights (evaluation_id, flight) VALUES (?, 0)", (evaluation_id,)
                )
            if first is None or first[0] is None:  # keep the first flight's own result
                conn.execute(
                    "UPDATE flights SET state = 'complete', cost = ?, control_best = ?, "
                    "result = ?, started_at = ?, finished_at = ? WHERE evaluation_id = ? AND "
                    "flight = 0",
                    (
                        row["cost"],
                        row["control_best"],
                        row["result"],
                        row["started_at"],
                        row["finished_at"],
                        evaluation_id,
                    ),
                )
            n = conn.execute(
                "SELECT MAX(flight) FROM flights WHERE evaluation_id = ?", (evaluation_id,)
            ).fetchone()[0]
            k = conn.execute(
                "SELECT MAX(k) FROM windows WHERE evaluation_id = ?", (evaluation_id,)
            ).fetchone()[0]
            flight, first_window = int(n) + 1, 0 if k is None else int(k) + 1
            conn.execute(
                "INSERT INTO flights (evaluation_id, flight, state, first_window, started_at) "
                "VALUES (?, ?, 'running', ?, ?)",
                (evaluation_id, flight, first_window, utc_now()),
            )
        return flight, first_window, False

    def finish_flight(
        self,
        evaluation_id: int,
        flight: int,
        *,
        cost: float | None,
        control_best: Any = None,
        result: Any = None,
        failure_reason: str | None = None,
        estimate: tuple[float, Any, Any] | None = None,
    ) -> None:
        """End a repeat flight: ``complete`` with its ``cost`` or ``failed`` with a
        ``failure_reason``; with ``estimate`` (cost, control_best, result) the evaluation's
        own result becomes that estimate (the design's flights combined), in the same
        transaction."""
        evaluation_id = _index(evaluation_id, "evaluation_id")
        flight = _index(flight, "flight")
        value = None if cost is None else _finite_cost(cost)
        if value is None and not failure_reason:
            raise InvalidInputError("failure_reason", "a flight without a cost needs a reason")
        control_text = (
            None if control_best is None else _json.dumps(control_best, field="control_best")
        )
        result_text = (
            None if result is None else _json.dumps(result, field="result", allow_nan=True)
        )
        est = None
        if estimate is not None:
            est = (
                _finite_cost(estimate[0]),
                None if estimate[1] is None else _json.dumps(estimate[1], field="control_best"),
                _json.dumps(estimate[2], field="result", allow_nan=True),
            )
        with self._write() as conn:
            state, _ = self._locked_state(conn, evaluation_id)
            row = conn.execute(
                "SELECT state FROM flights WHERE evaluation_id = ? AND flight = ?",
                (evaluation_id, flight),
            ).fetchone()
            if row is None or row[0] != "running":
                raise TransitionError(
                    evaluation_id, f"has no flight {flight} under way; it cannot be finished"
                )
            conn.execute(
                "UPDATE flights SET state = ?, cost = ?, control_best = ?, result = ?, "
                "failure_reason = ?, finished_at = ? WHERE evaluation_id = ? AND flight = ?",
                (
                    "complete" if value is not None else "failed",
                    value,
                    control_text,
                    result_text,
                    None if value is not None else str(failure_reason),
                    utc_now(),
                    evaluation_id,
                    flight,
                ),
            )
            if est is not None:
                if state is not EvaluationState.COMPLETE:  # pragma: no cover - checked above
                    raise TransitionError(evaluation_id, f"is {state.value}, not complete")
                conn.execute(
                    "UPDATE evaluations SET cost = ?, control_best = ?, result = ? WHERE id = ?",
                    (*est, evaluation_id),
                )

    def windows(self, evaluation_id: int) -> list[WindowRecord]:
        """The recorded windows of an evaluation, in order of ``k``."""
        self.get_evaluation(evaluation_id)
        rows = self._read(
            "SELECT * FROM windows WHERE evaluation_id = ? ORDER BY k", (evaluation_id,)
        )
        return [
            WindowRecord(
                evaluation_id=r["evaluation_id"],
                k=r["k"],
                control=_json.loads(r["control"]),
                cost=r["cost"],
                success=bool(r["success"]),
                message=r["message"],
                info=_json.loads(r["info"]),
            )
            for r in rows
        ]

    # --- summaries ------------------------------------------------------------------
    def best(self, run: int | str) -> EvaluationRecord | None:
        """The complete evaluation of ``run`` with the lowest cost ``J`` (first on ties), or None.

        >>> s = Store.memory(); r = s.create_run("r"); a, b = s.add_batch(r, 0, [{"x": 1}, {"x": 2}])
        >>> s.complete(a, 3.0); s.complete(b, 2.0); s.best(r).design
        {'x': 2}
        """
        run_id = self._run_id(run)
        rows = self._read(
            f"SELECT {_EVAL_COLUMNS} FROM evaluations WHERE run_id = ? AND state = 'complete' "
            "ORDER BY cost, iteration, idx LIMIT 1",
            (run_id,),
        )
        return self._evaluation(rows[0]) if rows else None

    def counts(self, run: int | str) -> dict[str, int]:
        """Number of evaluations of ``run`` in each state.

        >>> s = Store.memory(); r = s.create_run("r"); _ = s.add_batch(r, 0, [{"x": 1.0}])
        >>> s.counts(r)
        {'pending': 1, 'running': 0, 'complete': 0, 'failed': 0}
        """
        run_id = self._run_id(run)
        out = {s.value: 0 for s in EvaluationState}
        for r in self._read(
            "SELECT state, COUNT(*) AS n FROM evaluations WHERE run_id = ? GROUP BY state",
            (run_id,),
        ):
            out[r["state"]] = r["n"]
        return out
