"""Public participant data of a track: training data, the submission template, starter files.

Only what the bundle marks as participant material is offered (never the hidden instances,
targets or baselines). Directories are served as zips built once, deterministically, into the
data directory (keyed by the bundle checksum) and then streamed from disk. The 2021 bundle has no
ROBO starter kit, so the ROBO submission template (a ``controller.py`` that does nothing, with
the interface our wrapper calls) is written by the server itself.
"""

from __future__ import annotations

import os
import tempfile
import threading
import zipfile
from dataclasses import dataclass
from pathlib import Path

from server.services.errors import NotFoundError


@dataclass(frozen=True)
class Download:
    name: str
    description: str
    source: str  # path relative to the bundle root ("" for a generated file)
    is_dir: bool
    text: str | None = None  # the content of a file the server generates


#: the ROBO submission template: upload it as is (it scores 100) or as the controller.py of a zip
ROBO_CONTROLLER_TEMPLATE = '''"""A ROBO controller: upload this file (controller.py), or a zip with it at the top.

The server calls it through its own wrapper (the 2021 wire protocol, SPEC.md 2.8), inside an
isolated container: no network, a read-only file system, the phase's time budgets per answer.
"""

import numpy as np


class controller:
    def __init__(self, system, d_control):
        """A new controller at the start of every trajectory.

        system: the robot's name (e.g. "great-bipedal-bumblebee"); d_control: p, the number of
        control inputs get_input must return.
        """
        self.system = system
        self.p = d_control

    def get_input(self, state, position, target):
        """The control for the next step (0.01 s), from column vectors (numpy arrays):

        state: the observation (points from the end effector inwards, then their velocities),
        position: its first two entries (the end effector), target: the point to reach next.
        Return p numbers; this template returns zeros (it scores 100, the zero input).
        """
        return np.zeros(self.p)
'''


#: track -> the participant material of the 2021 bundle layout
CATALOGUE: dict[str, tuple[Download, ...]] = {
    "chem": (
        Download(
            "submission_template.csv",
            "the submission template: one row per instance, U1..U8 to fill in",
            "chem/starter_kit/submission_template.csv",
            False,
        ),
        Download(
            "training_data.zip",
            "training data: 20 observed trajectories per system (noisy, with the controls used)",
            "chem/training_data",
            True,
        ),
        Download("starter_kit.zip", "the 2021 starter kit", "chem/starter_kit", True),
    ),
    "robo": (
        Download(
            "controller.py",
            "the submission template: a controller class with the interface the server calls",
            "",
            False,
            ROBO_CONTROLLER_TEMPLATE,
        ),
        Download(
            "training_trajectories.zip",
            "training data: 50 trajectories per robot with the controls used",
            "robo/training_trajectories",
            True,
        ),
    ),
}

_build_lock = threading.Lock()


def available(bundle_root: Path, track: str) -> list[Download]:
    return [
        d
        for d in CATALOGUE.get(track, ())
        if d.text is not None or (bundle_root / d.source).exists()
    ]


def find(bundle_root: Path, track: str, name: str) -> Download:
    for download in available(bundle_root, track):
        if download.name == name:
            return download
    raise NotFoundError(f"no download {name!r} for track {track}", code="download_not_found")


def _zip_dir(source: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=".tmp-", suffix=".zip")
    os.close(fd)
    try:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for path in sorted(p for p in source.rglob("*") if p.is_file()):
                info = zipfile.ZipInfo(
                    f"{source.name}/{path.relative_to(source).as_posix()}",
                    date_time=(2021, 1, 1, 0, 0, 0),
                )
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, path.read_bytes())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def materialise(bundle_root: Path, checksum: str, download: Download, cache_dir: Path) -> Path:
    """The file to send for ``download`` (a directory is zipped, a generated file written, once
    into ``cache_dir``)."""
    source = bundle_root / download.source
    if not download.is_dir and download.text is None:
        return source
    target = cache_dir / checksum[:16] / download.name
    if not target.exists():
        with _build_lock:
            if not target.exists():
                if download.text is not None:
                    _write_text(download.text, target)
                else:
                    _zip_dir(source, target)
    return target


def _write_text(text: str, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=".tmp-")
    with os.fdopen(fd, "w", encoding="utf-8") as out:
        out.write(text)
    os.replace(tmp, target)


def size_of(bundle_root: Path, checksum: str, download: Download, cache_dir: Path) -> int | None:
    if download.text is not None:
        return len(download.text.encode("utf-8"))
    if not download.is_dir:
        return (bundle_root / download.source).stat().st_size
    target = cache_dir / checksum[:16] / download.name
    return target.stat().st_size if target.exists() else None
