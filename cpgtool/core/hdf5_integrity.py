"""Whole-file integrity of the HDF5 files cpgtool writes (motion libraries, run files).

Each file is written with a 512-byte HDF5 user block in front of the HDF5 data; after the file
is closed the block receives ``cpgtool-sha256:<hex>``, the SHA-256 of everything after the
block. A reader checks it *before* HDF5 parses anything, so a bit flip or a truncation is
reported in one line instead of reaching the HDF5 library (which can crash the process on a
damaged file rather than raise)."""

from __future__ import annotations

import hashlib
from pathlib import Path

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
        raise CpgtoolError("not an HDF5 file written by cpgtool (or its header is damaged)",
                           file=str(path))
    stored = head[len(_MAGIC):len(_MAGIC) + 64].decode("ascii", "replace")
    if len(head) < USERBLOCK_SIZE or stored != _digest_after_block(path):
        raise CpgtoolError("damaged: its contents do not match the SHA-256 written with it "
                           "(a changed byte or a cut-off file)", file=str(path))
    return True
