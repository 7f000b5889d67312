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

This module decides the layout and its entry point; ``start.sh`` is read by
:mod:`sandbox.start_sh`, a bare ``controller.py`` checked by :mod:`sandbox.controller_source`, and
a submission directory on disk listed, hashed and copied by :mod:`sandbox.upload_dir`.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any, Final, Literal

from sandbox.archive import Member, SafeZip, UploadLimits, count_folders, prepare_dest, write_new
from sandbox.controller_source import CONTROLLER_PARSE_CAP, CONTROLLER_PY, check_controller_source
from sandbox.images import ImagePolicy
from sandbox.start_sh import START_SH, StartCommand, parse_start_sh
from sandbox.upload_dir import Reader, copy_tree, dir_members, dir_reader, directory_sha256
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
METADATA: Final = "metadata"
#: Names the harness itself uses in the controller's working directory.
RESERVED_ROOT_NAMES: Final = frozenset({"socket"})
#: Archive clutter that never decides the layout.
IGNORED_TOP_LEVEL: Final = frozenset({"__MACOSX", ".DS_Store"})
_SMALL_FILE_CAP: Final = 1 << 20  # start.sh, metadata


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
        members = dir_members(path, limits)
        sha = directory_sha256(path, members)
        return _describe(members, dir_reader(path), sha, path.name, policy)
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
        copy_tree(path, dest, limits)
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
    _refuse_reserved_names(root, members)
    warnings: list[str] = []
    image_name = _metadata_image(read, root, files, warnings)
    runtime = "python"
    if root + START_SH in files:
        layout: Layout = "2021"
        entry, args, runtime = _start_sh_entry(read, root, files, warnings)
    else:
        layout = "bare"
        entry, args = CONTROLLER_PY, ()
        check_controller_source(
            read(root + CONTROLLER_PY, CONTROLLER_PARSE_CAP), file=root + CONTROLLER_PY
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


def _refuse_reserved_names(root: str, members: Sequence[Member]) -> None:
    for name in RESERVED_ROOT_NAMES:
        if any(m.name == root + name for m in members):
            raise SubmissionError(
                "reserved_name",
                f"{root}{name} is reserved: the harness binds its socket there",
                Location(file=root + name),
            )


def _metadata_image(read: Reader, root: str, files: set[str], warnings: list[str]) -> str | None:
    """The image ``metadata`` names, if there is a metadata file (a warning if it names none)."""
    if root + METADATA not in files:
        return None
    image_name = _image_name(_read_text(read, root + METADATA, _SMALL_FILE_CAP))
    if image_name is None:
        warnings.append("metadata names no image; the default runner image is used")
    return image_name


def _start_sh_entry(
    read: Reader, root: str, files: set[str], warnings: list[str]
) -> tuple[str, tuple[str, ...], str]:
    """The 2021 layout's entry point: (script, arguments, runtime) of the command start.sh runs."""
    if root + METADATA not in files:
        raise SubmissionError(
            "missing_metadata",
            "a 2021-layout submission (start.sh) must include the metadata file naming its image",
            Location(file=root + METADATA),
        )
    command = parse_start_sh(
        _read_text(read, root + START_SH, _SMALL_FILE_CAP), file=root + START_SH
    )
    warnings.extend(command.warnings)
    if root + command.script not in files:
        raise SubmissionError(
            "entry_point_missing",
            f"start.sh runs {command.script}, which is not in the upload",
            Location(file=root + START_SH),
        )
    return command.script, command.args, command.runtime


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
