"""Reading files that someone else wrote (submissions, the verification ledger, a run folder's
JSON, state files) without letting them choose how much memory or stack a command takes.

Every read here is bounded before it happens: a file is opened without following a symbolic
link (``O_NOFOLLOW``) or blocking on a FIFO (``O_NONBLOCK``), and refused unless ``fstat``
says it is a regular file; its size is checked before it is read, a gzip is decompressed as a
stream that stops one byte past its cap, and JSON is refused when it nests deeper than a
bound, measured on the bytes before parsing (the parser, and the code that walks what it
returns, recurse once per level). Each refusal is one line (:class:`UntrustedFileError`).

The caps (docs/leaderboard.md, "Limits") are module constants, so that a test can lower them.
"""

from __future__ import annotations

import gzip
import io
import json
import math
import os
import re
import stat
import zipfile
import zlib
from pathlib import Path
from typing import IO, Any, BinaryIO

import numpy as np

from ..errors import UserError

MiB = 1 << 20
#: the most bytes a submission may hold, decompressed (the largest reference entry is 11 MB;
#: parsing JSON takes several times its size, so this keeps a command well under 1 GB)
MAX_SUBMISSION_BYTES = 64 * MiB
#: the most bytes of the verification ledger (``ledger.jsonl``; about 1 KB per re-run)
MAX_LEDGER_BYTES = 64 * MiB
#: the most bytes of one JSON file of a run folder (manifest, summary, a seed's records)
MAX_JSON_BYTES = 64 * MiB
#: the deepest nesting of arrays and objects in a submission, a ledger line or a run
#: folder's JSON (the reference entries nest 9 deep)
MAX_JSON_DEPTH = 64
#: how much is read at a time from a file or a gzip stream
CHUNK_BYTES = 1 * MiB

# State files (harness/state_io.py): a zip archive of state.json and .npy members, written
# uncompressed; what a member claims is checked against these before it is read.
#: the most bytes of a state file's members together, uncompressed
MAX_STATE_BYTES = 2048 * MiB
#: the most bytes of a state file's ``state.json``
MAX_STATE_JSON_BYTES = 64 * MiB
#: how deep ``state.json`` may nest (reading recurses some four frames a level)
MAX_STATE_DEPTH = 128
#: the most a compressed member may inflate (ours are stored: 1)
MAX_STATE_RATIO = 10
#: the longest ``.npy`` header read (NumPy's own default bound)
MAX_NPY_HEADER_BYTES = 10_000

_ESCAPE = re.compile(rb"\\.", re.DOTALL)  # a backslash and what it escapes, inside a string
_STRING = re.compile(rb'"[^"]*"')  # a string once its escapes are gone: linear to find
_STEPS = bytes.maketrans(b"[{]}", b"\x01\x01\xff\xff")  # +1 opens a level, -1 closes one
_NOT_BRACKETS = bytes(sorted(set(range(256)) - set(b"[]{}")))
#: control characters, and the bidirectional overrides that would reorder what is shown
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u200e\u200f\u202a-\u202e\u2066-\u2069]")


class UntrustedFileError(UserError):
    """A file that is not read, in one line: ``"{where}: {reason}"``."""

    def __init__(self, where: Path | str, reason: str) -> None:
        super().__init__(f"{where}: {reason}")
        self.where = str(where)
        self.reason = reason


#: what reading and checking a file that someone else wrote may raise besides a UserError
#: (a parse or validation failure, a stack or memory exhausted): each is that file's refusal
FAILURES: tuple[type[BaseException], ...] = (
    RecursionError,
    MemoryError,
    ValueError,  # json.JSONDecodeError, UnicodeDecodeError, pydantic's ValidationError
    TypeError,
    KeyError,
    IndexError,
    AttributeError,
    ArithmeticError,
    OSError,  # gzip.BadGzipFile
    EOFError,
    zlib.error,
)
#: what refuses one file of a folder and lets the others be read: the above or a UserError
REFUSALS: tuple[type[BaseException], ...] = (UserError, *FAILURES)


def one_line(text: str, limit: int = 300) -> str:
    """``text`` on one line of printable characters, at most ``limit`` of them: what a
    refusal quotes of a file cannot break the line or send a terminal escape."""
    flat = " ".join(_CONTROL.sub("?", text).split())
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."


