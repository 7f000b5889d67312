"""A ROBO upload: safe inspection at upload time, safe unpacking for the worker.

An upload is a zip, a directory (the CLI) or a single ``controller.py``. :func:`inspect_upload`
runs synchronously when the server receives the bytes: it runs no code and extracts nothing. The
zip's hazards (absolute paths, ``..``, symlinks, device files, encrypted or overlapping entries,
too many files and folders, too many unpacked bytes, zip bombs, a corrupt member) are the shared
zip safety of :mod:`sandbox.archive`, the same as for CHEM zips; then the few small files that
define the entry point are read and every member is inflated once to check it. :func:`unpack`
repeats every check while extracting, counting the bytes actually written.

Two layouts are accepted (SPEC.md 2.8):

* ``2021``: the unchanged 2021 layout, ``start.sh`` + ``metadata`` + the controller code. The
  runner images carry no shell, so ``start.sh`` is read, not executed: it may change directory and
  must run exactly one ``python <script>.py`` (the Python profiles), ``Rscript <script>.R`` (the R
  profile; Rscript's own options are accepted and ignored: R runs with our site profile) or
  ``julia <script>.jl`` (an imported Julia image); that script is the entry point.
* ``bare``: just ``controller.py`` with a class (or other binding) ``controller(system,
  d_control)`` offering ``get_input(state, position, target)``; we supply the wrapper.

Either may sit inside one top-level folder. A ``metadata`` image name and the runtime ``start.sh``
runs select a runner profile through the :class:`~sandbox.images.ImagePolicy` of the competition
and the organizer. Every rejection is a :class:`simulators.errors.SubmissionError` naming the rule
and the file.
"""

from __future__ import annotations

import ast
import hashlib
import os
import re
import shlex
import stat
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, Final, Literal, NamedTuple

from sandbox.archive import (
    Member,
    SafeZip,
    UploadLimits,
    count_folders,
    file_chunks,
    prepare_dest,
    safe_dir,
    write_new,
)
from sandbox.images import ImagePolicy
from simulators.errors import Location, SubmissionError

__all__ = [
    "CONTROLLER_PY",
    "METADATA",
    "START_SH",
    "Layout",
    "StartCommand",
    "Unpacked",
    "UploadInfo",
    "UploadLimits",
    "check_controller_source",
    "inspect_path",
    "inspect_upload",
    "parse_start_sh",
    "unpack",
    "unpack_path",
]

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
#: Rscript options a 2021 start.sh may carry; ignored (R runs with our fixed options)
_RSCRIPT_FLAGS: Final = frozenset(
    {
        "--vanilla",
        "--no-environ",
        "--no-site-file",
        "--no-init-file",
        "--no-restore",
        "--no-save",
        "--quiet",
        "--silent",
        "--slave",
        "--no-echo",
        "--verbose",
    }
)
_JULIA_FLAGS: Final = frozenset({"-q", "--quiet", "--startup-file=no", "--banner=no"})
#: interpreter command -> (runtime, script suffixes, options accepted without a value)
_INTERPRETERS: Final[dict[str, tuple[str, tuple[str, ...], frozenset[str]]]] = {
    "Rscript": ("r", (".R", ".r"), _RSCRIPT_FLAGS),
    "julia": ("julia", (".jl",), _JULIA_FLAGS),
}


@dataclass(frozen=True)
class UploadInfo:
    """What inspection learned about an upload; stored with the submission."""

    sha256: str
    filename: str
    layout: Layout
    #: the folder inside the upload that holds the entry point ("" or "name/")
    root: str
    #: the script to run, relative to ``root``
    entry: str
    #: extra arguments ``start.sh`` passes to the script
    entry_args: tuple[str, ...]
    files: int
    unpacked_bytes: int
    image_name: str | None
    #: the runner profile it runs on (built: current, 2021, r; or an imported image's name)
    profile: str
    warnings: tuple[str, ...] = field(default_factory=tuple)
    #: the language start.sh runs (python, r, julia); a bare controller.py is Python
    runtime: str = "python"
    #: folders unpacking creates (listed or implied by a path): inodes, like the files
    folders: int = 0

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


class StartCommand(NamedTuple):
    """The one interpreter command of a 2021 ``start.sh``."""

    script: str
    args: tuple[str, ...]
    warnings: list[str]
    runtime: str = "python"


