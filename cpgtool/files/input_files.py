"""Reading the files users give cpgtool (schedules, recipes, grids, limits files, recordings,
URDFs, libraries, run folders): regular files of bounded size only, decoded as UTF-8 and
parsed, every failure a one-line :class:`CpgtoolError` naming the file.

A file is opened without blocking (``O_NONBLOCK``), then ``fstat``-ed: a FIFO, a device, a
socket or a folder is refused before a byte is read, so nothing can hang on a pipe or run out
of memory on ``/dev/zero``; a loop of symbolic links is refused by the open. The size limits
(:data:`SIZE_LIMITS`, ``docs/schedule_format.md#input-files``) hold before anything is parsed,
and so do the nesting limits of TOML and YAML (:data:`MAX_NESTING`) and the number of nodes a
YAML file may expand to through its aliases (:data:`MAX_YAML_NODES`)."""

from __future__ import annotations

import errno
import json
import os
import re
import stat
import tomllib
from pathlib import Path
from typing import Any

from cpgtool.core.errors import CpgtoolError

MiB = 2**20
#: Largest input read, per kind (bytes).
SIZE_LIMITS = {
    "toml": 1 * MiB,
    "yaml": 1 * MiB,
    "json": 64 * MiB,
    "csv": 64 * MiB,
    "urdf": 32 * MiB,
    "hdf5": 8 * 2**30,
    # a sweep's own journal and table: up to 2,000,000 runs of about 600 bytes
    "jsonl": 4 * 2**30,
    "parquet": 4 * 2**30,
}
#: Deepest nesting of tables and lists in a TOML or YAML file.
MAX_NESTING = 32
#: Most nodes a YAML file may describe, its aliases expanded (a "billion laughs" guard).
MAX_YAML_NODES = 200_000

_KINDS = (
    (stat.S_ISLNK, "a symbolic link"),
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
    (stat.S_ISREG, "a regular file"),
)


def file_kind(mode: int) -> str:
    """What a ``stat`` mode is, in words ("a FIFO (named pipe)", "a regular file", ...)."""
    for test, what in _KINDS:
        if test(mode):
            return what
    return "not a regular file"


def _not_regular(mode: int) -> str | None:
    return None if stat.S_ISREG(mode) else file_kind(mode)


def _open_error(err: OSError, path: Path) -> CpgtoolError:
    if err.errno == errno.ENOENT:
        return CpgtoolError("no such file", file=str(path))
    if err.errno == errno.ELOOP:
        return CpgtoolError("a loop of symbolic links", file=str(path))
    if err.errno == errno.EISDIR:
        return CpgtoolError("is a folder, not a file", file=str(path))
    return CpgtoolError(f"cannot read ({err.strerror or err})", file=str(path))


def _size_error(path: Path, limit: int) -> CpgtoolError:
    size = f"{limit // 2**30} GiB" if limit >= 2**30 else f"{limit // MiB} MiB"
    return CpgtoolError(
        f"larger than {size}: not a cpgtool input file of this kind", file=str(path)
    )


def check_input_file(path: str | Path, kind: str) -> Path:
    """``path`` is a regular file (symbolic links followed) of at most the size limit of
    ``kind``; for files a native library opens itself (HDF5, URDF through pinocchio)."""
    path = Path(path)
    try:
        st = os.stat(path)
    except OSError as err:
        raise _open_error(err, path) from None
    what = _not_regular(st.st_mode)
    if what:
        raise CpgtoolError(f"is {what}, not a regular file", file=str(path))
    if st.st_size > SIZE_LIMITS[kind]:
        raise _size_error(path, SIZE_LIMITS[kind])
    return path


