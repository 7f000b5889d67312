"""A ROBO upload: safe inspection at upload time, safe unpacking for the worker.

An upload is a zip, a directory (the CLI) or a single ``controller.py``. :func:`inspect_upload`
runs synchronously when the server receives the bytes: it reads only the zip's directory and the
few small files that define the entry point, runs no code, and rejects hazards before anything is
stored: absolute paths, ``..``, symlinks, device files, encrypted or overlapping entries, too many
files, too many unpacked bytes, suspicious compression ratios (zip bombs). :func:`unpack` repeats
every check while extracting, counting the bytes actually written (a zip's declared sizes can lie).

Two layouts are accepted (SPEC.md 2.8):

* ``2021``: the unchanged 2021 layout, ``start.sh`` + ``metadata`` + the controller code. The
  runner images carry no shell, so ``start.sh`` is read, not executed: it may change directory and
  must run exactly one ``python <script>.py``; that script is the entry point.
* ``bare``: just ``controller.py`` with a class (or other binding) ``controller(system,
  d_control)`` offering ``get_input(state, position, target)``; we supply the wrapper.

Either may sit inside one top-level folder. A ``metadata`` image name is mapped through the
organizer's :class:`~sandbox.images.ImageAllowlist` to a runner profile. Every rejection is a
:class:`simulators.errors.SubmissionError` naming the rule and the file.
"""

from __future__ import annotations

import ast
import hashlib
import io
import itertools
import os
import re
import shlex
import stat
import struct
import zipfile
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path, PurePosixPath
from typing import IO, Any, Final, Literal

from sandbox.images import ImageAllowlist, ProfileName
from simulators.errors import Location, SubmissionError

Layout = Literal["2021", "bare"]
#: reads up to ``cap + 1`` bytes of a member (so that "too large" can be told apart)
Reader = Callable[[str, int], bytes]

START_SH: Final = "start.sh"
METADATA: Final = "metadata"
CONTROLLER_PY: Final = "controller.py"
#: Names the harness itself uses in the controller's working directory.
RESERVED_ROOT_NAMES: Final = frozenset({"socket"})
#: Archive clutter that never decides the layout.
IGNORED_TOP_LEVEL: Final = frozenset({"__MACOSX", ".DS_Store"})
_SMALL_FILE_CAP: Final = 1 << 20  # start.sh, metadata
_CONTROLLER_PARSE_CAP: Final = 4 << 20
_PYTHON_COMMAND = re.compile(r"^python(\d+(\.\d+)?)?$")
_PYTHON_FLAGS_WITHOUT_VALUE: Final = frozenset(
    {"-u", "-B", "-O", "-OO", "-s", "-S", "-E", "-I", "-b", "-bb", "-q", "-d", "-v"}
)
_ZIP_LOCAL_HEADER = struct.Struct("<4s2B4HL2L2H")
_ZIP_METHODS: Final = frozenset(
    {zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED, zipfile.ZIP_BZIP2, zipfile.ZIP_LZMA}
)


@dataclass(frozen=True)
class UploadLimits:
    """Caps on what an upload may contain; the organizer can lower them per competition."""

    max_upload_bytes: int = 64 << 20
    max_files: int = 2000
    max_unpacked_bytes: int = 256 << 20
    max_file_bytes: int = 128 << 20
    #: uncompressed / compressed size, per entry (over 1 MiB) and for the whole archive
    max_ratio: float = 200.0
    max_path_length: int = 200
    max_depth: int = 24

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class UploadInfo:
    """What inspection learned about an upload; stored with the submission."""

    sha256: str
    filename: str
    layout: Layout
    #: the folder inside the upload that holds the entry point ("" or "name/")
    root: str
    #: the Python script to run, relative to ``root``
    entry: str
    #: extra arguments ``start.sh`` passes to the script
    entry_args: tuple[str, ...]
    files: int
    unpacked_bytes: int
    image_name: str | None
    profile: ProfileName
    warnings: tuple[str, ...] = field(default_factory=tuple)

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["entry_args"] = list(self.entry_args)
        out["warnings"] = list(self.warnings)
        return out


