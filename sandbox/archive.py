"""Zip safety: the one reading of an uploaded zip, for ROBO controllers and CHEM CSVs alike.

Everything an upload's zip can do to the server is checked before a byte is inflated:

1. The end-of-central-directory record (and its zip64 form), found exactly where :mod:`zipfile`
   will look: its entry count must be within ``max_files`` and its central directory must hold
   records up to its declared end, walked header by header (a few microseconds each) -- so a
   directory of a million entries is refused without being parsed (``too_many_files``).
2. Every entry: its name (no absolute path, ``..``, control characters; at most
   ``max_path_length`` characters and ``max_depth`` folders; every part at most 255 bytes in
   UTF-8, the file-system limit), its kind (no symbolic links, devices, pipes or sockets), no
   encryption, a method we read (stored, deflate, bzip2, LZMA), unique names (case-folded), no
   file that is also a folder, sizes per file and in total, the compression ratio, at most
   ``max_slow_bytes`` behind bzip2 or LZMA (slow to inflate), disjoint byte ranges (overlapping
   entries are a zip-bomb technique) and at most ``max_files`` files and folders together,
   counting the folders a path implies (each one costs an inode where it is unpacked).

:meth:`SafeZip.verify` then inflates every file once, discarding the bytes: a member that cannot
be decompressed (corrupt deflate, LZMA or bzip2 data), whose CRC is wrong or whose size lies is
refused there (``corrupt_zip``), at upload, never found later by a worker. :meth:`SafeZip.extract`
writes into a fresh folder, creating files that never follow or replace anything and counting the
bytes actually written. Every refusal is a :class:`simulators.errors.SubmissionError` naming the
rule and the entry.
"""

from __future__ import annotations

import io
import itertools
import lzma
import os
import re
import stat
import struct
import zipfile
import zlib
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Final

from simulators.errors import Location, SubmissionError

__all__ = [
    "Member",
    "SafeZip",
    "UploadLimits",
    "count_folders",
    "file_chunks",
    "is_zip",
    "prepare_dest",
    "safe_dir",
    "write_new",
]

#: a zip starts with a local file header (or, when empty, with the end record)
ZIP_SIGNATURES: Final = (b"PK\x03\x04", b"PK\x05\x06")
#: the file-system limit on one part of a path (NAME_MAX), in bytes
NAME_MAX_BYTES: Final = 255
READ_CHUNK: Final = 1 << 20

_EOCD = struct.Struct("<4s4H2LH")
_EOCD_SIGNATURE: Final = b"PK\x05\x06"
_EOCD64_LOCATOR = struct.Struct("<4sLQL")
_EOCD64_LOCATOR_SIGNATURE: Final = b"PK\x06\x07"
_EOCD64 = struct.Struct("<4sQ2H2L4Q")
_EOCD64_SIGNATURE: Final = b"PK\x06\x06"
_CENTRAL = struct.Struct("<4s4B4HL2L5H2L")
_CENTRAL_SIGNATURE: Final = b"PK\x01\x02"
_MAX_COMMENT: Final = 1 << 16
_LOCAL_HEADER = struct.Struct("<4s2B4HL2L2H")
_METHODS: Final = frozenset(
    {zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED, zipfile.ZIP_BZIP2, zipfile.ZIP_LZMA}
)
_SLOW_METHODS: Final = frozenset({zipfile.ZIP_BZIP2, zipfile.ZIP_LZMA})
#: what decompressing a member can raise (bzip2 reports bad data as OSError, LZMA as LZMAError
#: or MemoryError for an absurd dictionary, deflate as zlib.error, a truncated stream as EOFError,
#: a wrong CRC or header as BadZipFile)
_INFLATE_ERRORS: Final = (
    zipfile.BadZipFile,
    zlib.error,
    lzma.LZMAError,
    EOFError,
    OSError,
    ValueError,
    NotImplementedError,
    RuntimeError,
    MemoryError,
)


