"""Cheap, synchronous upload checks run by the API before anything is stored.

CHEM: the CSV is parsed completely (header, IDs, numbers; SPEC.md Part 1) -- it is data, and
parsing is fast; a plain file is recognised even faster by :mod:`server.evaluation.chem_precheck`
(which can only say "accepted, no warnings" or "ask the parser"). A zip holding one CSV (the 2021
starter kit's ``submission.zip``) is unwrapped by :func:`sandbox.chem_upload.chem_csv`, with the
zip safety ROBO zips get, and its CSV checked the same way; the worker unwraps it again.
ROBO: the zip is inspected without running anything (layout, entry point, zip hazards, every
member inflated once, image name resolved with the competition's image policy and the
organizer's allowlist). A violation raises :class:`simulators.errors.SubmissionError`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from sandbox.chem_upload import chem_csv
from sandbox.images import ImageAllowlist, ImagePolicy
from sandbox.submission import UploadLimits, inspect_upload
from server.evaluation.chem_precheck import is_clean
from simulators.bundle import Bundle
from simulators.chem.submission import parse_submission
from simulators.errors import SubmissionWarning


@dataclass(frozen=True)
class UploadCheck:
    """What validation learned: stored with the submission as ``upload_info``."""

    info: dict[str, Any] = field(default_factory=dict)
    warnings: list[dict[str, Any]] = field(default_factory=list)


def _warning_dicts(warnings: Any) -> list[dict[str, Any]]:
    out = []
    for w in warnings or ():
        if isinstance(w, SubmissionWarning):
            out.append(w.as_dict())
        elif isinstance(w, dict):
            out.append(w)
        else:
            out.append({"rule": "warning", "message": str(w)})
    return out


def check_chem(bundle: Bundle, data: bytes, *, filename: str, max_bytes: int) -> UploadCheck:
    csv = chem_csv(data, filename=filename, max_bytes=max_bytes)
    info: dict[str, Any] = {"kind": "chem_csv"}
    if csv.archive is not None:
        info = {"kind": "chem_zip", "csv": csv.filename}
    zip_warnings = [{"rule": "upload", "message": w} for w in csv.warnings]
    if is_clean(csv.data, bundle.chem, max_bytes=max_bytes):
        return UploadCheck(info=info, warnings=zip_warnings)
    parsed = parse_submission(csv.data, bundle.chem, filename=csv.filename, max_bytes=max_bytes)
    return UploadCheck(
        info=info, warnings=zip_warnings + _warning_dicts(getattr(parsed, "warnings", ()))
    )


def check_robo(
    data: bytes,
    *,
    filename: str,
    max_bytes: int,
    allowlist: ImageAllowlist | None = None,
    bundle: Bundle | None = None,
) -> UploadCheck:
    """``allowlist``: the organizer's, which the workers use too, added to the image policy of
    ``bundle`` (the competition's) to resolve ``metadata`` image names."""
    info = inspect_upload(
        data,
        filename=filename,
        limits=UploadLimits(max_upload_bytes=max_bytes),
        policy=ImagePolicy.combine(bundle.image_policy if bundle else None, allowlist),
    )
    details = info.as_dict()
    return UploadCheck(
        info={"kind": "robo_zip", **details},
        warnings=[{"rule": "upload", "message": w} for w in info.warnings],
    )


def check_upload(
    track: str,
    bundle: Bundle,
    data: bytes,
    *,
    filename: str,
    max_bytes: int,
    allowlist: ImageAllowlist | None = None,
) -> UploadCheck:
    if track == "chem":
        return check_chem(bundle, data, filename=filename, max_bytes=max_bytes)
    if track == "robo":
        return check_robo(
            data, filename=filename, max_bytes=max_bytes, allowlist=allowlist, bundle=bundle
        )
    raise ValueError(f"unknown track {track!r}")