@dataclass(frozen=True)
class Unpacked:
    """An unpacked submission: ``path`` is the folder holding the entry point."""

    path: Path
    info: UploadInfo


@dataclass(frozen=True)
class _Member:
    name: str  # normalised relative POSIX path, no trailing slash
    size: int
    is_dir: bool


# --------------------------------------------------------------------------------------------
# Public entry points


def inspect_upload(
    data: bytes,
    *,
    filename: str,
    limits: UploadLimits | None = None,
    allowlist: ImageAllowlist | None = None,
) -> UploadInfo:
    """Check an uploaded zip (or single ``controller.py``) without running or extracting anything."""
    limits = limits or UploadLimits()
    _check_upload_size(len(data), limits, filename)
    sha = hashlib.sha256(data).hexdigest()
    if _is_single_controller(data, filename):
        members = [_Member(CONTROLLER_PY, len(data), False)]
        return _describe(members, lambda name, cap: data, sha, filename, limits, allowlist)
    with _open_zip(data, filename) as zf:
        members = _zip_members(zf, data, limits)
        return _describe(members, _zip_reader(zf, limits), sha, filename, limits, allowlist)


def inspect_path(
    path: Path, *, limits: UploadLimits | None = None, allowlist: ImageAllowlist | None = None
) -> UploadInfo:
    """Inspect a zip file, a ``controller.py`` or a submission directory on disk."""
    limits = limits or UploadLimits()
    if path.is_dir() and not path.is_symlink():
        members = _dir_members(path, limits)
        sha = _directory_sha256(path, members)
        return _describe(members, _dir_reader(path), sha, path.name, limits, allowlist)
    if not path.is_file():
        raise SubmissionError(
            "not_found", f"{path} is neither a file nor a directory", Location(file=str(path))
        )
    _check_upload_size(path.stat().st_size, limits, path.name)
    return inspect_upload(path.read_bytes(), filename=path.name, limits=limits, allowlist=allowlist)


def unpack(
    data: bytes,
    dest: Path,
    *,
    filename: str,
    limits: UploadLimits | None = None,
    allowlist: ImageAllowlist | None = None,
) -> Unpacked:
    """Inspect, then extract into the empty or new directory ``dest`` with every check repeated."""
    limits = limits or UploadLimits()
    info = inspect_upload(data, filename=filename, limits=limits, allowlist=allowlist)
    _prepare_dest(dest)
    if _is_single_controller(data, filename):
        _write_new(dest / CONTROLLER_PY, [data])
    else:
        with _open_zip(data, filename) as zf:
            _extract_zip(zf, data, dest, limits)
    return Unpacked(dest / info.root if info.root else dest, info)


def unpack_path(
    path: Path,
    dest: Path,
    *,
    limits: UploadLimits | None = None,
    allowlist: ImageAllowlist | None = None,
) -> Unpacked:
    """:func:`unpack` for a zip, ``controller.py`` or directory on disk (directories are copied)."""
    limits = limits or UploadLimits()
    if path.is_dir() and not path.is_symlink():
        info = inspect_path(path, limits=limits, allowlist=allowlist)
        _prepare_dest(dest)
        _copy_tree(path, dest, limits)
        return Unpacked(dest / info.root if info.root else dest, info)
    info = inspect_path(path, limits=limits, allowlist=allowlist)
    return unpack(path.read_bytes(), dest, filename=path.name, limits=limits, allowlist=allowlist)


# --------------------------------------------------------------------------------------------
# Members: zip


def _check_upload_size(size: int, limits: UploadLimits, filename: str) -> None:
    if size > limits.max_upload_bytes:
        raise SubmissionError(
            "upload_too_large",
            f"the upload has {size} bytes; at most {limits.max_upload_bytes} are accepted",
            Location(file=filename),
        )
    if size == 0:
        raise SubmissionError("upload_empty", "the upload is empty", Location(file=filename))


def _is_single_controller(data: bytes, filename: str) -> bool:
    return PurePosixPath(filename.replace("\\", "/")).name == CONTROLLER_PY and not data.startswith(
        b"PK"
    )


