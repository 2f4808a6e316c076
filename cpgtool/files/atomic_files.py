"""Outputs are written to a temporary file beside the target and renamed into place, so a
reader never sees a half-written file, even if the process is killed mid-write. A write that
fails for want of room or permission (a full disk, a quota, a read-only file system) is one
located line naming the output, and leaves neither the temporary file nor a changed target."""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from cpgtool.core.errors import CpgtoolError

#: Errors of the storage rather than of cpgtool: reported as bad output (exit status 2).
STORAGE_ERRNOS = {
    errno.ENOSPC,
    errno.EDQUOT,
    errno.EFBIG,
    errno.EROFS,
    errno.EACCES,
    errno.EPERM,
    errno.EIO,
}


def storage_error(err: BaseException, target: str | os.PathLike) -> CpgtoolError | None:
    """The one-line error for a failed write of ``target`` (None if ``err`` is not one)."""
    if isinstance(err, OSError) and err.errno in STORAGE_ERRNOS:
        reason = err.strerror or os.strerror(err.errno)
    elif isinstance(err, OSError | RuntimeError) and "No space left" in str(err):
        reason = "No space left on device"
    else:
        return None
    return CpgtoolError(f"cannot write ({reason}): nothing was written", file=str(target))


def user_mode(path: str | os.PathLike, mode: int) -> None:
    """Give ``path`` the mode the user's umask gives a new file (0o666) or folder (0o777):
    the temporary files and folders outputs are staged in are made private (0o600, 0o700),
    and that mode would survive their rename into place."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, mode & ~umask)


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; on success rename it onto ``target``."""
    target = Path(target)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".part")
    except OSError as err:
        raise (storage_error(err, target) or err) from None
    os.close(fd)
    user_mode(tmp, 0o666)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp_path, target)
    except (OSError, RuntimeError) as err:
        located = storage_error(err, target)
        if located is None:
            raise
        raise located from None
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_text(target: str | os.PathLike, text: str) -> None:
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8", newline="\n")
