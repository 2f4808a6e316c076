"""The one exception type users see: a message that names the file and field at fault."""

from __future__ import annotations


class CpgtoolError(Exception):
    """A user-facing error. ``str(err)`` is a single line: ``file: field: message``."""

    def __init__(self, message: str, *, file: str | None = None, field: str | None = None):
        self.message = message
        self.file = None if file is None else str(file)
        self.field = field
        super().__init__(self.one_line())

    def one_line(self) -> str:
        parts = [p for p in (self.file, self.field) if p]
        text = " ".join(self.message.split())
        return ": ".join([*parts, text])

    def located(self, *, file: str | None = None, field: str | None = None) -> CpgtoolError:
        """The same error with the file (and a field prefix) filled in where missing."""
        new_field = self.field
        if field:
            new_field = f"{field}.{self.field}" if self.field else field
        return CpgtoolError(self.message, file=self.file or file, field=new_field)
