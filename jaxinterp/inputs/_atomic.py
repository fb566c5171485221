"""Atomic file writes: a file appears complete under its name, or not at all.

Every writer of the package and its command line (meshes, JSON reports, the run's manifest,
figures) writes through this module. The data goes to a new temporary file in the same folder,
named `.NAME.HEX.tmp` (`HEX` 12 random hexadecimal digits; created exclusively, so two writers
never share one), is flushed to the disk, and the temporary file is then renamed over `NAME`
(`os.replace`, atomic within one file system). A writer interrupted at any point leaves the old
file or the new one, never a truncated one; on an error the temporary file is removed. The
command line's clean-up recognises its own temporary files by this one pattern (`is_temp_of`).
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import re
import secrets
from collections.abc import Iterator

__all__ = ["atomic_path", "is_temp_of", "write_atomically"]


def is_temp_of(name: str, target: str) -> bool:
    """Whether the file name `name` is that of a temporary file of this module for `target`
    (`.TARGET.HEX.tmp`)."""
    return re.fullmatch(rf"\.{re.escape(target)}\.[0-9a-f]{{12}}\.tmp", name) is not None


def _reserve(path: pathlib.Path) -> tuple[int, pathlib.Path]:
    """A new, empty temporary file next to `path` (mode 0o666 less the umask), opened for
    writing: `(file descriptor, its path)`."""
    while True:
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), tmp
        except FileExistsError:
            continue


def _fsync(path: pathlib.Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomically(path: str | os.PathLike, data: str | bytes) -> None:
    """Write `data` (text as UTF-8 with `\\n` line ends, or bytes) to `path` atomically."""
    path = pathlib.Path(path)
    fd, tmp = _reserve(path)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode("utf-8") if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[pathlib.Path]:
    """For a writer that opens the file by name (`Figure.savefig`, Pillow, ffmpeg): yields the
    path of a new temporary file next to `path` to write (pass the format explicitly: its
    suffix is `.tmp`); when the block ends without an error, the file is flushed to the disk
    and renamed over `path`, else removed."""
    path = pathlib.Path(path)
    fd, tmp = _reserve(path)
    os.close(fd)
    try:
        yield tmp
        _fsync(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
