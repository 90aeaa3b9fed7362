"""One writer per output folder or store run: an advisory lock file (``fcntl.flock``).

:class:`OutputLock` takes an exclusive, non-blocking ``flock`` on a lock file and writes into
it who holds it (pid, host, command, start time).  A second writer is refused at once with a
:class:`LockedError` naming the holder.  The kernel releases the lock when its holder ends, in
any way (SIGKILL included), so a lock left by a dead process is simply taken over; its note
(still in the file, since only a clean release removes it) is kept in :attr:`OutputLock.previous`.

A clean release deletes the lock file while still holding the lock, so a run that ends
normally leaves no lock file behind.  A process that opened the file just before it was
deleted may then lock the deleted file; :meth:`OutputLock.acquire` therefore checks, once it
holds the lock, that the name still leads to the file it locked, and starts again if not, so
two processes never hold "the" lock at once.  Child processes do not inherit it (Python opens
files non-inheritable, and the process pools start their workers with only the descriptors
they need).

>>> import tempfile, pathlib
>>> folder = pathlib.Path(tempfile.mkdtemp())
>>> with OutputLock.folder(folder, command="codesign-bo reproduce") as lock:
...     try:
...         OutputLock.folder(folder, command="a second run").acquire()
...     except LockedError as exc:
...         print(exc.field, "|", exc.holder["command"], "|", exc.holder["pid"] == os.getpid())
out | codesign-bo reproduce | True
>>> OutputLock.folder(folder).acquire().release()  # free again once the first is released
>>> (folder / LOCK_NAME).exists()  # and a clean release leaves no lock file
False
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import urllib.parse
from datetime import UTC, datetime
from pathlib import Path
from types import TracebackType
from typing import Any

from .errors import InvalidInputError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = ["LOCK_NAME", "LockedError", "OutputLock", "describe_holder"]

#: Name of the lock file inside an output folder.
LOCK_NAME = ".codesign-bo.lock"

#: The longest file name most file systems take, in bytes.
_MAX_FILE_NAME = 255


class LockedError(InvalidInputError):
    """Another process holds the lock; :attr:`holder` is what it wrote (pid, host, command...)."""

    def __init__(self, field: str, path: Path, holder: dict[str, Any]) -> None:
        self.path = path
        self.holder = holder
        super().__init__(
            field,
            f"{path.parent if path.name == LOCK_NAME else path} is in use by "
            f"{describe_holder(holder)}; wait for it to finish or stop it first",
        )


def describe_holder(holder: dict[str, Any]) -> str:
    """``process 1234 on host h (codesign-bo reproduce ..., started 2026-...)``.

    >>> describe_holder({"pid": 7, "host": "lab", "command": "x", "started": "t"})
    'process 7 on lab (x, started t)'
    >>> describe_holder({})
    'another process'
    """
    if not holder.get("pid"):
        return "another process"
    extra = ", ".join(
        str(holder[k]) if k == "command" else f"started {holder[k]}"
        for k in ("command", "started")
        if holder.get(k)
    )
    return f"process {holder['pid']} on {holder.get('host', '?')}" + (
        f" ({extra})" if extra else ""
    )


def _read_note(fd: int) -> dict[str, Any]:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 65536).decode("utf-8", "replace").strip()
        note = json.loads(text) if text else {}
        return note if isinstance(note, dict) else {}
    except (OSError, ValueError):
        return {}


class OutputLock:
    """An exclusive lock on ``path`` (a lock file), taken by :meth:`acquire` or ``with``.

    ``field`` names the input the lock protects in the error a second writer gets (``out``
    for an output folder, ``store`` for a store run...).  ``command`` is recorded for that
    message (default: this process's command line).
    """

    def __init__(self, path: str | Path, *, command: str | None = None, field: str = "out"):
        self.path = Path(path)
        self.field = field
        self.command = command if command is not None else _command_line()
        self.previous: dict[str, Any] | None = None
        self._fd: int | None = None
        self._abs_path = ""

    @classmethod
    def folder(cls, folder: str | Path, *, command: str | None = None) -> OutputLock:
        """The lock of an output folder (``folder/.codesign-bo.lock``; the folder must exist)."""
        return cls(Path(folder) / LOCK_NAME, command=command, field="out")

    @classmethod
    def store_run(cls, store: str | Path, run: str, *, command: str | None = None) -> OutputLock:
        """The lock of one run of a store file (``<store>.<run>.lock`` beside it).

        The run's name is percent-encoded in the file name (``sim-informed/b4/s0`` is
        ``sim-informed%2Fb4%2Fs0``), so any run name gives one lock file beside the store; a
        name too long for a file name is replaced by its SHA-256.

        >>> OutputLock.store_run("/data/runs.sqlite", "lab/b4").path.name
        'runs.sqlite.lab%2Fb4.lock'
        """
        p = Path(store)
        name = urllib.parse.quote(run, safe="")
        if len(f"{p.name}.{name}.lock".encode()) > _MAX_FILE_NAME:
            name = hashlib.sha256(run.encode()).hexdigest()
        return cls(p.with_name(f"{p.name}.{name}.lock"), command=command, field="run")

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> OutputLock:
        """Take the lock now or raise :class:`LockedError` (never waits)."""
        if self._fd is not None:
            return self
        for _ in range(100):  # another holder deleting the file at this moment: open again
            fd = self._lock_file()
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except OSError:  # deleted by its releasing holder after we opened it
                same = False
            if same:
                break
            os.close(fd)
        else:  # pragma: no cover - a hundred releases in a row while we open the file
            raise InvalidInputError(self.field, f"cannot lock {self.path}: it keeps being replaced")
        previous = _read_note(fd)
        self.previous = previous or None  # a note left by a holder that did not release it
        note = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "command": self.command,
            "started": datetime.now(UTC).isoformat(timespec="seconds"),
        }
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(note) + "\n").encode(), 0)
        except OSError as exc:
            os.close(fd)
            raise InvalidInputError(
                self.field, f"cannot write the lock file {self.path}: {exc.strerror}"
            ) from None
        self._fd = fd
        self._abs_path = os.path.abspath(self.path)  # deleted by this name at the release
        return self

    def _lock_file(self) -> int:
        """Open (or create) the lock file and lock it; the descriptor, or an error."""
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise InvalidInputError(
                self.field, f"cannot create the lock file {self.path}: {exc.strerror}"
            ) from None
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_note(fd)
                os.close(fd)
                raise LockedError(self.field, self.path, holder) from None
            except OSError as exc:  # a file system without locks
                os.close(fd)
                raise InvalidInputError(
                    self.field, f"cannot lock {self.path}: {exc.strerror}"
                ) from None
        return fd

    def release(self) -> None:
        """Delete the lock file and release the lock (idempotent).

        The file is deleted while the lock is still held, so no other process can have
        locked it meanwhile (one that opened it before is sent back by :meth:`acquire`).
        """
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            if fcntl is not None:
                os.unlink(self._abs_path)
            else:  # pragma: no cover - no flock: the file is the only note left
                os.ftruncate(fd, 0)
        except OSError:
            pass
        finally:
            os.close(fd)  # closing the descriptor releases the flock

    def __enter__(self) -> OutputLock:
        return self.acquire()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.release()


def _command_line() -> str:
    import shlex
    import sys

    args = list(sys.argv)
    if args and args[0].endswith(("codesign-bo", "__main__.py")):
        args[0] = "codesign-bo"
    return shlex.join(args)