def read_bytes(path: str | Path, kind: str) -> bytes:
    """The bytes of the regular file ``path``, at most the size limit of ``kind``."""
    path = Path(path)
    limit = SIZE_LIMITS[kind]
    flags = os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except OSError as err:
        raise _open_error(err, path) from None
    try:
        what = _not_regular(os.fstat(fd).st_mode)
        if what:
            raise CpgtoolError(f"is {what}, not a regular file", file=str(path))
        chunks, total = [], 0
        while True:
            chunk = os.read(fd, min(1 * MiB, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > limit:
                raise _size_error(path, limit)
        return b"".join(chunks)
    except OSError as err:
        raise CpgtoolError(f"cannot read ({err.strerror or err})", file=str(path)) from None
    finally:
        os.close(fd)


def read_text(path: str | Path, kind: str = "toml") -> str:
    """The UTF-8 text of ``path`` (see :func:`read_bytes`)."""
    return decoded_text(read_bytes(path, kind), path)


def decoded_text(data: bytes, path: str | Path) -> str:
    """``data`` (read from ``path``) decoded as UTF-8, or a located error."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data[: err.start].count(b"\n") + 1
        raise CpgtoolError(
            f"not UTF-8 text (byte {err.start}, line {line}: {data[err.start : err.start + 1]!r})",
            file=str(path),
        ) from None


def resolved(path: str | Path) -> Path:
    """The absolute path with symbolic links resolved as far as they go (a loop is left for
    the open to refuse in one line, where ``Path.resolve`` raises RuntimeError)."""
    return Path(os.path.realpath(path))


def toml_nesting(text: str) -> int:
    """How deep the arrays and inline tables of a TOML text nest (strings and comments
    skipped), computed without parsing it."""
    depth = deepest = 0
    i, n = 0, len(text)
    while i < n:
        ch = text[i]
        if ch == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif ch in "\"'":
            quote = ch * 3 if text.startswith(ch * 3, i) else ch
            j = i + len(quote)
            while j < n and not text.startswith(quote, j):
                j += 2 if (ch == '"' and text[j] == "\\") else 1
                if len(quote) == 1 and j < n and text[j] == "\n":
                    break
            i = j + len(quote)
            continue
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth = max(0, depth - 1)
        i += 1
    return deepest


def _toml_key_given_twice(message: str, text: str) -> tuple[str, int] | None:
    """(the key, its line) where tomllib refused a key or table given twice (its message
    names only the line), read off that line of ``text``; None for any other error."""
    found = re.search(
        r"^(Cannot overwrite a value|Cannot declare .* twice|Duplicate).*line (\d+)", message
    )
    if not found:
        return None
    line = int(found.group(2))
    lines = text.splitlines()
    source = lines[line - 1].strip() if 0 < line <= len(lines) else ""
    heading = re.compile(r"^\[\[?\s*([^\]]+?)\s*\]\]?")
    header = heading.match(source)
    key = header.group(1) if header else source.split("=", 1)[0].strip()
    if not header:  # a key of the table whose header is the last one above it
        above = (heading.match(t.strip()) for t in reversed(lines[: line - 1]))
        table = next((h.group(1) for h in above if h), None)
        key = f"{table}.{key}" if table else key
    inline = re.search(r"key '([^']*)'", message)
    if inline:
        key = f"{key}.{inline.group(1)}"
    key = re.sub(r"\s*\.\s*", ".", key).replace('"', "").replace("'", "")
    return key or "?", line


def read_toml(path: str | Path) -> tuple[dict, str]:
    """(parsed table, raw text) of a TOML file; unreadable or malformed files raise one line."""
    text = read_text(path, "toml")
    if toml_nesting(text) > MAX_NESTING:
        raise CpgtoolError(f"invalid TOML: nested more than {MAX_NESTING} deep", file=str(path))
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as err:
        twice = _toml_key_given_twice(str(err), text)
        if twice:
            key, line = twice
            raise CpgtoolError(
                f"given twice (the second time at line {line}): a key is given once",
                file=str(path),
                field=key,
            ) from None
        raise CpgtoolError(f"invalid TOML: {err}", file=str(path)) from None
    except RecursionError:
        raise CpgtoolError("invalid TOML: nested too deeply", file=str(path)) from None


def read_json(path: str | Path) -> Any:
    """The parsed JSON of ``path``; unreadable or malformed files raise one line."""
    text = read_text(path, "json")

    def once(pairs: list) -> dict:
        seen: dict = {}
        for key, value in pairs:
            if key in seen:
                raise CpgtoolError(
                    "given twice in one object: a key is given once", file=str(path), field=key
                )
            seen[key] = value
        return seen

    try:
        return json.loads(text, object_pairs_hook=once)
    except json.JSONDecodeError as err:
        raise CpgtoolError(f"invalid JSON: {err}", file=str(path)) from None
    except RecursionError:
        raise CpgtoolError("invalid JSON: nested too deeply", file=str(path)) from None


def _yaml_loader():
    import yaml

    return getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _yaml_bounds(text: str, path: Path) -> None:
    """Walk the YAML event stream (no document is built): nesting at most MAX_NESTING, and
    at most MAX_YAML_NODES nodes with every alias counted as the nodes it repeats."""
    import yaml

    stack: list[list] = []  # [anchor, nodes in the collection so far] per open one
    sizes: dict[str, int] = {}
    total = 0

    def appear(count: int) -> None:
        nonlocal total
        total += count
        if stack:
            stack[-1][1] += count
        if total > MAX_YAML_NODES:
            raise CpgtoolError(
                f"invalid YAML: more than {MAX_YAML_NODES} nodes (aliases expanded)", file=str(path)
            )

    for event in yaml.parse(text, Loader=_yaml_loader()):
        if isinstance(event, yaml.AliasEvent):
            appear(sizes.get(event.anchor, 1))
        elif isinstance(event, yaml.ScalarEvent):
            if event.anchor:
                sizes[event.anchor] = 1
            appear(1)
        elif isinstance(event, yaml.CollectionStartEvent):
            appear(1)
            stack.append([event.anchor, 1])
            if len(stack) > MAX_NESTING:
                raise CpgtoolError(
                    f"invalid YAML: nested more than {MAX_NESTING} deep", file=str(path)
                )
        elif isinstance(event, yaml.CollectionEndEvent):
            anchor, count = stack.pop()
            if anchor:
                sizes[anchor] = count
            if stack:
                stack[-1][1] += count - 1  # its own node was counted at its start


def _mapping_once(path: Path):
    """A YAML loader's ``construct_mapping`` that refuses a key given twice in one mapping
    (PyYAML keeps the last silently), naming the key and both lines; keys brought in by a
    merge (``<<``) may still be overridden, as YAML says."""

    def construct_mapping(self, node, deep=False):
        import yaml

        seen: dict = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            try:
                given = key in seen
            except TypeError:  # an unhashable key: the constructor refuses it
                continue
            if given:
                raise CpgtoolError(
                    f"given twice in one mapping (lines {seen[key]} and {line}): a key is "
                    "given once",
                    file=str(path),
                    field=str(key),
                )
            seen[key] = line
        return yaml.SafeLoader.construct_mapping(self, node, deep=deep)

    return construct_mapping


def read_yaml(path: str | Path, constructors: dict | None = None) -> Any:
    """The parsed YAML of ``path`` (safe loader; ``constructors`` maps extra tags, e.g.
    ``!degrees``, to functions of the tagged scalar's text); bounded before it is built."""
    path = Path(path)
    return parse_yaml(read_text(path, "yaml"), path, constructors)


def parse_yaml(text: str, path: str | Path, constructors: dict | None = None) -> Any:
    """:func:`read_yaml` of a text already read from ``path`` (named in errors)."""
    import yaml

    path = Path(path)
    try:
        _yaml_bounds(text, path)
        loader: Any = type(
            "BoundedLoader", (_yaml_loader(),), {"construct_mapping": _mapping_once(path)}
        )
        for tag, fn in (constructors or {}).items():
            loader.add_constructor(tag, lambda ld, node, fn=fn: fn(ld.construct_scalar(node)))
        return yaml.load(text, Loader=loader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.YAMLError as err:
        raise CpgtoolError(
            f"invalid YAML: {' '.join(str(err).split())[:300]}", file=str(path)
        ) from None
    except RecursionError:
        raise CpgtoolError("invalid YAML: nested too deeply", file=str(path)) from None


def file_sha256(path: str | Path, kind: str) -> str:
    """The SHA-256 of a regular input file (see :func:`check_input_file`), read in pieces."""
    import hashlib

    path = check_input_file(path, kind)
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(MiB), b""):
                digest.update(chunk)
    except OSError as err:
        raise CpgtoolError(f"cannot read ({err.strerror or err})", file=str(path)) from None
    return digest.hexdigest()
