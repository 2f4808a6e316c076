"""The one exception type users see: a message that names the file and field at fault."""

from __future__ import annotations

import unicodedata

#: characters never printed raw in a message: control, format, surrogate, private-use and
#: unassigned characters, line and paragraph separators
_UNPRINTED = {"Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"}


def printable(text: object) -> str:
    """``text`` with every character a terminal would not show as itself (newlines, tabs,
    escapes, bidirectional controls, ...) written as Python writes it in a string literal
    (``\\n``, ``\\x1b``, ``\\u202e``), so a name or path inside a message keeps it one line."""
    out = []
    for ch in str(text):
        if unicodedata.category(ch) in _UNPRINTED or (ch.isspace() and ch != " "):
            out.append(ch.encode("unicode_escape").decode("ascii"))
        else:
            out.append(ch)
    return "".join(out)


def one_line(text: object) -> str:
    """A free text (a message, a library's exception) on one line: its runs of whitespace
    as one space, any other unprinted character escaped (:func:`printable`)."""
    return printable(" ".join(str(text).split()))


class CpgtoolError(Exception):
    """A user-facing error. ``str(err)`` is a single line: ``file: field: message``; the file
    and field are printed with :func:`printable`, the message with :func:`one_line`."""

    def __init__(self, message: str, *, file: str | None = None, field: str | None = None):
        self.message = message
        self.file = None if file is None else str(file)
        self.field = field
        super().__init__(self.one_line())

    def one_line(self) -> str:
        parts = [printable(p) for p in (self.file, self.field) if p]
        return ": ".join([*parts, one_line(self.message)])

    def located(self, *, file: str | None = None, field: str | None = None) -> CpgtoolError:
        """The same error with the file, and ``field`` as a prefix of its field, filled in
        where it names no file yet (an error that names its file is already located: the
        prefix, a key of another file, is not its)."""
        if self.file is not None:
            return self
        new_field = self.field
        if field:
            new_field = f"{field}.{self.field}" if self.field else field
        return CpgtoolError(self.message, file=file, field=new_field)
