"""All-or-nothing file writes: a crash leaves the old file or the new one, never half of one."""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from pathlib import Path


def atomic_write(path: str | Path, data: bytes | str) -> None:
    """Write `data` to `path` through a uniquely named temp file in the same folder (so the rename
    stays on one file system), flushed to disk before it replaces `path`; removed if anything fails."""
    path = Path(path)
    try:
        mode = stat.S_IMODE(path.stat().st_mode)  # a replaced file keeps its mode
    except FileNotFoundError:
        mode = 0o666 & ~_umask()  # as open() would create it (mkstemp's is 0600)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)  # the rename itself


def fsync_tree(path: str | Path) -> None:
    """Flush every file and folder under `path`, and the folder holding it, to disk: for trees that
    another library wrote and renamed into place without doing so (orbax's checkpoints), so that they
    survive a power loss as well as a killed process."""
    path = Path(path)
    for folder, _, files in os.walk(path):
        for name in files:
            fd = os.open(os.path.join(folder, name), os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        fsync_dir(folder)
    fsync_dir(path.parent)


def fsync_dir(path: str | Path) -> None:
    """Flush a folder's entries (files created, renamed or deleted in it) to disk."""
    with contextlib.suppress(OSError):  # POSIX; folders cannot be opened everywhere (Windows)
        dir_fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)


def _umask() -> int:
    # os.umask can only read it by setting it, which would race with other threads creating files
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    return 0o022
