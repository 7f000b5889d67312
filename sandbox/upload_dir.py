"""A submission that is a directory on disk (``lbd score robo DIR``, the CLI): its members listed
with the same caps as a zip's, read without following symlinks, hashed, and copied.
"""

from __future__ import annotations

import hashlib
import os
import stat
from collections.abc import Callable, Sequence
from pathlib import Path

from sandbox.archive import Member, UploadLimits, file_chunks, safe_dir, write_new
from simulators.errors import Location, SubmissionError

__all__ = ["Reader", "copy_tree", "dir_members", "dir_reader", "directory_sha256"]

#: reads up to ``cap + 1`` bytes of a member (so that "too large" can be told apart)
Reader = Callable[[str, int], bytes]


def dir_members(root: Path, limits: UploadLimits) -> list[Member]:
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


def dir_reader(root: Path) -> Reader:
    def read(name: str, cap: int) -> bytes:
        fd = os.open(root / name, os.O_RDONLY | os.O_NOFOLLOW)
        with os.fdopen(fd, "rb") as fh:
            return fh.read(cap + 1)

    return read


def directory_sha256(root: Path, members: Sequence[Member]) -> str:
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


def copy_tree(src: Path, dest: Path, limits: UploadLimits) -> None:
    members = dir_members(src, limits)
    for member in members:
        if member.is_dir:
            safe_dir(dest, member.name)
            continue
        parent = safe_dir(dest, member.name.rsplit("/", 1)[0]) if "/" in member.name else dest
        fd = os.open(src / member.name, os.O_RDONLY | os.O_NOFOLLOW)
        with os.fdopen(fd, "rb") as fh:
            write_new(parent / member.name.rsplit("/", 1)[-1], file_chunks(fh), member.size)
