"""The one rule for names (motions, joints, libraries) and the one escaper for generated C.

A name read from any file (a recipe, a URDF, a joint_limits.yaml, a library, a schedule) is
checked here before it is used (``docs/library_format.md#names``):

* a string of 1 to :data:`MAX_NAME_LENGTH` characters, in Unicode normal form NFC;
* no control, format, surrogate, private-use or unassigned character (categories Cc, Cf,
  Cs, Co, Cn), no line or paragraph separator, no whitespace other than the plain space, and
  no space at either end;
* a motion or library name, which becomes an HDF5 group name, also has no ``/`` and is not
  ``.`` or ``..``;
* names of one kind in one file are distinct, also after NFKC and case folding (``Walk`` and
  ``walk``, or a full-width ``ｗａｌｋ``, are one name to a reader and on some file systems).

Names may still hold quotes, backslashes and any printable character: everything that writes
them into code (the C export) goes through :func:`c_string_literal` or
:func:`c_comment_text`, which let only ``[A-Za-z0-9_ .,:;=+/-]`` through as they are.
"""

from __future__ import annotations

import unicodedata
from collections.abc import Iterable

from cpgtool.core.errors import CpgtoolError

MAX_NAME_LENGTH = 128
_BANNED_CATEGORIES = {"Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"}
_C_SAFE = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_ .,:;=+/-")


def name_problem(name: object, *, group: bool = False) -> str | None:
    """Why ``name`` is not a valid name (None if it is). ``group``: it becomes an HDF5
    group name (motions, libraries)."""
    if not isinstance(name, str):
        return f"expected a string, got {type(name).__name__}"
    if not name:
        return "a name cannot be empty"
    if len(name) > MAX_NAME_LENGTH:
        return f"a name has at most {MAX_NAME_LENGTH} characters (got {len(name)})"
    for i, ch in enumerate(name):
        if unicodedata.category(ch) in _BANNED_CATEGORIES or (ch.isspace() and ch != " "):
            return f"character {i} of {name!r} (U+{ord(ch):04X}) is not allowed in a name"
    if name != name.strip():
        return f"{name!r} starts or ends with a space"
    if unicodedata.normalize("NFC", name) != name:
        return f"{name!r} is not in Unicode normal form NFC"
    if group and ("/" in name or name in (".", "..")):
        return f"{name!r}: a motion or library name has no '/' and is not '.' or '..'"
    return None


def check_name(
    name: object, *, group: bool = False, file: str | None = None, field: str | None = None
) -> str:
    """``name`` if valid, else a located :class:`CpgtoolError`."""
    problem = name_problem(name, group=group)
    if problem:
        raise CpgtoolError(problem, file=file, field=field)
    return name  # type: ignore[return-value]


def name_key(name: str) -> str:
    """What two names must not share: NFKC, case-folded."""
    return unicodedata.normalize("NFKC", name).casefold()


def check_names(
    names: Iterable[object],
    *,
    what: str,
    group: bool = False,
    file: str | None = None,
    field: str | None = None,
) -> list[str]:
    """Every name valid and no two alike (see :func:`name_key`); raises located."""
    seen: dict[str, str] = {}
    out = []
    for name in names:
        check_name(name, group=group, file=file, field=field)
        key = name_key(name)  # type: ignore[arg-type]
        if key in seen:
            same = "twice" if seen[key] == name else f"twice ({seen[key]!r} and {name!r})"
            raise CpgtoolError(f"{what} {name!r} appears {same}", file=file, field=field)
        seen[key] = name  # type: ignore[assignment]
        out.append(name)
    return out  # type: ignore[return-value]


def _escaped(text: str) -> str:
    out = []
    for byte in text.encode("utf-8"):
        ch = chr(byte)
        out.append(ch if ch in _C_SAFE else f"\\{byte:03o}")
    return "".join(out)


def c_string_literal(text: str) -> str:
    """``text`` as a C string literal: its UTF-8 bytes, every byte outside the safe set as
    a three-digit octal escape (so no quote, backslash, newline, ``??`` trigraph or ``*/``
    of the text reaches the code)."""
    return f'"{_escaped(text)}"'


def c_comment_text(text: str) -> str:
    """``text`` safe inside a C comment (``/* ... */`` or ``//``): the same escaping as
    :func:`c_string_literal`, without the quotes."""
    return _escaped(text)


def yaml_string(text: str) -> str:
    """``text`` as a YAML double-quoted scalar, so names such as ``yes``, ``j: 2`` or ``#3``
    stay strings: quote and backslash escaped, every character YAML does not print (C0, DEL,
    C1, surrogates, U+FFFE/U+FFFF) as ``\\uXXXX``, the rest (non-ASCII included) as it is."""
    out = []
    for ch in text:
        code = ord(ch)
        if ch in '"\\':
            out.append("\\" + ch)
        elif (
            code < 0x20
            or 0x7F <= code <= 0x9F
            or 0xD800 <= code <= 0xDFFF
            or code in (0xFFFE, 0xFFFF)
        ):
            out.append(f"\\u{code:04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'