@dataclass(frozen=True)
class UploadLimits:
    """Caps on what an upload may contain; the organizer can lower them per competition."""

    max_upload_bytes: int = 64 << 20
    #: files and folders together (folders a path implies included)
    max_files: int = 2000
    max_unpacked_bytes: int = 256 << 20
    max_file_bytes: int = 128 << 20
    #: uncompressed / compressed size, per entry (over 1 MiB) and for the whole archive
    max_ratio: float = 200.0
    max_path_length: int = 200
    max_depth: int = 24
    #: unpacked bytes behind bzip2 or LZMA, which inflate 20-50 times slower than deflate: every
    #: member is inflated once at upload, so this bounds the time that takes
    max_slow_bytes: int = 16 << 20

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Member:
    """A file or folder of an upload: normalised relative POSIX path, no trailing slash."""

    name: str
    size: int
    is_dir: bool


def is_zip(data: bytes) -> bool:
    """Whether ``data`` starts like a zip archive (a local header, or the end record of an empty one)."""
    return data[:4] in ZIP_SIGNATURES


def check_name(raw: str, limits: UploadLimits) -> tuple[str, bool]:
    """``(relative posix path, is_dir)`` of an entry name, or a SubmissionError for a hazard."""
    where = Location(file=raw[:200])
    if not raw or "\x00" in raw or any(ord(c) < 32 for c in raw):
        raise SubmissionError(
            "bad_file_name", "a file name is empty or has control characters", where
        )
    name = raw.replace("\\", "/")
    if name.startswith("/") or re.match(r"^[A-Za-z]:", name):
        raise SubmissionError("absolute_path", f"absolute path {raw!r} in the archive", where)
    is_dir = name.endswith("/")
    parts = [p for p in name.split("/") if p not in ("", ".")]
    if ".." in parts:
        raise SubmissionError("path_traversal", f"path {raw!r} leaves the archive with '..'", where)
    if not parts:
        raise SubmissionError("bad_file_name", f"file name {raw!r} names no file", where)
    if len(name) > limits.max_path_length or len(parts) > limits.max_depth:
        raise SubmissionError(
            "bad_file_name",
            f"path {raw[:80]!r} is longer than {limits.max_path_length} characters "
            f"or deeper than {limits.max_depth} folders",
            where,
        )
    for part in parts:
        size = len(part.encode("utf-8", "surrogateescape"))
        if size > NAME_MAX_BYTES:
            raise SubmissionError(
                "bad_file_name",
                f"the name {part[:40]!r}... in {raw[:80]!r} has {size} bytes in UTF-8; a file "
                f"or folder name may have at most {NAME_MAX_BYTES}",
                where,
            )
    return "/".join(parts), is_dir


def count_folders(members: Iterable[Member]) -> int:
    """Folders unpacking ``members`` creates: those listed and those their paths imply."""
    folders: set[str] = set()
    for member in members:
        parts = member.name.split("/")
        if member.is_dir:
            folders.add(member.name)
        for i in range(1, len(parts)):
            folders.add("/".join(parts[:i]))
    return len(folders)


def check_entry_count(files: int, folders: int, limits: UploadLimits) -> None:
    if files + folders > limits.max_files:
        raise SubmissionError(
            "too_many_files",
            f"the upload holds {files} files in {folders} folders; at most {limits.max_files} "
            "files and folders together are accepted",
        )


# --------------------------------------------------------------------------------------------
# The archive


