"""A CHEM upload that is a zip: the one CSV inside it, found with the shared zip safety.

The 2021 starter kit told participants to upload ``submission.zip``: its notebook wrote
``submission.csv`` and then ``ZipFile('submission.zip', mode='w').write('submission.csv')``. A zip
holding exactly one CSV (any name, at any depth; ``__MACOSX/`` and dot-files ignored) is scored
like that CSV: its bytes go to the CHEM parser unchanged, so the score has the same bits. The
zip's directory passes every check of :mod:`sandbox.archive` (the same as a ROBO zip's: entry
count, names, kinds, sizes, ratio, overlaps) before anything is inflated; then only the CSV is,
and at most ``max_bytes`` of it. A zip with no CSV, or several, is refused naming what it holds.

The CHEM parser lives in ``simulators``, which must not import the sandbox: the server and the CLI
call :func:`chem_csv` and hand the bytes on.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final

from sandbox.archive import Member, SafeZip, UploadLimits, is_zip
from simulators.errors import Location, SubmissionError

__all__ = ["chem_csv"]

_IGNORED_TOP: Final = frozenset({"__MACOSX"})
_LISTED: Final = 8  # names shown in a message


@dataclass(frozen=True)
class ChemFile:
    """The CSV to parse: the upload itself, or the one CSV of an uploaded zip."""

    data: bytes
    #: the CSV's name: the upload's, or its path inside the zip
    filename: str
    #: the zip's name when the CSV came out of one
    archive: str | None = None
    warnings: tuple[str, ...] = field(default_factory=tuple)


def chem_csv(data: bytes, *, filename: str, max_bytes: int) -> ChemFile:
    """``data`` when it is not a zip; else the one CSV it holds (a SubmissionError otherwise)."""
    if not is_zip(data):
        return ChemFile(data, filename)
    limits = UploadLimits(max_upload_bytes=max(max_bytes, len(data)))
    with SafeZip(data, filename=filename, limits=limits) as archive:
        files = [m for m in archive.files() if not _ignored(m.name)]
        csvs = [m for m in files if m.name.lower().endswith(".csv")]
        if len(csvs) != 1:
            raise _not_one_csv(filename, csvs, files)
        (csv,) = csvs
        where = Location(file=csv.name)
        if csv.size > max_bytes:
            raise SubmissionError(
                "chem.too_large",
                f"{csv.name} in {filename} unpacks to {csv.size} bytes; at most {max_bytes} "
                "are accepted",
                where,
            )
        inner = archive.read(csv.name, max_bytes)
    if len(inner) > max_bytes:  # the directory understated it: the CRC check did not run
        raise SubmissionError(
            "chem.too_large",
            f"{csv.name} in {filename} unpacks to more than {max_bytes} bytes",
            where,
        )
    others = [m.name for m in files if m is not csv]
    warnings: tuple[str, ...] = ()
    if others:
        warnings = (
            f"{filename}: scored {csv.name}; ignored {len(others)} other file(s): "
            + _names(others),
        )
    return ChemFile(inner, csv.name, filename, warnings)


def _ignored(name: str) -> bool:
    parts = name.split("/")
    return parts[0] in _IGNORED_TOP or any(part.startswith(".") for part in parts)


def _names(names: list[str]) -> str:
    shown = ", ".join(names[:_LISTED])
    return shown + (f" and {len(names) - _LISTED} more" if len(names) > _LISTED else "")


def _not_one_csv(filename: str, csvs: list[Member], files: list[Member]) -> SubmissionError:
    names = [m.name for m in files]
    if not csvs:
        found = f"found: {_names(names)}" if names else "it holds no files"
        return SubmissionError(
            "chem.zip_no_csv",
            f"the zip {filename} holds no .csv file ({found}); upload the CSV, or a zip "
            "holding exactly one",
            Location(file=filename),
        )
    listed = [m.name for m in csvs]
    return SubmissionError(
        "chem.zip_several_csv",
        f"the zip {filename} holds {len(csvs)} CSV files ({_names(listed)}); upload a zip "
        "holding exactly one, or the CSV itself",
        Location(file=filename),
    )