def _open_zip(data: bytes, filename: str) -> zipfile.ZipFile:
    try:
        return zipfile.ZipFile(io.BytesIO(data))
    except (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, OSError, EOFError) as exc:
        raise SubmissionError(
            "not_a_zip",
            f"the upload is not a readable zip archive ({exc}); upload a .zip or a controller.py",
            Location(file=filename),
        ) from None


def _normalise_name(raw: str, limits: UploadLimits) -> tuple[str, bool]:
    """``(relative posix path, is_dir)``, or a SubmissionError for a hazardous name."""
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
    return "/".join(parts), is_dir


def _zip_members(zf: zipfile.ZipFile, data: bytes, limits: UploadLimits) -> list[_Member]:
    infos = zf.infolist()
    if len(infos) > limits.max_files:
        raise SubmissionError(
            "too_many_files",
            f"the archive has {len(infos)} entries; at most {limits.max_files} are accepted",
        )
    members: list[_Member] = []
    seen: dict[str, str] = {}
    total = 0
    for info in infos:
        name, is_dir = _normalise_name(info.filename, limits)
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
        if info.compress_type not in _ZIP_METHODS:
            raise SubmissionError(
                "unsupported_compression",
                f"{name} uses compression method {info.compress_type}",
                where,
            )
        folded = name.casefold()
        if folded in seen:
            raise SubmissionError(
                "duplicate_name", f"{name} appears twice in the archive (as {seen[folded]})", where
            )
        seen[folded] = name
        if is_dir:
            members.append(_Member(name, 0, True))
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
        members.append(_Member(name, info.file_size, False))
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
    _check_no_overlap(infos, data)
    _check_prefix_conflicts(members)
    return members


def _check_no_overlap(infos: Sequence[zipfile.ZipInfo], data: bytes) -> None:
    """Entries must occupy disjoint byte ranges (overlapping entries are a zip-bomb technique)."""
    spans = []
    for info in infos:
        start = info.header_offset
        header = data[start : start + _ZIP_LOCAL_HEADER.size]
        if len(header) < _ZIP_LOCAL_HEADER.size or header[:4] != b"PK\x03\x04":
            raise SubmissionError(
                "corrupt_zip",
                f"{info.filename}: no local header at its offset",
                Location(file=info.filename),
            )
        fields = _ZIP_LOCAL_HEADER.unpack(header)
        end = start + _ZIP_LOCAL_HEADER.size + fields[10] + fields[11] + info.compress_size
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


def _check_prefix_conflicts(members: Sequence[_Member]) -> None:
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


def _zip_reader(zf: zipfile.ZipFile, limits: UploadLimits) -> Reader:
    names = {_normalise_name(info.filename, limits)[0]: info for info in zf.infolist()}

    def read(name: str, cap: int) -> bytes:
        try:
            with zf.open(names[name]) as fh:
                data: bytes = fh.read(cap + 1)
        except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
            raise SubmissionError(
                "corrupt_zip", f"{name} cannot be decompressed ({exc})", Location(file=name)
            ) from None
        return data

    return read


# --------------------------------------------------------------------------------------------
# Members: directory


def _dir_members(root: Path, limits: UploadLimits) -> list[_Member]:
    members: list[_Member] = []
    total = 0

    def walk(folder: Path, rel: str, depth: int) -> None:
        nonlocal total
        with os.scandir(folder) as it:
            entries = sorted(it, key=lambda e: e.name)
        for entry in entries:
            name = f"{rel}{entry.name}"
            where = Location(file=name)
            st = entry.stat(follow_symlinks=False)
            if stat.S_ISLNK(st.st_mode):
                raise SubmissionError("symlink", f"{name} is a symbolic link", where)
            if len(members) >= limits.max_files:
                raise SubmissionError(
                    "too_many_files", f"the submission has more than {limits.max_files} files"
                )
            if len(name) > limits.max_path_length or depth > limits.max_depth:
                raise SubmissionError(
                    "bad_file_name", f"path {name[:80]!r} is too long or deep", where
                )
            if stat.S_ISDIR(st.st_mode):
                members.append(_Member(name, 0, True))
                walk(Path(entry.path), name + "/", depth + 1)
            elif stat.S_ISREG(st.st_mode):
                if st.st_size > limits.max_file_bytes:
                    raise SubmissionError(
                        "file_too_large",
                        f"{name} has {st.st_size} bytes; at most {limits.max_file_bytes}",
                        where,
                    )
                total += st.st_size
                if total > limits.max_unpacked_bytes:
                    raise SubmissionError(
                        "unpacked_too_large",
                        f"the submission has more than {limits.max_unpacked_bytes} bytes",
                    )
                members.append(_Member(name, st.st_size, False))
            else:
                raise SubmissionError("special_file", f"{name} is a device, pipe or socket", where)

    walk(root, "", 1)
    return members


