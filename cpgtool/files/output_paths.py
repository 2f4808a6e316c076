"""Where outputs go: one policy for every command, checked before any work starts; outputs
written so they appear together or not at all, one writer per target, nothing left behind.

The policy (``docs/outputs.md``):

* an output **folder** is new, empty, or one cpgtool made (it holds the marker
  :data:`MARKER`); any other folder, and always the filesystem root and the system folders
  (:data:`SYSTEM_FOLDERS`), is refused in one line; :func:`forced_outputs` (``--force``)
  allows a foreign folder, never a system one;
* an output **file** may replace a regular file; a symbolic link, a device, a FIFO, a socket
  or a folder at its path is refused, and so is a file directly in a system folder;
* a command's output set is replaced whole: :func:`staged_folder` writes into a hidden
  staging folder beside the target and moves it into place; with ``replace="all"`` (a new
  run) every file of the folder's earlier sets goes, with ``replace="own"`` (a report into its
  run folder) the files of this command's earlier set go, the others stay;
* the lock of a target (``.NAME.lock`` beside it) is removed when released; staging folders
  and temporary files a killed writer left are removed the next time the lock is taken.
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import fcntl
import json
import os
import shutil
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

from cpgtool.core.errors import CpgtoolError
from cpgtool.files.atomic_files import storage_error, user_mode
from cpgtool.files.input_files import file_kind

#: The file that marks a folder as cpgtool's output, with what each command wrote into it.
MARKER = ".cpgtool-output.json"
#: Folders no output goes into (nor is replaced), whatever ``--force`` says.
SYSTEM_FOLDERS = (
    "/",
    "/bin",
    "/boot",
    "/dev",
    "/etc",
    "/lib",
    "/lib32",
    "/lib64",
    "/libx32",
    "/proc",
    "/run",
    "/sbin",
    "/sys",
    "/usr",
    "/var",
)
_FORCED: contextvars.ContextVar[bool] = contextvars.ContextVar("forced_outputs", default=False)


@contextlib.contextmanager
def forced_outputs(force: bool = True) -> Iterator[None]:
    """Within the block, a foreign (non-empty, not cpgtool-made) output folder is accepted:
    the files written replace theirs one by one, the rest are left as they are."""
    token = _FORCED.set(force)
    try:
        yield
    finally:
        _FORCED.reset(token)


def _name_max(folder: Path) -> int:
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def _absolute(path: str | os.PathLike) -> Path:
    text = os.fspath(path)
    if not str(text).strip():
        raise CpgtoolError("an output path cannot be empty", file=repr(str(text)))
    return Path(os.path.abspath(text))


def _system(path: Path) -> bool:
    real = Path(os.path.realpath(path))
    return any(str(p) in SYSTEM_FOLDERS for p in {path, real}) or any(
        str(p).startswith(("/proc/", "/sys/", "/dev/")) for p in {path, real}
    )


def _check_parents(path: Path) -> None:
    """Every existing ancestor of ``path`` is a folder, the nearest is writable, no name is
    longer than the file system allows."""
    limit = _name_max(Path(path.anchor))
    for part in path.parts:
        if len(os.fsencode(part)) > limit:
            raise CpgtoolError(f"a name is longer than {limit} bytes", file=str(path))
    ancestor = path.parent
    while not os.path.lexists(ancestor):
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise CpgtoolError(f"{ancestor} is a file, not a folder", file=str(path))
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise CpgtoolError(f"cannot write in {ancestor} (permission denied)", file=str(path))


#: Files that make a folder without the marker one an earlier cpgtool wrote (a run folder,
#: a sweep): accepted as cpgtool's, with no recorded sets. Each is recognised by its own
#: structure: provenance.json and closed_loop.json name cpgtool in their software versions;
#: a sweep journal's first line is one of its rows (``cpgtool.runs.sweep_journal``).
LEGACY_OUTPUTS = ("provenance.json", "runs.partial.jsonl", "closed_loop.json")
#: keys every row of a sweep journal has
JOURNAL_ROW_KEYS = ("run", "key", "finite")


def _is_journal_row(line: bytes) -> bool:
    try:
        row = json.loads(line)
    except (ValueError, RecursionError):
        return False
    return isinstance(row, dict) and all(k in row for k in JOURNAL_ROW_KEYS)


def _legacy(folder: Path) -> bool:
    for name in LEGACY_OUTPUTS:
        try:
            st = os.lstat(folder / name)
            if not stat.S_ISREG(st.st_mode) or st.st_size >= 2**26:
                continue
            with open(folder / name, "rb") as fh:
                head = fh.read(1 << 20)
        except OSError:
            continue
        if name.endswith(".jsonl"):
            if _is_journal_row(head.split(b"\n", 1)[0]):
                return True
        elif b"cpgtool" in head:
            return True
    return False


def read_marker(folder: Path) -> dict | None:
    """The marker of a cpgtool output folder ({"sets": {command: [files]}}), or None."""
    marker = folder / MARKER
    try:
        st = os.lstat(marker)
        if not stat.S_ISREG(st.st_mode) or st.st_size > 2**20:
            return None
        data = json.loads(marker.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {"format": "cpgtool.output", "sets": {}} if _legacy(folder) else None
    if (
        not isinstance(data, dict)
        or data.get("format") != "cpgtool.output"
        or not isinstance(data.get("sets"), dict)
    ):
        return None
    return data


def check_output_folder(path: str | os.PathLike, replacing: str | None = None) -> Path:
    """``path`` can receive a command's output folder (see the module docstring); raise a
    located error otherwise. ``replacing``: the command whose new set will replace the
    folder whole (``staged_folder(..., replace="all")``); a folder of a sweep or
    ``reproduce`` is then refused now, before any work, not when the set is installed."""
    path = _absolute(path)
    _check_parents(path)
    if _system(path) or _system(path.parent):
        raise CpgtoolError(
            "is the filesystem root, a system folder or directly in one: give a folder of your own",
            file=str(path),
        )
    if not os.path.lexists(path):
        return path
    st = os.lstat(path)
    if not stat.S_ISDIR(st.st_mode):
        raise CpgtoolError(f"exists and is {file_kind(st.st_mode)}, not a folder", file=str(path))
    if not os.access(path, os.W_OK | os.X_OK):
        raise CpgtoolError("cannot write in this folder (permission denied)", file=str(path))
    entries = [e for e in os.listdir(path)]
    if entries and read_marker(path) is None and not _FORCED.get():
        raise CpgtoolError(
            f"exists, holds {len(entries)} entries and was not made by "
            "cpgtool: give a new or empty folder (or --force to write into it)",
            file=str(path),
        )
    if replacing is not None and entries:
        _refuse_claimed(path, read_marker(path), replacing)
    return path


def _refuse_claimed(target: Path, marker: dict | None, command: str) -> None:
    claimed = sorted(set((marker or {}).get("sets", {})) & CLAIMING_COMMANDS)
    if claimed:
        raise CpgtoolError(
            f"holds the results of cpgtool {', '.join(claimed)}, which a new "
            f"{command} set would replace whole: give another folder",
            file=str(target),
        )


def check_output_file(path: str | os.PathLike) -> Path:
    """``path`` can be written as a file: nothing there, or a regular file (replaced)."""
    path = _absolute(path)
    _check_parents(path)
    if _system(path.parent) or _system(path):
        raise CpgtoolError(
            "is in the filesystem root or a system folder: give a path of your own", file=str(path)
        )
    if os.path.lexists(path):
        mode = os.lstat(path).st_mode
        if stat.S_ISDIR(mode):
            raise CpgtoolError("is a folder: give a file name", file=str(path))
        if not stat.S_ISREG(mode):
            raise CpgtoolError(
                f"exists and is {file_kind(mode)}: cpgtool replaces only regular files",
                file=str(path),
            )
    return path


@contextlib.contextmanager
def output_lock(target: str | os.PathLike) -> Iterator[None]:
    """Hold the lock of the output ``target`` (a hidden ``.NAME.lock`` beside it, removed on
    release); a second writer fails at once with a located error instead of mixing its files
    in. Taking the lock removes what a killed writer of ``target`` left."""
    target = _absolute(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    lock_path = target.parent / f".{target.name}.lock"
    while True:
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            os.close(fd)
            if err.errno in (errno.EAGAIN, errno.EACCES):
                raise CpgtoolError(
                    "another cpgtool process is writing here", file=str(target)
                ) from None
            raise
        try:  # the file may have been removed by its last holder
            same = os.fstat(fd).st_ino == os.stat(lock_path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        for stale in target.parent.glob(f".{target.name}.staging-*"):
            shutil.rmtree(stale, ignore_errors=True)
        for stale in target.parent.glob(f".{target.name}.replaced-*"):
            shutil.rmtree(stale, ignore_errors=True)
        for stale in target.parent.glob(f".{target.name}.*.part"):
            stale.unlink(missing_ok=True)  # a temporary file of a killed writer
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock_path)
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def _write_marker(folder: Path, sets: dict) -> None:
    marker = folder / MARKER
    tmp = folder / f".{MARKER}.part"
    tmp.write_text(
        json.dumps({"format": "cpgtool.output", "sets": sets}, indent=1, sort_keys=True) + "\n",
        encoding="utf-8",
    )
    os.replace(tmp, marker)


@contextlib.contextmanager
def staged_folder(
    target: str | os.PathLike, command: str = "cpgtool", *, replace: str = "all"
) -> Iterator[Path]:
    """Yield a staging folder for the outputs of ``command`` into ``target``; on success move
    them into place. ``replace="all"``: a cpgtool folder is replaced whole by the new set (a
    new run); ``"own"``: only this command's earlier set is replaced, other sets stay (a report
    into its run folder). A foreign folder accepted by :func:`forced_outputs` keeps its other
    files. On failure or Ctrl-C nothing of the staging folder is left and ``target`` is as it
    was."""
    if replace not in ("all", "own"):
        raise ValueError(replace)
    target = check_output_folder(target, command if replace == "all" else None)
    with output_lock(target):
        try:
            stage = Path(tempfile.mkdtemp(prefix=f".{target.name}.staging-", dir=target.parent))
            user_mode(stage, 0o777)  # the folder it becomes: as the user's umask makes it
        except OSError as err:
            raise (storage_error(err, target) or err) from None
        try:
            yield stage
            _install(stage, target, command, replace)
        except (OSError, RuntimeError) as err:  # a full disk while writing the set
            located = storage_error(err, target)
            if located is None:
                raise
            raise located from None
        except CpgtoolError as err:  # named by its place in the target
            if err.file and err.file.startswith(str(stage)):
                raise CpgtoolError(
                    err.message, file=str(target) + err.file[len(str(stage)) :], field=err.field
                ) from None
            raise
        finally:
            shutil.rmtree(stage, ignore_errors=True)


#: Commands whose folder gathers many outputs over time: never replaced whole by another set.
CLAIMING_COMMANDS = {"reproduce", "sweep"}


def _install(stage: Path, target: Path, command: str, replace: str) -> None:
    """Move a finished staging folder's set into ``target`` (see :func:`staged_folder`)."""
    files = sorted(str(p.relative_to(stage)) for p in stage.rglob("*") if p.is_file())
    marker = read_marker(target) if target.exists() else None
    if replace == "all":  # checked up front too; the folder may have changed since
        _refuse_claimed(target, marker, command)
    if not target.exists() or (marker is not None and replace == "all"):
        _write_marker(stage, {command: files})
        if not target.exists():
            os.replace(stage, target)
            return
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.replaced-", dir=target.parent))
        os.replace(target, old / "folder")
        try:
            os.replace(stage, target)
        except OSError:
            os.replace(old / "folder", target)  # the earlier set back in place
            raise
        finally:
            shutil.rmtree(old, ignore_errors=True)
        return
    sets = dict((marker or {}).get("sets", {}))
    for rel in sets.get(command, []):
        if rel not in files and isinstance(rel, str) and ".." not in Path(rel).parts:
            with contextlib.suppress(OSError):
                (target / rel).unlink()
    for rel in files:
        dest = target / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(stage / rel, dest)
    sets[command] = files
    _write_marker(target, sets)


def claim_folder(path: str | os.PathLike, command: str) -> Path:
    """Create (or keep) the output folder ``path`` of a command that writes into it over
    time (a sweep, ``reproduce``'s results folder), marked as cpgtool's; checked like any
    output folder first."""
    path = check_output_folder(path)
    created = not os.path.lexists(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        marker = read_marker(path)
        sets = dict((marker or {}).get("sets", {}))
        if command not in sets:
            sets[command] = []
            _write_marker(path, sets)
    except OSError as err:  # a full disk: no half-made folder stays
        with contextlib.suppress(OSError):
            (path / f".{MARKER}.part").unlink(missing_ok=True)
            if created:
                path.rmdir()
        raise (storage_error(err, path) or err) from None
    return path


def moved(paths: list[Path], stage: Path, target: Path) -> list[Path]:
    """Where ``paths`` written under ``stage`` are once :func:`staged_folder` has moved them."""
    return [Path(target) / Path(p).relative_to(stage) for p in paths]