# --------------------------------------------------------------------------------------------
# Public entry points


def inspect_upload(
    data: bytes,
    *,
    filename: str,
    limits: UploadLimits | None = None,
    policy: ImagePolicy | None = None,
) -> UploadInfo:
    """Check an uploaded zip (or single ``controller.py``) without running or extracting anything."""
    limits = limits or UploadLimits()
    _check_upload_size(len(data), limits, filename)
    sha = hashlib.sha256(data).hexdigest()
    if _is_single_controller(data, filename):
        members = [Member(CONTROLLER_PY, len(data), False)]
        return _describe(members, lambda name, cap: data, sha, filename, policy)
    with SafeZip(data, filename=filename, limits=limits) as archive:
        info = _describe(archive.members, archive.read, sha, filename, policy)
        archive.verify()
    return info


def inspect_path(
    path: Path, *, limits: UploadLimits | None = None, policy: ImagePolicy | None = None
) -> UploadInfo:
    """Inspect a zip file, a ``controller.py`` or a submission directory on disk."""
    limits = limits or UploadLimits()
    if path.is_dir() and not path.is_symlink():
        members = _dir_members(path, limits)
        sha = _directory_sha256(path, members)
        return _describe(members, _dir_reader(path), sha, path.name, policy)
    return inspect_upload(
        _read_upload(path, limits), filename=path.name, limits=limits, policy=policy
    )


def unpack(
    data: bytes,
    dest: Path,
    *,
    filename: str,
    limits: UploadLimits | None = None,
    policy: ImagePolicy | None = None,
) -> Unpacked:
    """Check, then extract into the empty or new directory ``dest`` with every check repeated
    (extracting inflates every member, which is the check :func:`inspect_upload` makes)."""
    limits = limits or UploadLimits()
    _check_upload_size(len(data), limits, filename)
    sha = hashlib.sha256(data).hexdigest()
    if _is_single_controller(data, filename):
        members = [Member(CONTROLLER_PY, len(data), False)]
        info = _describe(members, lambda name, cap: data, sha, filename, policy)
        prepare_dest(dest)
        write_new(dest / CONTROLLER_PY, [data])
    else:
        with SafeZip(data, filename=filename, limits=limits) as archive:
            info = _describe(archive.members, archive.read, sha, filename, policy)
            archive.extract(dest)
    return Unpacked(dest / info.root if info.root else dest, info)


def unpack_path(
    path: Path,
    dest: Path,
    *,
    limits: UploadLimits | None = None,
    policy: ImagePolicy | None = None,
) -> Unpacked:
    """:func:`unpack` for a zip, ``controller.py`` or directory on disk (directories are copied)."""
    limits = limits or UploadLimits()
    if path.is_dir() and not path.is_symlink():
        info = inspect_path(path, limits=limits, policy=policy)
        prepare_dest(dest)
        _copy_tree(path, dest, limits)
        return Unpacked(dest / info.root if info.root else dest, info)
    data = _read_upload(path, limits)
    return unpack(data, dest, filename=path.name, limits=limits, policy=policy)


# --------------------------------------------------------------------------------------------
# Members


def _read_upload(path: Path, limits: UploadLimits) -> bytes:
    if not path.is_file():
        raise SubmissionError(
            "not_found", f"{path} is neither a file nor a directory", Location(file=str(path))
        )
    _check_upload_size(path.stat().st_size, limits, path.name)
    return path.read_bytes()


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


def _dir_members(root: Path, limits: UploadLimits) -> list[Member]:
    members: list[Member] = []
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
                    "too_many_files",
                    f"the submission has more than {limits.max_files} files and folders",
                )
            if len(name) > limits.max_path_length or depth > limits.max_depth:
                raise SubmissionError(
                    "bad_file_name", f"path {name[:80]!r} is too long or deep", where
                )
            if stat.S_ISDIR(st.st_mode):
                members.append(Member(name, 0, True))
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
                members.append(Member(name, st.st_size, False))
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


