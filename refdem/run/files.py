"""What refdem promises about the files it writes (docs/files.md).

* :func:`atomic_write`: every file refdem writes goes to a unique temporary
  name in its target directory (``.<name>.<random>.tmp``) and is renamed onto
  its name when complete, so a reader sees the old file or the new one, never
  half of one, and two writers of one file never share a temporary name.
* :func:`check_output_dir` and :func:`check_output_file`: before any
  simulation starts, a command checks that it can write every location it
  will write (the directory exists or can be made and takes a file; no file
  name is taken by a directory), so a run never computes for an hour and then
  dies on a read-only directory.
* :class:`DirectoryLock`: a directory written by one ``refdem run``,
  ``refdem sweep`` or ``refdem figure`` is locked (``.refdem.lock`` holding
  the owner's pid, host and command); a second writer is refused with a
  message naming the owner; a lock whose owner process is gone (on this host)
  is stale and taken over.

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
    temporary file is removed and ``path`` is left as it was. Returns ``path``."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path} is a directory; refdem must write a file there")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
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


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True   # exists, owned by someone else
    return True


class DirectoryLock:
    """Exclusive use of a directory by one refdem process (a context manager).

    ``DirectoryLock(directory, command)`` creates ``directory/.refdem.lock``
    (atomically, O_EXCL) holding {"pid", "host", "command", "started"}. If it
    exists: a lock of this host whose process is gone is stale and is taken
    over (``stale`` then holds the old owner); otherwise :class:`DirectoryInUse`
    is raised, naming the owner. The lock is removed on exit (only if still ours).
    """

    def __init__(self, directory, command: str):
        self.directory = Path(directory)
        self.path = self.directory / LOCK_NAME
        self.command = command
        self.stale = None
        self.held = False

    def owner(self) -> dict | None:
        """The lock file's content, or None if there is none (or it cannot be read)."""
        try:
            return json.loads(self.path.read_text())
        except (OSError, ValueError):
            return None

    def acquire(self) -> "DirectoryLock":
        me = {"pid": os.getpid(), "host": socket.gethostname(), "command": self.command,
              "started": time.strftime("%Y-%m-%d %H:%M:%S")}
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                owner = self.owner()
                if owner is None:
                    # being written this instant, or garbage: look again, then treat as stale
                    time.sleep(0.1)
                    owner = self.owner() or {"pid": None, "host": socket.gethostname(),
                                             "command": "unknown (unreadable lock file)"}
                pid = owner.get("pid")
                same_host = owner.get("host") == socket.gethostname()
                if same_host and (not isinstance(pid, int) or not _alive(pid)):
                    self.stale = owner
                    with contextlib.suppress(FileNotFoundError):
                        os.unlink(self.path)
                    continue
                raise DirectoryInUse(
                    f"{self.directory} is in use by another refdem process ({owner.get('command')}, "
                    f"pid {pid} on {owner.get('host')}, since {owner.get('started')}); use another "
                    f"--out, or wait for it to finish (if that process is gone, delete "
                    f"{self.path})") from None
            with os.fdopen(fd, "w") as fh:
                json.dump(me, fh)
            self.held = True
            return self
        raise DirectoryInUse(f"{self.directory}: could not take the lock {self.path}")

    def release(self):
        if self.held:
            owner = self.owner()
            if owner is not None and owner.get("pid") == os.getpid():
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(self.path)
            self.held = False

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
        return False
