"""The controller's working directory: a capped, writable copy of the submission.

The 2021 layout binds ``ipc://socket`` relative to its working directory, so that directory must
be writable; giving the controller the host disk is not an option (a writable bind mount accepted
300 MB in our measurements). Each controller gets its own small tmpfs, mounted
``nosymfollow,nosuid,nodev,noexec`` and sized to the submission plus a margin, holding a copy of
the submission owned by the controller's uid; the socket lives there too. ``nosymfollow`` matters:
a controller that replaces its socket with a symlink to a host socket would otherwise make the
worker connect there.

Mounting needs root; without it (the local runner, or a non-root worker) the directory is an
ordinary temporary folder and :attr:`Workdir.isolated` is False, which the runner reports.
Directories are named ``<owner pid>.<its start time>-<run id>-<job>`` so a reaper can tell which
are orphans, even after the pid is reused.
"""

from __future__ import annotations

import logging
import os
import shutil
import stat
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from sandbox.runners.base import SOCKET_NAME, LaunchSpec
from sandbox.runners.labels import owner_alive, owner_token

__all__ = ["DEFAULT_TMPFS_ROOT", "Workdir", "create_workdir", "remove_stale_workdirs"]

log = logging.getLogger(__name__)

DEFAULT_TMPFS_ROOT: Final = Path("/run/lbd-sandbox")
MOUNT_FLAGS: Final = "nosymfollow,nosuid,nodev,noexec"
#: unix socket paths must fit in sun_path (108 bytes, with the terminating NUL)
MAX_SOCKET_PATH: Final = 107


@dataclass
class Workdir:
    path: Path
    mounted: bool  # a capped tmpfs with MOUNT_FLAGS

    @property
    def socket_path(self) -> Path:
        return self.path / SOCKET_NAME

    def cleanup(self) -> None:
        """Unmount (lazily, if something still holds it) and remove; never follows links."""
        if self.mounted:
            unmount(self.path)
            self.mounted = False
        shutil.rmtree(self.path, ignore_errors=True)
        if self.path.exists():
            log.warning("could not remove the controller directory %s", self.path)


def unmount(path: Path) -> None:
    """Unmount ``path``; lazily when it is busy. Logs when it stays mounted (the reaper retries)."""
    for argv in (["umount", str(path)], ["umount", "-l", str(path)]):
        proc = subprocess.run(argv, capture_output=True, text=True, check=False)
        if proc.returncode == 0 or not os.path.ismount(path):
            return
    log.warning("could not unmount %s: %s", path, proc.stderr.strip())


def owner_tag() -> str:
    return owner_token().replace(":", ".")


def create_workdir(spec: LaunchSpec, *, root: Path | None, uid: int | None, tmpfs: bool) -> Workdir:
    """Make the directory (on a fresh tmpfs when ``tmpfs`` and root), copy the submission in."""
    name = f"{owner_tag()}-{spec.run_id}-{spec.job}"
    if root is None:
        base = Path(tempfile.gettempdir())
        path = Path(tempfile.mkdtemp(prefix=f"lbd-{name}-", dir=base))
    else:
        root.mkdir(mode=0o711, parents=True, exist_ok=True)
        path = root / name
        path.mkdir(mode=0o700)
    workdir = Workdir(path, mounted=False)
    try:
        if len(str(workdir.socket_path)) > MAX_SOCKET_PATH:
            raise OSError(
                f"socket path {workdir.socket_path} is longer than {MAX_SOCKET_PATH} bytes"
            )
        if tmpfs and os.geteuid() == 0:
            size = spec.unpacked_bytes + spec.limits.workdir_extra_bytes
            # every file and every folder of the copy is an inode (and the root itself)
            inodes = spec.files + spec.folders + 1 + spec.limits.workdir_extra_inodes
            options = f"size={size},nr_inodes={inodes},mode=0700,{MOUNT_FLAGS}"
            if uid is not None:
                options += f",uid={uid},gid={uid}"
            proc = subprocess.run(
                ["mount", "-t", "tmpfs", "-o", options, "lbd-sandbox", str(path)],
                capture_output=True,
                text=True,
                check=False,
            )
            if proc.returncode != 0:
                raise OSError(f"cannot mount the controller's tmpfs: {proc.stderr.strip()}")
            workdir.mounted = True
        copy_submission(spec.submission, path, uid=uid)
        if uid is not None and os.geteuid() == 0:
            os.chown(path, uid, uid)
        else:
            path.chmod(0o700)
    except BaseException:
        workdir.cleanup()
        raise
    return workdir


def copy_submission(src: Path, dest: Path, *, uid: int | None) -> None:
    """Copy regular files and folders only (the unpacked submission has nothing else)."""
    owner = uid if uid is not None and os.geteuid() == 0 else None  # only root may give files away
    for dirpath, dirnames, filenames in os.walk(src, followlinks=False):
        rel = Path(dirpath).relative_to(src)
        target_dir = dest / rel
        if rel != Path("."):
            target_dir.mkdir(mode=0o755)
            if owner is not None:
                os.chown(target_dir, owner, owner)
        for name in filenames:
            source = Path(dirpath) / name
            st = source.lstat()
            if not stat.S_ISREG(st.st_mode):
                continue
            target = target_dir / name
            shutil.copyfile(source, target, follow_symlinks=False)
            target.chmod(0o644)
            if owner is not None:
                os.chown(target, owner, owner)
        dirnames[:] = [d for d in dirnames if not (Path(dirpath) / d).is_symlink()]


def stale_workdirs(root: Path) -> list[Path]:
    """Workdirs under ``root`` whose owner process is gone."""
    out: list[Path] = []
    if not root.is_dir():
        return out
    for entry in root.iterdir():
        owner = entry.name.split("-", 1)[0].replace(".", ":")
        if not owner_alive(owner):
            out.append(entry)
    return out


def remove_stale_workdirs(root: Path) -> int:
    count = 0
    for path in stale_workdirs(root):
        if os.path.ismount(path):
            unmount(path)
        shutil.rmtree(path, ignore_errors=True)
        count += 1
    return count