def _dir_reader(root: Path) -> Reader:
    def read(name: str, cap: int) -> bytes:
        fd = os.open(root / name, os.O_RDONLY | os.O_NOFOLLOW)
        with os.fdopen(fd, "rb") as fh:
            return fh.read(cap + 1)

    return read


def _directory_sha256(root: Path, members: Sequence[_Member]) -> str:
    """A content hash of a directory: sha256 over (path, size, bytes) of its files in sorted order."""
    digest = hashlib.sha256(b"lbd-submission-dir-v1\0")
    for member in sorted(members, key=lambda m: m.name):
        if member.is_dir:
            continue
        digest.update(member.name.encode("utf-8") + b"\0" + str(member.size).encode() + b"\0")
        with (root / member.name).open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                digest.update(chunk)
    return digest.hexdigest()


# --------------------------------------------------------------------------------------------
# Layout


def _describe(
    members: Sequence[_Member],
    read: Reader,
    sha: str,
    filename: str,
    limits: UploadLimits,
    allowlist: ImageAllowlist | None,
) -> UploadInfo:
    allowlist = allowlist or ImageAllowlist.default()
    files = {m.name for m in members if not m.is_dir}
    root = _find_root(files)
    for name in RESERVED_ROOT_NAMES:
        if root + name in files or any(m.name == root + name for m in members):
            raise SubmissionError(
                "reserved_name",
                f"{root}{name} is reserved: the harness binds its socket there",
                Location(file=root + name),
            )
    warnings: list[str] = []
    image_name = None
    if root + METADATA in files:
        image_name = _image_name(_read_text(read, root + METADATA, _SMALL_FILE_CAP))
        if image_name is None:
            warnings.append("metadata names no image; the default runner image is used")
    if root + START_SH in files:
        if root + METADATA not in files:
            raise SubmissionError(
                "missing_metadata",
                "a 2021-layout submission (start.sh) must include the metadata file naming its image",
                Location(file=root + METADATA),
            )
        layout: Layout = "2021"
        entry, args, notes = parse_start_sh(
            _read_text(read, root + START_SH, _SMALL_FILE_CAP), file=root + START_SH
        )
        warnings.extend(notes)
        if root + entry not in files:
            raise SubmissionError(
                "entry_point_missing",
                f"start.sh runs {entry}, which is not in the upload",
                Location(file=root + START_SH),
            )
    else:
        layout = "bare"
        entry, args = CONTROLLER_PY, ()
        check_controller_source(
            read(root + CONTROLLER_PY, _CONTROLLER_PARSE_CAP), file=root + CONTROLLER_PY
        )
    profile = allowlist.resolve(image_name, file=root + METADATA)
    return UploadInfo(
        sha256=sha,
        filename=filename,
        layout=layout,
        root=root,
        entry=entry,
        entry_args=tuple(args),
        files=len(files),
        unpacked_bytes=sum(m.size for m in members),
        image_name=image_name,
        profile=profile,
        warnings=tuple(warnings),
    )


def _find_root(files: set[str]) -> str:
    def has_entry(prefix: str) -> bool:
        return prefix + START_SH in files or prefix + CONTROLLER_PY in files

    if has_entry(""):
        return ""
    tops = {name.split("/", 1)[0] for name in files} - IGNORED_TOP_LEVEL
    if len(tops) == 1:
        (top,) = tops
        if has_entry(top + "/"):
            return top + "/"
    raise SubmissionError(
        "no_entry_point",
        "found neither start.sh (the 2021 layout: start.sh, metadata, wrapcontroller.py, "
        "controller.py) nor controller.py at the top of the upload or of its only folder",
    )


