"""Public participant data of a track: training data, the submission template, starter files.

Only what the bundle marks as participant material is offered (never the hidden instances,
targets or baselines). Directories are served as zips built once, deterministically, into the
data directory (keyed by the bundle checksum) and then streamed from disk.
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
    source: str  # path relative to the bundle root
    is_dir: bool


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
            "training_trajectories.zip",
            "training data: 50 trajectories per robot with the controls used",
            "robo/training_trajectories",
            True,
        ),
    ),
}

_build_lock = threading.Lock()


def available(bundle_root: Path, track: str) -> list[Download]:
    return [d for d in CATALOGUE.get(track, ()) if (bundle_root / d.source).exists()]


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
    """The file to send for ``download`` (a directory is zipped once into ``cache_dir``)."""
    source = bundle_root / download.source
    if not download.is_dir:
        return source
    target = cache_dir / checksum[:16] / download.name
    if not target.exists():
        with _build_lock:
            if not target.exists():
                _zip_dir(source, target)
    return target


def size_of(bundle_root: Path, checksum: str, download: Download, cache_dir: Path) -> int | None:
    if not download.is_dir:
        return (bundle_root / download.source).stat().st_size
    target = cache_dir / checksum[:16] / download.name
    return target.stat().st_size if target.exists() else None