class SafeZip:
    """An uploaded zip whose directory passed every check of this module; close it after use."""

    def __init__(self, data: bytes, *, filename: str, limits: UploadLimits) -> None:
        self.filename = filename
        self.limits = limits
        self._data = data
        check_directory_size(data, filename, limits)
        self._zf = _open(data, filename)
        try:
            self._infos = _infos_by_name(self._zf, limits)
            self.members: tuple[Member, ...] = tuple(_check_members(self._zf, data, limits))
        except BaseException:
            self._zf.close()
            raise
        self.folders = count_folders(self.members)
        check_entry_count(sum(not m.is_dir for m in self.members), self.folders, limits)

    def __enter__(self) -> SafeZip:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        self._zf.close()

    def files(self) -> list[Member]:
        return [m for m in self.members if not m.is_dir]

    def read(self, name: str, cap: int) -> bytes:
        """At most ``cap + 1`` inflated bytes of the file ``name`` (so "too large" shows)."""
        try:
            with self._zf.open(self._infos[name]) as fh:
                data: bytes = fh.read(cap + 1)
        except _INFLATE_ERRORS as exc:
            raise _corrupt(name, exc) from None
        return data

    def verify(self) -> None:
        """Inflate every file once (bytes discarded): corrupt data, a wrong CRC or a lying size
        is refused now rather than found by the worker that unpacks it."""
        for member in self.files():
            written = 0
            for chunk in self._chunks(member.name):
                written += len(chunk)
            if written != member.size:
                raise _corrupt(member.name, f"{written} bytes instead of {member.size}")

    def extract(self, dest: Path) -> None:
        """Write every entry under ``dest`` (empty or new), counting the bytes actually written."""
        prepare_dest(dest)
        total = 0
        for member in self.members:
            if member.is_dir:
                safe_dir(dest, member.name)
                continue
            parent = safe_dir(dest, member.name.rsplit("/", 1)[0]) if "/" in member.name else dest
            remaining = self.limits.max_unpacked_bytes - total
            cap = min(member.size, remaining)
            target = parent / member.name.rsplit("/", 1)[-1]
            total += write_new(target, self._chunks(member.name), cap)

    def _chunks(self, name: str) -> Iterator[bytes]:
        """The inflated bytes of ``name``; decompression errors become ``corrupt_zip``."""
        try:
            with self._zf.open(self._infos[name]) as fh:
                while chunk := fh.read(READ_CHUNK):
                    yield chunk
        except _INFLATE_ERRORS as exc:
            raise _corrupt(name, exc) from None


def check_directory_size(data: bytes, filename: str, limits: UploadLimits) -> None:
    """Refuse a central directory with more than ``max_files`` entries before zipfile parses it.

    Reads the end record where :mod:`zipfile` finds it (at the very end, else the last signature
    within a comment's reach; then the zip64 record its locator points before), takes the entry
    count and the directory's extent from it, and walks the directory's fixed-size record headers
    up to ``max_files + 1`` of them: whatever the end record claims, zipfile will parse no more.
    """
    where = Location(file=filename)
    end = _end_record(data)
    if end is None:
        raise SubmissionError(
            "not_a_zip",
            "the upload is not a readable zip archive (no end-of-central-directory record); "
            "upload a .zip",
            where,
        )
    position, entries, size = end
    if entries > limits.max_files:
        raise SubmissionError(
            "too_many_files",
            f"the archive's directory lists {entries} entries; at most {limits.max_files} "
            "are accepted",
            where,
        )
    start = position - size
    if start < 0:
        raise SubmissionError(
            "corrupt_zip", "the archive's central directory starts before the file", where
        )
    pos, stop = start, position
    for count in itertools.count():
        if pos >= stop:
            break
        if count >= limits.max_files:
            raise SubmissionError(
                "too_many_files",
                f"the archive's directory holds more than {limits.max_files} entries",
                where,
            )
        header = data[pos : pos + _CENTRAL.size]
        if len(header) < _CENTRAL.size or header[:4] != _CENTRAL_SIGNATURE:
            raise SubmissionError(
                "corrupt_zip", f"the archive's directory is damaged at byte {pos}", where
            )
        name_len, extra_len, comment_len = struct.unpack_from("<3H", header, 28)
        pos += _CENTRAL.size + name_len + extra_len + comment_len