def _directory_sha256(root: Path, members: Sequence[Member]) -> str:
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
    members: Sequence[Member],
    read: Reader,
    sha: str,
    filename: str,
    policy: ImagePolicy | None,
) -> UploadInfo:
    policy = policy or ImagePolicy.default()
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
    runtime = "python"
    if root + START_SH in files:
        if root + METADATA not in files:
            raise SubmissionError(
                "missing_metadata",
                "a 2021-layout submission (start.sh) must include the metadata file naming its image",
                Location(file=root + METADATA),
            )
        layout: Layout = "2021"
        command = parse_start_sh(
            _read_text(read, root + START_SH, _SMALL_FILE_CAP), file=root + START_SH
        )
        entry, args, runtime = command.script, command.args, command.runtime
        warnings.extend(command.warnings)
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
    resolution = policy.resolve(image_name, runtime, file=root + METADATA)
    if resolution.warning is not None:
        warnings.append(resolution.warning)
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
        profile=resolution.profile,
        warnings=tuple(warnings),
        runtime=runtime,
        folders=count_folders(members),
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


def parse_start_sh(text: str, *, file: str = START_SH) -> StartCommand:
    """The one interpreter command that ``start.sh`` runs: script, arguments, warnings, runtime.

    Allowed: comments, ``cd ...`` (we always start in the submission's folder), ``set ...``,
    ``export NAME=VALUE`` (ignored, with a warning: the environment is the sandbox's), commands
    joined by ``&&`` or ``;``, ``exec``, and one ``python <script>.py``, ``Rscript <script>.R``
    or ``julia <script>.jl``. Anything else needs a shell, which the sandbox lacks.
    """
    found: list[tuple[str, tuple[str, ...], str]] = []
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
            program = PurePosixPath(head).name
            if _PYTHON_COMMAND.match(program):
                script, args = _python_script(words[1:], file, lineno, line)
                found.append((script, args, "python"))
                continue
            if program in _INTERPRETERS:
                found.append(_other_script(program, words[1:], file, lineno, line))
                continue
            raise _start_sh_error(
                file,
                lineno,
                line,
                f"runs {head!r}; the sandbox has no shell and runs only python, Rscript or julia",
            )
    if len(found) != 1:
        raise SubmissionError(
            "unsupported_start_sh",
            f"{file} must run exactly one 'python <script>.py', 'Rscript <script>.R' or "
            f"'julia <script>.jl' (found {len(found)})",
            Location(file=file),
        )
    script, args, runtime = found[0]
    return StartCommand(script, args, warnings, runtime)


def _python_script(
    words: Sequence[str], file: str, lineno: int, line: str
) -> tuple[str, tuple[str, ...]]:
    for i, word in enumerate(words):
        if word in _PYTHON_FLAGS_WITHOUT_VALUE:
            continue
        if word.startswith("-"):
            raise _start_sh_error(file, lineno, line, f"python option {word!r} is not supported")
        return _script_in_submission(word, (".py",), file, lineno, line), tuple(words[i + 1 :])
    raise _start_sh_error(file, lineno, line, "python is run without a script")


def _other_script(
    program: str, words: Sequence[str], file: str, lineno: int, line: str
) -> tuple[str, tuple[str, ...], str]:
    runtime, suffixes, flags = _INTERPRETERS[program]
    for i, word in enumerate(words):
        if word in flags:
            continue
        if word.startswith("-"):
            raise _start_sh_error(file, lineno, line, f"{program} option {word!r} is not supported")
        script = _script_in_submission(word, suffixes, file, lineno, line)
        return script, tuple(words[i + 1 :]), runtime
    raise _start_sh_error(file, lineno, line, f"{program} is run without a script")


def _script_in_submission(
    word: str, suffixes: tuple[str, ...], file: str, lineno: int, line: str
) -> str:
    script = str(PurePosixPath(word))
    if (
        not script.endswith(suffixes)
        or script.startswith("/")
        or ".." in PurePosixPath(script).parts
        or "$" in script
    ):
        raise _start_sh_error(
            file,
            lineno,
            line,
            f"the script {word!r} must be a {'/'.join(suffixes)} file inside the submission",
        )
    return script.removeprefix("./")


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
# Copying a directory


def _copy_tree(src: Path, dest: Path, limits: UploadLimits) -> None:
    members = _dir_members(src, limits)
    for member in members:
        if member.is_dir:
            safe_dir(dest, member.name)
            continue
        parent = safe_dir(dest, member.name.rsplit("/", 1)[0]) if "/" in member.name else dest
        fd = os.open(src / member.name, os.O_RDONLY | os.O_NOFOLLOW)
        with os.fdopen(fd, "rb") as fh:
            write_new(parent / member.name.rsplit("/", 1)[-1], file_chunks(fh), member.size)
