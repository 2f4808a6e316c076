"""Whole-file integrity of the HDF5 files cpgtool writes (motion libraries, run files).

Each file is written with a 512-byte HDF5 user block in front of the HDF5 data; after the file
is closed the block receives ``cpgtool-sha256:<hex>``, the SHA-256 of everything after the
block. A reader checks it *before* HDF5 parses anything, so a bit flip or a truncation is
reported in one line instead of reaching the HDF5 library (which can crash the process on a
damaged file rather than raise)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from cpgtool.core.errors import CpgtoolError

#: Size of the user block (the smallest HDF5 allows).
USERBLOCK_SIZE = 512
_MAGIC = b"cpgtool-sha256:"
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _digest_after_block(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        fh.seek(USERBLOCK_SIZE)
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def seal(path: str | Path) -> None:
    """Write the digest of ``path``'s HDF5 data into its user block (the file must have been
    created with ``userblock_size=USERBLOCK_SIZE`` and be closed)."""
    path = Path(path)
    block = (_MAGIC + _digest_after_block(path).encode()).ljust(USERBLOCK_SIZE, b"\0")
    with open(path, "r+b") as fh:
        fh.write(block)


def sealed_hdf5_bytes(fill, **file_options) -> bytes:
    """A whole HDF5 file built in memory by ``fill(h5)``, with its seal: the bytes to write.
    Building in memory means a full disk or a kill can only interrupt a plain write of these
    bytes (refused in one line, the target untouched), never the HDF5 library mid-file,
    which can crash the process when its writes fail."""
    import io

    import h5py

    buffer = io.BytesIO()
    with h5py.File(buffer, "w", userblock_size=USERBLOCK_SIZE, **file_options) as h5:
        fill(h5)
    data = bytearray(buffer.getvalue())
    digest = hashlib.sha256(bytes(data[USERBLOCK_SIZE:])).hexdigest()
    data[:USERBLOCK_SIZE] = (_MAGIC + digest.encode()).ljust(USERBLOCK_SIZE, b"\0")
    return bytes(data)


def verify(path: str | Path) -> bool:
    """Check ``path`` against the digest in its user block. True when sealed and intact; False
    for a file with no cpgtool block (written by something else: the caller decides); raises a
    located :class:`CpgtoolError` when the digest does not match or the file is cut short."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(USERBLOCK_SIZE)
    except OSError as err:
        raise CpgtoolError(f"cannot read ({err.strerror or err})", file=str(path)) from None
    if not head.startswith(_MAGIC):
        if head.startswith(HDF5_SIGNATURE):
            return False
        raise CpgtoolError(
            "not an HDF5 file written by cpgtool (or its header is damaged)", file=str(path)
        )
    stored = head[len(_MAGIC) : len(_MAGIC) + 64].decode("ascii", "replace")
    if len(head) < USERBLOCK_SIZE or stored != _digest_after_block(path):
        raise CpgtoolError(
            "damaged: its contents do not match the SHA-256 written with it "
            "(a changed byte or a cut-off file)",
            file=str(path),
        )
    return True


# -- per-object digests: what still catches damage in a file whose seal was taken off -------
ATTRS_DIGEST = "attrs_sha256"


def dataset_digest(data: np.ndarray) -> str:
    """SHA-256 of a float64 array's little-endian bytes, in C order, with its shape."""
    arr = np.ascontiguousarray(data, dtype="<f8")
    return hashlib.sha256(repr(arr.shape).encode() + arr.tobytes()).hexdigest()


def strings_digest(values) -> str:
    """SHA-256 of a list of strings (JSON, as written)."""
    text = json.dumps(
        [v.decode() if isinstance(v, bytes) else str(v) for v in values], separators=(",", ":")
    )
    return hashlib.sha256(text.encode()).hexdigest()


def _attr_repr(value) -> str:
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif isinstance(value, np.generic):
        value = value.item()
    return f"{type(value).__name__}:{value!r}"


def attrs_digest(obj) -> str:
    """SHA-256 of an HDF5 object's attributes (names, types and values, sorted by name),
    its own digest attribute left out."""
    h = hashlib.sha256()
    for key in sorted(k for k in obj.attrs if k != ATTRS_DIGEST):
        h.update(f"{key}={_attr_repr(obj.attrs[key])}\n".encode())
    return h.hexdigest()


def stamp_attributes(h5) -> None:
    """Give the file, every group and every dataset its attributes' digest."""

    def stamp(obj):
        obj.attrs[ATTRS_DIGEST] = attrs_digest(obj)
        if hasattr(obj, "keys"):
            for key in obj:
                stamp(obj[key])

    stamp(h5)


def _schema_entry(schema: dict, path: str):
    parts = [p for p in path.split("/") if p]
    best, best_score = None, -1
    for pattern, entry in schema.items():
        pat = [p for p in pattern.split("/") if p]
        if len(pat) == len(parts) and all(a in ("*", b) for a, b in zip(pat, parts, strict=True)):
            score = sum(a != "*" for a in pat)
            if score > best_score:
                best, best_score = entry, score
    return best


