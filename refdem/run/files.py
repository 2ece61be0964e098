"""What refdem promises about the files it writes (docs/files.md).

* :func:`atomic_write`: every file refdem writes goes to a unique temporary
  name in its target directory (``.<name>.<pid>.<random>.tmp``) and is renamed onto
  its name when complete, so a reader sees the old file or the new one, never
  half of one, and two writers of one file never share a temporary name.
* :func:`check_output_dir` and :func:`check_output_file`: before any
  simulation starts, a command checks that it can write every location it
  will write (the directory exists or can be made and takes a file; no file
  name is taken by a directory), so a run never computes for an hour and then
  dies on a read-only directory.
* :class:`DirectoryLock`: a directory written by one ``refdem run``,
  ``refdem sweep`` or ``refdem figure`` is locked (a kernel lock, flock, on
  ``.refdem.lock``, which holds the owner's pid, host and command); a second
  writer is refused with a message naming the owner; the lock of a process
  that is gone (killed) was released by the kernel and is simply taken.

Failures are :class:`OutputError` (a ValueError: the command's input, the
output location, is what is wrong) and :class:`DirectoryInUse`.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import tempfile
import time
from pathlib import Path

#: The lock file of a directory in use (DirectoryLock).
LOCK_NAME = ".refdem.lock"


class OutputError(ValueError):
    """An output location refdem cannot write; the message names it and the cause."""


class DirectoryInUse(RuntimeError):
    """A directory is locked by another running refdem process (DirectoryLock)."""


def atomic_write(path, write, mode: str = "wb") -> Path:
    """Write ``path`` atomically: ``write(fh)`` fills a unique temporary file in the same
    directory, which is flushed to disk and renamed onto ``path``. On any error the
    temporary file is removed and ``path`` is left as it was. Returns ``path``.

    The temporary name is ``.<name>.<pid>.<random>.tmp``: unique (tempfile.mkstemp creates
    it with O_EXCL, its random part chosen afresh until no file has it), and a leftover of a
    killed process says which process it was. This is refdem's only temporary-file-then-rename
    (a test checks that no other module calls os.replace or os.rename)."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path} is a directory; refdem must write a file there")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.",
                               suffix=".tmp")
    try:
        with os.fdopen(fd, mode, **({} if "b" in mode else {"newline": ""})) as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path, text: str) -> Path:
    """:func:`atomic_write` of a text (UTF-8)."""
    return atomic_write(path, lambda fh: fh.write(text.encode()))


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def check_output_dir(directory, option: str = "--out") -> Path:
    """Make ``directory`` (with its parents) and check that a file can be created in it;
    :class:`OutputError` naming ``option``, the directory and the cause otherwise."""
    if not str(directory).strip():
        raise OutputError(f"{option} '': give a directory name ('.' for the current directory)")
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        raise OutputError(f"{option} {directory}: is a file, not a directory")
    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=directory, prefix=".refdem-probe.", suffix=".tmp")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"{option} {directory}: cannot write there "
                          f"({exc.strerror or type(exc).__name__})") from None
    return directory


def check_output_file(path, option: str = "--out") -> Path:
    """Check that ``path`` can be written by :func:`atomic_write`: its directory takes a
    file (:func:`check_output_dir`) and the name is not a directory."""
    path = Path(path)
    check_output_dir(path.parent, option)
    if path.is_dir():
        raise OutputError(f"{option}: {path} is a directory; refdem must write a file there "
                          "(remove or rename the directory)")
    return path


class DirectoryLock:
    """Exclusive use of a directory by one refdem process (a context manager).

    ``DirectoryLock(directory, command)`` opens ``directory/.refdem.lock`` and takes
    an exclusive lock on it (``fcntl.flock``, non-blocking), then writes {"pid",
    "host", "command", "started"} into it. The kernel holds the lock for the open
    file: it is released when the process ends in any way (exit, crash, ``kill -9``;
    workers forked while it is held share it and end with their parent), so a lock
    is never left stale and taking it over is atomic (no two processes can hold it,
    whatever the timing). If another process holds it, :class:`DirectoryInUse`
    names the owner written in the file. ``stale``: the previous owner's record when the file named
    one that no longer holds the lock (a killed run; for the note "took over the
    stale lock"). On release the file is emptied and unlocked (not removed: removing
    it would let a process that opened it a moment before lock a file no one else
    sees). A lock file that is a directory, or in a directory refdem cannot write, is
    an :class:`OutputError`.

    ``name``, ``target`` and ``option`` lock one output file instead of a directory: the
    lock file ``directory/name`` stands for ``target`` (for example the hidden
    ``.results.json.lock`` beside ``results.json``), and the refusal names ``target`` and
    the option that gave it.
    """

    def __init__(self, directory, command: str, *, name: str = LOCK_NAME, target=None,
                 option: str = "--out"):
        self.directory = Path(directory)
        self.path = self.directory / name
        self.target = Path(target) if target is not None else self.directory
        self.option = option
        self.command = command
        self.stale = None
        self.held = False
        self._fd = None

    @staticmethod
    def _record(fd) -> dict | None:
        try:
            data = json.loads(os.pread(fd, 1 << 16, 0).decode() or "null")
        except (OSError, ValueError, UnicodeDecodeError):
            return {"command": "unknown (unreadable lock file)"}
        return data if isinstance(data, dict) else (None if data is None else
                                                     {"command": "unknown (unreadable lock file)"})

    def owner(self) -> dict | None:
        """The record in the lock file (the owner if it is held), or None if it is empty."""
        if self._fd is not None:
            return self._record(self._fd)
        try:
            fd = os.open(self.path, os.O_RDONLY)
        except OSError:
            return None
        try:
            return self._record(fd)
        finally:
            os.close(fd)

    def acquire(self) -> "DirectoryLock":
        import fcntl
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except IsADirectoryError:
            raise OutputError(f"{self.path} is a directory; refdem keeps its lock file there "
                              "(remove the directory)") from None
        except OSError as exc:
            raise OutputError(f"{self.path}: cannot create the lock file "
                              f"({exc.strerror or type(exc).__name__})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            owner = self._record(fd) or {}
            os.close(fd)
            raise DirectoryInUse(
                f"{self.target} is in use by another refdem process ({owner.get('command')}, "
                f"pid {owner.get('pid')} on {owner.get('host')}, since {owner.get('started')}); "
                f"use another {self.option}, or wait for it to finish") from None
        self._fd = fd
        self.stale = self._record(fd)        # a record no process holds any more
        me = {"pid": os.getpid(), "host": socket.gethostname(), "command": self.command,
              "started": time.strftime("%Y-%m-%d %H:%M:%S")}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(me).encode(), 0)
        os.fsync(fd)
        self.held = True
        return self

    def release(self):
        if self.held and self._fd is not None:
            import fcntl
            with contextlib.suppress(OSError):
                os.ftruncate(self._fd, 0)
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            with contextlib.suppress(OSError):
                os.close(self._fd)
        self._fd = None
        self.held = False

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
        return False