def _read_text(read: Reader, name: str, cap: int) -> str:
    data: bytes = read(name, cap)
    if len(data) > cap:
        raise SubmissionError(
            "file_too_large", f"{name} is larger than {cap} bytes", Location(file=name)
        )
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise SubmissionError(
            "not_utf8", f"{name} is not UTF-8 text (byte {exc.start})", Location(file=name)
        ) from None


def _image_name(text: str) -> str | None:
    """The first token of ``metadata`` (2021); a leading ``image:`` key is skipped."""
    tokens = text.split()
    if (
        tokens
        and tokens[0].endswith(":")
        and tokens[0][:-1].lower() in {"image", "docker", "docker_image"}
    ):
        tokens = tokens[1:]
    return tokens[0] if tokens else None


def parse_start_sh(text: str, *, file: str = START_SH) -> tuple[str, tuple[str, ...], list[str]]:
    """``(script, args, warnings)`` of the one ``python <script>.py`` that ``start.sh`` runs.

    Allowed: comments, ``cd ...`` (we always start in the submission's folder), ``set ...``,
    ``export NAME=VALUE`` (ignored, with a warning: the environment is the sandbox's), commands
    joined by ``&&`` or ``;``, and ``exec``. Anything else needs a shell, which the sandbox lacks.
    """
    found: list[tuple[str, tuple[str, ...]]] = []
    warnings: list[str] = []
    for lineno, line in enumerate(text.splitlines(), 1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        for command in re.split(r"&&|;", stripped):
            try:
                words = shlex.split(command, comments=True)
            except ValueError as exc:
                raise _start_sh_error(file, lineno, line, f"cannot be parsed ({exc})") from None
            if not words:
                continue
            if words[0] == "exec":
                words = words[1:]
            if words[:1] == ["/usr/bin/env"]:
                words = words[1:]
            head = words[0] if words else ""
            if head in {"cd", "set", "true", ":"}:
                continue
            if head == "export":
                warnings.append(
                    f"{file} line {lineno}: 'export' is ignored (the sandbox sets the environment)"
                )
                continue
            if _PYTHON_COMMAND.match(PurePosixPath(head).name):
                found.append(_python_script(words[1:], file, lineno, line))
                continue
            raise _start_sh_error(
                file, lineno, line, f"runs {head!r}; the sandbox has no shell and only runs python"
            )
    if len(found) != 1:
        raise SubmissionError(
            "unsupported_start_sh",
            f"{file} must run exactly one 'python <script>.py' (found {len(found)})",
            Location(file=file),
        )
    return found[0][0], found[0][1], warnings


def _python_script(
    words: Sequence[str], file: str, lineno: int, line: str
) -> tuple[str, tuple[str, ...]]:
    for i, word in enumerate(words):
        if word in _PYTHON_FLAGS_WITHOUT_VALUE:
            continue
        if word.startswith("-"):
            raise _start_sh_error(file, lineno, line, f"python option {word!r} is not supported")
        script = str(PurePosixPath(word))
        if (
            not script.endswith(".py")
            or script.startswith("/")
            or ".." in PurePosixPath(script).parts
            or "$" in script
        ):
            raise _start_sh_error(
                file, lineno, line, f"the script {word!r} must be a .py file inside the submission"
            )
        return script.removeprefix("./"), tuple(words[i + 1 :])
    raise _start_sh_error(file, lineno, line, "python is run without a script")


def _start_sh_error(file: str, lineno: int, line: str, why: str) -> SubmissionError:
    return SubmissionError(
        "unsupported_start_sh",
        f"{file} line {lineno} ({line.strip()[:80]!r}) {why}",
        Location(file=file, row=lineno),
    )


def check_controller_source(source: bytes, *, file: str = CONTROLLER_PY) -> None:
    """A bare ``controller.py`` must parse and bind the name ``controller`` at module level."""
    if len(source) > _CONTROLLER_PARSE_CAP:
        raise SubmissionError(
            "file_too_large",
            f"{file} is larger than {_CONTROLLER_PARSE_CAP} bytes",
            Location(file=file),
        )
    try:
        tree = ast.parse(source, filename=file)
    except SyntaxError as exc:
        raise SubmissionError(
            "controller_syntax",
            f"{file} is not valid Python: {exc.msg}",
            Location(file=file, row=exc.lineno),
        ) from None
    except (ValueError, RecursionError, MemoryError) as exc:
        raise SubmissionError(
            "controller_syntax",
            f"{file} cannot be parsed ({type(exc).__name__})",
            Location(file=file),
        ) from None
    if "controller" not in set(_module_bindings(tree)):
        raise SubmissionError(
            "no_controller_class",
            f"{file} defines no 'controller' (expected class controller(system, d_control) "
            "with a get_input(state, position, target) method)",
            Location(file=file),
        )


def _module_bindings(tree: ast.Module) -> Iterator[str]:
    for node in tree.body:
        if isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node.name
        elif isinstance(node, ast.Assign):
            for target in node.targets:
                if isinstance(target, ast.Name):
                    yield target.id
        elif isinstance(node, (ast.AnnAssign, ast.AugAssign)) and isinstance(node.target, ast.Name):
            yield node.target.id
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            for alias in node.names:
                yield alias.asname or alias.name.split(".")[0]
        elif isinstance(node, (ast.If, ast.Try)):
            sub = ast.Module(body=[*node.body, *getattr(node, "orelse", [])], type_ignores=[])
            yield from _module_bindings(sub)
            for handler in getattr(node, "handlers", []):
                yield from _module_bindings(ast.Module(body=handler.body, type_ignores=[]))


# --------------------------------------------------------------------------------------------
# Extraction


def _prepare_dest(dest: Path) -> None:
    dest.mkdir(parents=True, exist_ok=True)
    if any(dest.iterdir()):
        raise FileExistsError(f"{dest} is not empty")


def _file_chunks(fh: IO[bytes]) -> Iterator[bytes]:
    while chunk := fh.read(1 << 16):
        yield chunk


def _write_new(path: Path, chunks: Iterable[bytes], cap: int | None = None) -> int:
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


def _safe_dir(dest: Path, rel: str) -> Path:
    target = dest
    for part in rel.split("/"):
        target = target / part
        if target.is_symlink():
            raise SubmissionError(
                "symlink", f"{rel} passes through a symbolic link", Location(file=rel)
            )
        target.mkdir(mode=0o755, exist_ok=True)
    return target


def _extract_zip(zf: zipfile.ZipFile, data: bytes, dest: Path, limits: UploadLimits) -> None:
    members = {m.name: m for m in _zip_members(zf, data, limits)}
    total = 0
    for info in zf.infolist():
        name, _ = _normalise_name(info.filename, limits)
        member = members[name]
        if member.is_dir:
            _safe_dir(dest, name)
            continue
        parent = _safe_dir(dest, name.rsplit("/", 1)[0]) if "/" in name else dest
        with zf.open(info) as fh:
            remaining = limits.max_unpacked_bytes - total
            cap = min(info.file_size, remaining)

            try:
                total += _write_new(parent / name.rsplit("/", 1)[-1], _file_chunks(fh), cap)
            except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
                raise SubmissionError(
                    "corrupt_zip", f"{name} cannot be decompressed ({exc})", Location(file=name)
                ) from None


def _copy_tree(src: Path, dest: Path, limits: UploadLimits) -> None:
    members = _dir_members(src, limits)
    for member in members:
        if member.is_dir:
            _safe_dir(dest, member.name)
            continue
        parent = _safe_dir(dest, member.name.rsplit("/", 1)[0]) if "/" in member.name else dest
        fd = os.open(src / member.name, os.O_RDONLY | os.O_NOFOLLOW)
        with os.fdopen(fd, "rb") as fh:
            _write_new(parent / member.name.rsplit("/", 1)[-1], _file_chunks(fh), member.size)
