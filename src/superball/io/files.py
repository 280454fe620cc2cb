"""Reading the files a user names, within bounds: regular files only, no more than a stated size.

A path that names a character device (``/dev/zero``), a FIFO or a socket would be read without end or
block forever; a file larger than a reader's limit would be read whole before anything is checked.
:func:`open_regular` opens without blocking, refuses anything but a regular file and a file over the
limit, each with a one-line :class:`~superball.errors.UserError` naming the file and what it was.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import BinaryIO

from superball.errors import UserError

_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
)


class UnreadableFile(UserError):
    """A file that cannot be read as asked; ``reason`` says why, without the path."""

    def __init__(self, path: Path, reason: str):
        self.path, self.reason = path, reason
        super().__init__(f"{path}: {reason}")


def _size_text(n: int) -> str:
    return f"{n / 1e6:.1f} MB" if n >= 1e6 else f"{n} bytes"


def open_regular(path: str | Path, what: str, limit: int) -> BinaryIO:
    """``path`` opened for binary reading; a :class:`UserError` when it does not exist, cannot be read, is not
    a regular file (a device, FIFO, socket or folder), or holds more than ``limit`` bytes.

    Args:
        what: what the file should be, for the message (e.g. ``"robot file"``).
        limit: the most bytes the reader accepts.
    """
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))  # a FIFO opens at once instead of waiting
    except FileNotFoundError:
        raise UnreadableFile(path, f"no such {what}") from None
    except IsADirectoryError:
        raise UnreadableFile(path, f"is a folder, not a {what}") from None
    except OSError as e:
        raise UnreadableFile(path, f"cannot read the {what}: {e.strerror or e}") from None
    try:
        st = os.fstat(fd)
        for test, kind in _KINDS:
            if test(st.st_mode):
                raise UnreadableFile(path, f"is {kind}, not a {what}; give a regular file")
        if st.st_size > limit:
            raise UnreadableFile(
                path, f"{_size_text(st.st_size)}, larger than the {_size_text(limit)} a {what} may have"
            )
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_bounded(path: str | Path, what: str, limit: int) -> bytes:
    """The bytes of the regular file ``path`` (:func:`open_regular`), refusing one that grows past ``limit``
    while it is read."""
    with open_regular(path, what, limit) as fh:
        data = fh.read(limit + 1)
    if len(data) > limit:
        raise UnreadableFile(Path(path), f"grew past the {_size_text(limit)} a {what} may have while it was read")
    return data
