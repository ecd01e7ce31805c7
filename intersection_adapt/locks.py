"""One writer per output folder: a study, a run or a report holds its folder while it writes.

The lock is ``FOLDER/.writer.lock``, an OS file lock (``filelock.FileLock``, ``flock`` here)
that the kernel releases when its holder ends, however it ends (kill -9 included); beside it,
``FOLDER/.writer.json`` names the holder: host, pid, since (UTC) and the command. A second
command on a held folder stops with one line naming the holder (``UsageError``, exit 2) unless
it is told to wait (``--wait``). A holder record whose OS lock is free was left by a process
that died: the next command takes the folder over and says so in one line. Ray workers write
inside a held study folder, each task atomically; they take no lock of their own.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import socket
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from filelock import FileLock, Timeout

from intersection_adapt.atomic import write_atomic
from intersection_adapt.errors import UsageError, writable_dir

LOCK = ".writer.lock"
HOLDER = ".writer.json"


def holder(folder: Path) -> dict[str, object] | None:
    """The holder record of ``folder`` (None: none, or unreadable)."""
    try:
        record = json.loads((Path(folder) / HOLDER).read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def describe(record: dict[str, object] | None) -> str:
    """``pid 123 on host since 2026-12-21T23:59:00Z (command)``, or ``another process``."""
    if record is None:
        return "another process"
    return (
        f"pid {record.get('pid', '?')} on {record.get('host', '?')} since "
        f"{record.get('since', '?')} ({record.get('command', '?')})"
    )


@contextmanager
def folder_lock(
    folder: str | Path, command: str, wait: bool = False, what: str = "output folder"
) -> Iterator[Path]:
    """Hold ``folder`` (created if needed) for the block; yield it.

    Args:
        folder: the output folder.
        command: the command as typed, for the holder record.
        wait: block until the holder ends, instead of refusing.
        what: how an error names the folder.

    Raises:
        UsageError: another process holds the folder and ``wait`` is off.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"output {folder} exists and is not a folder")
    writable_dir(folder, what)
    lock = FileLock(folder / LOCK, timeout=-1 if wait else 0)
    try:
        lock.acquire()
    except Timeout:
        raise UsageError(
            f"{folder} is being written by {describe(holder(folder))}; wait for it to end, "
            "pass --wait, or choose another --out"
        ) from None
    try:
        if (left := holder(folder)) is not None:
            print(
                f"note: {folder} was left locked by {describe(left)}, which no longer runs; "
                "taking it over",
                file=sys.stderr,
            )
        since = dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
        record = {"host": socket.gethostname(), "pid": os.getpid(), "since": since}
        write_atomic(folder / HOLDER, json.dumps(record | {"command": command}) + "\n")
        yield folder
    finally:  # an exception ends the holder cleanly; only a killed one leaves its record
        (folder / HOLDER).unlink(missing_ok=True)
        lock.release()