def describe_failure(error: BaseException) -> str:
    """One line saying why a file was refused, for any of :data:`FAILURES` or a UserError."""
    if isinstance(error, UntrustedFileError):
        return error.reason
    if isinstance(error, RecursionError):
        return "nested too deeply to read"
    if isinstance(error, MemoryError):
        return "too large to read in memory"
    if isinstance(error, UserError):
        return one_line(str(error))
    if isinstance(error, KeyError):
        return one_line(f"missing {error}")
    detail = str(error).strip()
    return one_line(f"{type(error).__name__}: {detail}" if detail else type(error).__name__)


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISLNK, "a symbolic link (never followed)"),
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def open_regular(path: Path, follow: bool = False) -> BinaryIO:
    """``path`` opened for reading if it is a regular file; a symbolic link (unless
    ``follow``), a directory, a FIFO, a device or a socket is refused, never opened as one
    (``O_NONBLOCK``: opening a FIFO does not wait for a writer).

    :raises UntrustedFileError: naming what ``path`` is instead.
    """
    flags = os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | (0 if follow else os.O_NOFOLLOW)
    try:
        if not follow and stat.S_ISLNK(os.lstat(path).st_mode):
            raise UntrustedFileError(path, _kind(stat.S_IFLNK))
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise UntrustedFileError(path, "no such file") from None
    except OSError as error:  # ELOOP: a link put there since the lstat
        raise UntrustedFileError(path, f"not readable ({error.strerror or 'error'})") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise UntrustedFileError(path, f"{_kind(mode)}, not a regular file")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def _read_at_most(handle: BinaryIO, limit: int, where: Path | str, what: str) -> bytes:
    """Up to ``limit`` bytes of ``handle``, read in chunks; more is refused without reading
    on (one byte past the cap is enough to know)."""
    chunks, total = [], 0
    while chunk := handle.read(min(CHUNK_BYTES, limit + 1 - total)):
        chunks.append(chunk)
        total += len(chunk)
        if total > limit:
            raise UntrustedFileError(where, f"{what} exceeds the cap of {_size(limit)}")
    return b"".join(chunks)


def _size(count: int) -> str:
    return f"{count / MiB:g} MiB" if count >= MiB else f"{count} bytes"


def read_bounded(path: Path, limit: int, gunzip: bool = False, follow: bool = False) -> bytes:
    """The bytes of the regular file ``path`` (gunzipped as a stream when ``gunzip``), at most
    ``limit`` of them, decompressed; a larger file (compressed or not) is refused before it is
    read, a gzip as soon as it inflates past ``limit``.

    :raises UntrustedFileError: for a file that is not regular (:func:`open_regular`), too
        large, or not a readable gzip.
    """
    with open_regular(path, follow) as handle:
        # a gzip is held to the cap too: its padding would be read whole to hash the file
        size = os.fstat(handle.fileno()).st_size
        if size > limit:
            raise UntrustedFileError(path, f"{_size(size)}, over the cap of {_size(limit)}")
        if not gunzip:
            return _read_at_most(handle, limit, path, "the file")
        try:
            with gzip.GzipFile(fileobj=handle, mode="rb") as stream:
                return _read_at_most(stream, limit, path, "decompressed, it")  # type: ignore[arg-type]
        except (OSError, EOFError, zlib.error) as error:  # gzip.BadGzipFile is an OSError
            reason = f"not a readable file ({type(error).__name__})"  # a broken gzip
            raise UntrustedFileError(path, reason) from None


def json_depth(data: bytes) -> int:
    """How deep the arrays and objects of the JSON ``data`` nest, without parsing it: the
    strings are cut out (their escapes first, so that the scan stays linear) and the brackets
    left are counted in vectorised chunks."""
    if b"[" not in data and b"{" not in data:
        return 0
    brackets = _STRING.sub(b"", _ESCAPE.sub(b"", data)).translate(_STEPS, _NOT_BRACKETS)
    steps = np.frombuffer(brackets, dtype=np.int8)
    depth = deepest = 0
    for start in range(0, len(steps), 4 * CHUNK_BYTES):
        levels = np.cumsum(steps[start : start + 4 * CHUNK_BYTES], dtype=np.int64) + depth
        deepest, depth = max(deepest, int(levels.max())), int(levels[-1])
    return deepest