def _end_record(data: bytes) -> tuple[int, int, int] | None:
    """``(position of the record zipfile measures from, entries, directory size)`` or None."""
    n = len(data)
    found = -1
    if (
        n >= _EOCD.size
        and data[n - _EOCD.size : n - _EOCD.size + 4] == _EOCD_SIGNATURE
        and data[-2:] == b"\0\0"
    ):
        found = n - _EOCD.size
    else:
        floor = max(n - _MAX_COMMENT - _EOCD.size, 0)
        found = data.rfind(_EOCD_SIGNATURE, floor)
        if found < 0 or found + _EOCD.size > n:
            return None
    fields = _EOCD.unpack_from(data, found)
    entries, size = fields[4], fields[5]
    position = found
    locator_at = found - _EOCD64_LOCATOR.size
    if locator_at >= 0:
        sig, _disk, _offset, _disks = _EOCD64_LOCATOR.unpack_from(data, locator_at)
        record_at = locator_at - _EOCD64.size
        if sig == _EOCD64_LOCATOR_SIGNATURE and record_at >= 0:
            record = _EOCD64.unpack_from(data, record_at)
            if record[0] == _EOCD64_SIGNATURE:
                entries, size, position = record[7], record[8], record_at
    return position, entries, size


def _open(data: bytes, filename: str) -> zipfile.ZipFile:
    try:
        return zipfile.ZipFile(io.BytesIO(data))
    except (
        zipfile.BadZipFile,
        zipfile.LargeZipFile,
        ValueError,
        OSError,
        EOFError,
        NotImplementedError,
        struct.error,
    ) as exc:
        raise SubmissionError(
            "not_a_zip",
            f"the upload is not a readable zip archive ({exc}); upload a .zip",
            Location(file=filename),
        ) from None


def _infos_by_name(zf: zipfile.ZipFile, limits: UploadLimits) -> dict[str, zipfile.ZipInfo]:
    return {check_name(info.filename, limits)[0]: info for info in zf.infolist()}


def _check_members(zf: zipfile.ZipFile, data: bytes, limits: UploadLimits) -> list[Member]:
    infos = zf.infolist()
    if len(infos) > limits.max_files:
        raise SubmissionError(
            "too_many_files",
            f"the archive has {len(infos)} entries; at most {limits.max_files} are accepted",
        )
    members: list[Member] = []
    seen: dict[str, str] = {}
    total = 0
    slow = 0
    for info in infos:
        name, is_dir = check_name(info.filename, limits)
        where = Location(file=name)
        mode = (info.external_attr >> 16) & 0xFFFF
        kind = stat.S_IFMT(mode)
        if info.create_system == 3 and kind:
            if kind == stat.S_IFLNK:
                raise SubmissionError("symlink", f"{name} is a symbolic link", where)
            if kind not in (stat.S_IFREG, stat.S_IFDIR):
                raise SubmissionError(
                    "special_file", f"{name} is a device, pipe or socket, not a file", where
                )
            is_dir = is_dir or kind == stat.S_IFDIR
        if info.flag_bits & 0x1:
            raise SubmissionError("encrypted", f"{name} is encrypted", where)
        if info.compress_type not in _METHODS:
            raise SubmissionError(
                "unsupported_compression",
                f"{name} uses compression method {info.compress_type} (accepted: stored, "
                "deflate, bzip2, LZMA)",
                where,
            )
        folded = name.casefold()
        if folded in seen:
            raise SubmissionError(
                "duplicate_name", f"{name} appears twice in the archive (as {seen[folded]})", where
            )
        seen[folded] = name
        if is_dir:
            members.append(Member(name, 0, True))
            continue
        if info.file_size > limits.max_file_bytes:
            raise SubmissionError(
                "file_too_large",
                f"{name} unpacks to {info.file_size} bytes; at most {limits.max_file_bytes}",
                where,
            )
        if info.file_size > (1 << 20) and info.file_size > limits.max_ratio * max(
            info.compress_size, 1
        ):
            raise SubmissionError(
                "zip_bomb",
                f"{name} expands {info.file_size / max(info.compress_size, 1):.0f}-fold "
                f"(at most {limits.max_ratio:.0f}-fold is accepted)",
                where,
            )
        total += info.file_size
        if info.compress_type in _SLOW_METHODS:
            slow += info.file_size
        members.append(Member(name, info.file_size, False))
    if total > limits.max_unpacked_bytes:
        raise SubmissionError(
            "unpacked_too_large",
            f"the archive unpacks to {total} bytes; at most {limits.max_unpacked_bytes}",
        )
    if total > (1 << 20) and total > limits.max_ratio * len(data):
        raise SubmissionError(
            "zip_bomb",
            f"the archive expands {total / len(data):.0f}-fold "
            f"(at most {limits.max_ratio:.0f}-fold is accepted)",
        )
    if slow > limits.max_slow_bytes:
        raise SubmissionError(
            "slow_compression",
            f"{slow} unpacked bytes are compressed with bzip2 or LZMA, which are slow to check; "
            f"at most {limits.max_slow_bytes} are accepted: compress with deflate (the zip "
            "tools' default)",
        )
    _check_no_overlap(infos, data)
    _check_prefix_conflicts(members)
    return members