def check_structure(h5, schema: dict, *, sealed: bool) -> None:
    """Walk every object of an open file: each must be in ``schema`` (path pattern ->
    (attribute names, member names or None for a dataset), ``*`` any one name), reached by a
    hard link, readable whole, its attributes' and (datasets) its data's digests matching
    where stored; in a file without a seal (``sealed`` False) every digest is required. In a
    sealed file (its whole-file digest already checked) only the layout is walked: the seal
    vouches for every byte, and a load stays fast. The first fault raises a
    :class:`CpgtoolError` located at the object (no file)."""
    import h5py

    def fault(message, where):
        raise CpgtoolError(message, field=where)

    def walk(obj, where):
        entry = _schema_entry(schema, where)
        if entry is None:
            fault("not part of the format (unknown group or dataset)", where)
        attr_names, members = entry
        try:
            keys = list(obj.attrs)
            if not sealed:
                for key in keys:
                    obj.attrs[key]  # every attribute readable
        except (OSError, RuntimeError, KeyError, ValueError, TypeError) as err:
            fault(f"attributes cannot be read ({' '.join(str(err).split())})", where)
        extra = sorted(set(keys) - set(attr_names) - {ATTRS_DIGEST})
        if extra:
            fault(f"unknown attribute {extra[0]!r}", f"{where}@{extra[0]}")
        if sealed:
            if members is None and not isinstance(obj, h5py.Dataset):
                fault("is a group, expected a dataset", where)
            if members is None:
                return
            if not isinstance(obj, h5py.Group):
                fault("is a dataset, expected a group", where)
            for key in obj:
                walk_member(obj, key, where, members)
            return
        stored = obj.attrs.get(ATTRS_DIGEST)
        if stored is None and not sealed:
            fault(
                "has no digest of its attributes, and the file no seal: it cannot be checked", where
            )
        if stored is not None and (
            stored.decode() if isinstance(stored, bytes) else str(stored)
        ) != attrs_digest(obj):
            fault("its attributes do not match their stored SHA-256: the file is damaged", where)
        if members is None:
            if not isinstance(obj, h5py.Dataset):
                fault("is a group, expected a dataset", where)
            try:
                data = obj[()]
            except (OSError, RuntimeError, KeyError, ValueError, TypeError) as err:
                fault(f"cannot be read ({' '.join(str(err).split())})", where)
            digest = obj.attrs.get("sha256")
            if digest is None:
                if not sealed:
                    fault("has no SHA-256, and the file no seal: it cannot be checked", where)
                return
            digest = digest.decode() if isinstance(digest, bytes) else str(digest)
            actual = (
                strings_digest(np.atleast_1d(data).tolist())
                if obj.dtype.kind in "OSU"
                else dataset_digest(np.asarray(data, float))
            )
            if digest != actual:
                fault("does not match its stored SHA-256: the file is damaged", where)
            return
        if not isinstance(obj, h5py.Group):
            fault("is a dataset, expected a group", where)
        for key in obj:
            walk_member(obj, key, where, members)

    def walk_member(obj, key, where, members):
        child = f"{where.rstrip('/')}/{key}"
        link = obj.get(key, getlink=True)
        if not isinstance(link, h5py.HardLink):
            fault(f"is a {type(link).__name__}, not stored in this file", child)
        if "*" not in members and key not in members:
            fault(f"unknown member {key!r} (expected {', '.join(sorted(members))})", child)
        walk(obj[key], child)

    if not sealed:
        try:  # HDF5's own walk reads every object header
            h5.visititems(lambda name, obj: None)
        except (OSError, RuntimeError, KeyError, ValueError, TypeError) as err:
            fault(f"damaged ({' '.join(str(err).split())})", "/")
    walk(h5, "/")


def parsed_in_a_child(path: str | Path, parse) -> None:
    """Run ``parse()`` (which opens ``path`` with HDF5) in a forked child first. The HDF5
    library can crash the process on a damaged file instead of raising; where no seal vouched
    for the bytes, a crash (or any failure) of the child becomes a located error here and the
    caller never parses the file itself. A CpgtoolError of the child comes back as it was."""
    import os
    import pickle
    import signal

    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: report, then exit at once
        import faulthandler

        faulthandler.disable()  # a crash here is the parent's to report
        os.close(read_end)
        code, payload = 0, b""
        try:
            parse()
        except CpgtoolError as err:
            code, payload = 1, pickle.dumps((err.message, err.field))
        except BaseException as err:  # noqa: BLE001 - everything is reported to the parent
            code, payload = 2, " ".join(str(err).split())[:300].encode()
        with os.fdopen(write_end, "wb") as out:
            out.write(payload)
        os._exit(code)
    os.close(write_end)
    with os.fdopen(read_end, "rb") as inp:
        payload = inp.read()
    _, status = os.waitpid(pid, 0)
    if os.WIFSIGNALED(status):
        name = signal.Signals(os.WTERMSIG(status)).name
        raise CpgtoolError(
            f"damaged: the HDF5 library crashed reading it ({name}); a file "
            "without cpgtool's seal cannot be checked before HDF5 parses it",
            file=str(path),
        )
    code = os.WEXITSTATUS(status)
    if code == 1:
        message, field = pickle.loads(payload)
        raise CpgtoolError(message, file=str(path), field=field)
    if code != 0:
        raise CpgtoolError(
            f"damaged or malformed ({payload.decode('utf-8', 'replace')})", file=str(path)
        )
