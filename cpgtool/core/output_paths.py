"""Where outputs go: checked before any work starts, written so they appear together or not at
all, one writer per folder.

:func:`check_output_folder` and :func:`check_output_file` refuse, in one line, a path that
cannot receive the output (a file where a folder goes, a folder where a file goes, a name too
long, a parent that is a file, no write permission). :func:`staged_folder` is how a run is
written: into a hidden staging folder beside the target, under a lock on the target, then moved
into place (renamed as a whole where the target does not exist yet, file by file otherwise);
staging folders left by a killed process are removed the next time the lock is taken.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from cpgtool.core.errors import CpgtoolError


def _name_max(folder: Path) -> int:
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def _check_parents(path: Path) -> None:
    """Every existing ancestor of ``path`` is a folder, the nearest is writable, no name is
    longer than the file system allows."""
    path = Path(os.path.abspath(path))
    limit = _name_max(Path(path.anchor))
    for part in path.parts:
        if len(os.fsencode(part)) > limit:
            raise CpgtoolError(f"a name is longer than {limit} bytes", file=str(path))
    ancestor = path.parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise CpgtoolError(f"{ancestor} is a file, not a folder", file=str(path))
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise CpgtoolError(f"cannot write in {ancestor} (permission denied)", file=str(path))


def check_output_folder(path: str | os.PathLike) -> Path:
    """``path`` can be (or already is) an output folder; raise a located error otherwise."""
    path = Path(path)
    _check_parents(path)
    if path.exists() and not path.is_dir():
        raise CpgtoolError("exists and is not a folder", file=str(path))
    if path.is_dir() and not os.access(path, os.W_OK | os.X_OK):
        raise CpgtoolError("cannot write in this folder (permission denied)", file=str(path))
    return path


def check_output_file(path: str | os.PathLike) -> Path:
    """``path`` can be written as a file; raise a located error otherwise."""
    path = Path(path)
    _check_parents(path)
    if path.is_dir():
        raise CpgtoolError("is a folder: give a file name", file=str(path))
    return path


@contextlib.contextmanager
def output_lock(target: str | os.PathLike) -> Iterator[None]:
    """Hold the lock of the output ``target`` (a hidden ``.NAME.lock`` beside it); a second
    writer fails at once with a located error instead of mixing its files in. Taking the lock
    removes what a killed writer of ``target`` left: staging folders and temporary files."""
    target = Path(os.path.abspath(target))
    target.parent.mkdir(parents=True, exist_ok=True)
    lock_path = target.parent / f".{target.name}.lock"
    with open(lock_path, "a+") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            if err.errno in (errno.EAGAIN, errno.EACCES):
                raise CpgtoolError("another cpgtool process is writing here",
                                   file=str(target)) from None
            raise
        try:
            for stale in target.parent.glob(f".{target.name}.staging-*"):
                shutil.rmtree(stale, ignore_errors=True)
            for stale in target.parent.glob(f".{target.name}.*.part"):
                stale.unlink(missing_ok=True)      # a temporary file of a killed writer
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


@contextlib.contextmanager
def staged_folder(target: str | os.PathLike) -> Iterator[Path]:
    """Yield a staging folder for the outputs of ``target``; on success move them into place:
    the whole folder in one rename where ``target`` does not exist yet, else each file replaced
    atomically (other files in ``target`` are left alone). On failure or Ctrl-C nothing of the
    staging folder is left and ``target`` is as it was."""
    target = check_output_folder(target)
    with output_lock(target):
        stage = Path(tempfile.mkdtemp(prefix=f".{target.name}.staging-", dir=target.parent))
        try:
            yield stage
            if not target.exists():
                os.replace(stage, target)
            else:
                for item in sorted(stage.rglob("*")):
                    dest = target / item.relative_to(stage)
                    if item.is_dir():
                        dest.mkdir(parents=True, exist_ok=True)
                    else:
                        os.replace(item, dest)
        finally:
            shutil.rmtree(stage, ignore_errors=True)


def moved(paths: list[Path], stage: Path, target: Path) -> list[Path]:
    """Where ``paths`` written under ``stage`` are once :func:`staged_folder` has moved them."""
    return [Path(target) / Path(p).relative_to(stage) for p in paths]