def _check_no_overlap(infos: Sequence[zipfile.ZipInfo], data: bytes) -> None:
    """Entries must occupy disjoint byte ranges (overlapping entries are a zip-bomb technique)."""
    spans = []
    for info in infos:
        start = info.header_offset
        header = data[start : start + _LOCAL_HEADER.size]
        if len(header) < _LOCAL_HEADER.size or header[:4] != b"PK\x03\x04":
            raise SubmissionError(
                "corrupt_zip",
                f"{info.filename}: no local header at its offset",
                Location(file=info.filename),
            )
        fields = _LOCAL_HEADER.unpack(header)
        end = start + _LOCAL_HEADER.size + fields[10] + fields[11] + info.compress_size
        if end > len(data):
            raise SubmissionError(
                "corrupt_zip",
                f"{info.filename}: its data runs past the end of the archive",
                Location(file=info.filename),
            )
        spans.append((start, end, info.filename))
    spans.sort()
    for (_, end, name), (start, _, other) in itertools.pairwise(spans):
        if start < end:
            raise SubmissionError(
                "zip_bomb",
                f"entries {name} and {other} overlap in the archive",
                Location(file=other),
            )


def _check_prefix_conflicts(members: Sequence[Member]) -> None:
    """A file may not also be used as a folder (``a`` and ``a/b``)."""
    files = {m.name for m in members if not m.is_dir}
    for member in members:
        parts = member.name.split("/")
        for i in range(1, len(parts)):
            parent = "/".join(parts[:i])
            if parent in files:
                raise SubmissionError(
                    "duplicate_name",
                    f"{parent} is both a file and a folder",
                    Location(file=member.name),
                )


def _corrupt(name: str, why: object) -> SubmissionError:
    reason = f"{type(why).__name__}: {why}" if isinstance(why, BaseException) else str(why)
    return SubmissionError(
        "corrupt_zip", f"{name} cannot be decompressed ({reason})", Location(file=name)
    )


# --------------------------------------------------------------------------------------------
# Writing


def prepare_dest(dest: Path) -> None:
    dest.mkdir(parents=True, exist_ok=True)
    if any(dest.iterdir()):
        raise FileExistsError(f"{dest} is not empty")


def file_chunks(fh: IO[bytes]) -> Iterator[bytes]:
    while chunk := fh.read(1 << 16):
        yield chunk


def write_new(path: Path, chunks: Iterable[bytes], cap: int | None = None) -> int:
    """Create ``path`` (never following or replacing anything) from ``chunks``; bytes written."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
    written = 0
    with os.fdopen(fd, "wb") as fh:
        for chunk in chunks:
            written += len(chunk)
            if cap is not None and written > cap:
                raise SubmissionError(
                    "unpacked_too_large",
                    f"{path.name} unpacks to more bytes than its archive entry declares",
                    Location(file=path.name),
                )
            fh.write(chunk)
    return written


def safe_dir(dest: Path, rel: str) -> Path:
    target = dest
    for part in rel.split("/"):
        target = target / part
        if target.is_symlink():
            raise SubmissionError(
                "symlink", f"{rel} passes through a symbolic link", Location(file=rel)
            )
        target.mkdir(mode=0o755, exist_ok=True)
    return target