def loads(data: bytes, where: Path | str, max_depth: int = MAX_JSON_DEPTH) -> Any:
    """The JSON ``data`` (UTF-8) parsed, once its nesting is known to be at most
    ``max_depth``.

    :raises UntrustedFileError: for JSON nested deeper, not UTF-8, or not valid JSON.
    """
    try:
        # json.loads would also guess UTF-16 or UTF-32, whose brackets the scan misreads
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise UntrustedFileError(where, "not UTF-8 text") from None
    depth = json_depth(data)
    if depth > max_depth:
        raise UntrustedFileError(where, f"JSON nested {depth} deep, over the cap of {max_depth}")
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        raise UntrustedFileError(where, "not readable JSON (JSONDecodeError)") from None
    except ValueError as error:  # an integer of more digits than Python converts
        raise UntrustedFileError(where, f"not readable JSON ({describe_failure(error)})") from None
    except (RecursionError, MemoryError) as error:
        raise UntrustedFileError(where, describe_failure(error)) from None


def load_json_file(
    path: Path,
    limit: int = MAX_JSON_BYTES,
    max_depth: int = MAX_JSON_DEPTH,
    gunzip: bool = False,
    follow: bool = True,
) -> Any:
    """:func:`read_bounded` then :func:`loads`: a JSON file that someone else wrote."""
    return loads(read_bounded(path, limit, gunzip, follow), path, max_depth)


def check_zip_members(archive: zipfile.ZipFile) -> None:
    """Refuse a state archive before reading any member: one compressed otherwise than
    stored or deflated, inflating more than :data:`MAX_STATE_RATIO` times, or members that
    together claim more than :data:`MAX_STATE_BYTES` (what each claims is all that
    :mod:`zipfile` reads of it).

    :raises ValueError: saying which member and why (the caller names the file).
    """
    total = 0
    for info in archive.infolist():
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise ValueError(
                f"member {info.filename!r} is compressed with method {info.compress_type}"
            )
        if info.compress_type == zipfile.ZIP_STORED and info.file_size != info.compress_size:
            raise ValueError(f"member {info.filename!r} is stored but claims another size")
        if info.file_size > MAX_STATE_RATIO * max(info.compress_size, 1) + CHUNK_BYTES:
            raise ValueError(
                f"member {info.filename!r} inflates {info.file_size} bytes from "
                f"{info.compress_size}, more than {MAX_STATE_RATIO} times"
            )
        total += info.file_size
        if total > MAX_STATE_BYTES:
            raise ValueError(f"its members exceed the cap of {_size(MAX_STATE_BYTES)}")


def check_npy(handle: IO[bytes], size: int) -> None:
    """Check the ``.npy`` header at the start of ``handle`` (a member of ``size`` bytes)
    before its array is read: a version 1 or 2 header no longer than
    :data:`MAX_NPY_HEADER_BYTES`, read with NumPy's own parser; no Python objects (they would
    need pickle); and data of exactly the size the shape and dtype make, so that the array
    allocated is no larger than the member, which :func:`check_zip_members` bounded.

    :raises ValueError: saying what is wrong.
    """
    fmt = np.lib.format
    version = fmt.read_magic(handle)  # ValueError for a file that is not .npy
    widths = {(1, 0): 2, (2, 0): 4}
    if version not in widths:
        raise ValueError(f".npy format version {version} (1.0 and 2.0 are read)")
    length_bytes = handle.read(widths[version])
    if len(length_bytes) != widths[version]:
        raise ValueError("a .npy member ends inside its header")
    length = int.from_bytes(length_bytes, "little")
    if length > MAX_NPY_HEADER_BYTES:
        raise ValueError(f"a .npy header of {length} bytes, over the cap of {MAX_NPY_HEADER_BYTES}")
    header = io.BytesIO(length_bytes + handle.read(length))
    reader = fmt.read_array_header_1_0 if version == (1, 0) else fmt.read_array_header_2_0
    # the header is no longer than the cap, so NumPy's own bound (its default) holds too
    shape, _, dtype = reader(header)
    if dtype.hasobject:
        raise ValueError("an array of Python objects (never unpickled)")
    data = math.prod(shape) * dtype.itemsize  # Python ints: a huge shape does not overflow
    start = 6 + 2 + widths[version] + length
    if start + data != size:
        raise ValueError(
            f"a .npy array of shape {shape} and dtype {dtype} needs {data} bytes; the member "
            f"holds {size - start}"
        )
