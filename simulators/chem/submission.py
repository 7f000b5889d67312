"""Parse a participant's CHEM CSV into the control matrix the scorer takes, or say what is wrong.

What is accepted (what real 2021 uploads look like): any extra columns in any order (an unnamed
leading index column, the template's ``System, t, Y, X1..X14, target``, repeated columns), a UTF-8
byte-order mark, CRLF or CR line ends, quoted fields, blank lines, whitespace around cells,
integer-valued U cells (``0`` scores exactly like ``0.0``; the 2021 evaluator crashed on an
all-integer file), and rows repeated with identical U values.

What is changed, with a warning that says how often and where (2021 behaviour, SPEC.md 1.7-1.8):

* ``chem.empty_value``: an empty U cell is missing, i.e. 0 in the dynamics and in the cost.
* ``chem.nan_value``: a spelled-out missing value (``nan``, ``NaN``, ``NA``, ``N/A``, ``null``,
  ``None`` ... the strings pandas read as NaN in 2021) is treated exactly like an empty cell.
* ``chem.clipped``: a value outside [-10, 10] is clipped in the dynamics (its raw value still
  enters the first interval's control cost, as in 2021).
* ``chem.duplicate_rows``: an ID repeated with identical U values is scored once.
* ``chem.repeated_column``: a U or ID column that appears twice with identical values everywhere.

What is rejected, each as a :class:`~simulators.errors.SubmissionError` whose ``rule`` is one of
:data:`RULES` (stable codes, used by the API) and whose location names the line (1-based, header =
line 1 of a file without leading blank lines) and column: see :data:`RULES`. Hostile input is
bounded by three caps checked first, the size (``max_bytes``), the number of lines read
(``max_lines``) and the fields on a line (``max_columns``; a line without quotes is measured
before it is split), and no step does Python-level work per cell beyond the ID and U cells, so
rejecting any upload takes well under a second.

Stricter than 2021 on purpose: a repeated ID whose U values differ (2021 silently merged the rows,
taking each column's first non-empty value) is rejected, because which values were meant is a guess.
"""

from __future__ import annotations

import codecs
import csv
import math
import operator
import re
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final, NoReturn

import numpy as np

from simulators.bundle import ChemTrack
from simulators.chem.model import FloatArray
from simulators.errors import Location, SubmissionError, SubmissionWarning

__all__ = [
    "DEFAULT_MAX_BYTES",
    "DEFAULT_MAX_COLUMNS",
    "DEFAULT_MAX_LINES",
    "ID_COLUMN",
    "MAX_REPORTED",
    "RULES",
    "WARNINGS",
    "find_submission_file",
    "parse_submission",
    "read_submission_file",
]

DEFAULT_MAX_BYTES: Final = 8 * 1024 * 1024
#: lines read at most (blank ones included); a submission has one row per instance (600 in 2021)
DEFAULT_MAX_LINES: Final = 100_000
#: fields on one line at most (the 2021 template has 27 columns)
DEFAULT_MAX_COLUMNS: Final = 1_000
#: at most this many places (or IDs) are listed in one error or warning
MAX_REPORTED: Final = 5
ID_COLUMN: Final = "ID"

RULES: Final[dict[str, str]] = {
    "chem.no_csv_file": "the submission directory contains no .csv file",
    "chem.too_large": "the file is larger than the upload limit",
    "chem.too_many_lines": "the file has far more lines than a submission needs",
    "chem.too_many_columns": "a line has far more fields than a submission needs",
    "chem.not_utf8": "the file is not UTF-8 text",
    "chem.empty_file": "the file is empty",
    "chem.no_rows": "the file has a header but no data rows",
    "chem.wrong_delimiter": "the file is not comma-separated",
    "chem.malformed_csv": "the file cannot be read as CSV",
    "chem.missing_columns": "the ID column or a U1..U8 column is missing",
    "chem.conflicting_columns": "a column appears twice with different values",
    "chem.field_count": "a row has a different number of fields than the header",
    "chem.empty_id": "a data row has no ID",
    "chem.unknown_ids": "IDs that are not instances of this competition",
    "chem.missing_ids": "instances without a row",
    "chem.conflicting_duplicate": "an ID appears on several rows with different U values",
    "chem.not_a_number": "a U value is not a number",
    "chem.not_finite": "a U value is infinite",
}
WARNINGS: Final[dict[str, str]] = {
    "chem.empty_value": "empty U values count as 0",
    "chem.nan_value": "spelled-out missing values (nan, NA, ...) count as 0, like empty cells",
    "chem.clipped": "U values outside the control box are clipped in the dynamics",
    "chem.duplicate_rows": "IDs repeated with identical U values are scored once",
    "chem.repeated_column": "a required column appears twice with identical values",
}

#: the strings pandas' read_csv turns into NaN by default (the 2021 reader), compared after strip
NA_STRINGS: Final = frozenset(
    {
        "#N/A", "#N/A N/A", "#NA", "-1.#IND", "-1.#QNAN", "-NaN", "-nan", "1.#IND", "1.#QNAN",
        "<NA>", "N/A", "NA", "NULL", "NaN", "None", "n/a", "nan", "null", "NAN",
    }
)  # fmt: skip
_INFINITY: Final = re.compile(r"[+-]?(?:inf|infinity)", re.IGNORECASE)
_OTHER_DELIMITERS: Final = ((";", "semicolons"), ("\t", "tabs"), ("|", "vertical bars"))
#: a physical line as ``io.StringIO(text, newline="")`` yields it (ended by LF, CR or CRLF)
_LINE: Final = re.compile(r"[^\r\n]*(?:\r\n?|\n)|[^\r\n]+")


@dataclass(frozen=True)
class ChemSubmission:
    """A parsed CHEM submission: raw U values aligned with ``track.instances``, and warnings."""

    controls: FloatArray  # (n_instances, 8); NaN = missing (0 in dynamics and cost)
    warnings: tuple[SubmissionWarning, ...]
    filename: str
    n_rows: int  # data rows read (duplicates included)


@dataclass
class _Tally:
    """Occurrences of one warning: how many, and the first few places."""

    count: int = 0
    locations: list[Location] = field(default_factory=list)

    def add(self, location: Location) -> None:
        self.count += 1
        if len(self.locations) < MAX_REPORTED:
            self.locations.append(location)


def _same(a: float, b: float) -> bool:
    """Equal values, NaN (missing) equal to NaN; 0.0 and -0.0 are the same number."""
    return a == b or (math.isnan(a) and math.isnan(b))


def _first_few(items: Sequence[str]) -> str:
    shown = ", ".join(items[:MAX_REPORTED])
    return shown + (", ..." if len(items) > MAX_REPORTED else "")


def _decode(data: bytes, filename: str) -> str:
    if data.startswith(codecs.BOM_UTF8):
        data = data[len(codecs.BOM_UTF8) :]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        line_start = data.rfind(b"\n", 0, exc.start) + 1
        hint = ""
        if data.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
            hint = " (it looks like UTF-16)"
        raise SubmissionError(
            "chem.not_utf8",
            f"byte 0x{data[exc.start]:02x} at line {line}, byte {exc.start - line_start + 1} of "
            f"the line is not valid UTF-8{hint}; save the file as UTF-8 (plain CSV)",
            Location(file=filename, row=line),
            byte_offset=exc.start,
        ) from None


def _too_many_columns(filename: str, line: int, max_columns: int) -> SubmissionError:
    return SubmissionError(
        "chem.too_many_columns",
        f"line {line} has more than {max_columns} fields; a submission needs {ID_COLUMN}, "
        "U1..U8 and perhaps a few more columns",
        Location(file=filename, row=line),
        limit=max_columns,
    )


def _records(
    text: str, filename: str, max_lines: int, max_columns: int
) -> Iterator[tuple[int, int, list[str]]]:
    """Non-blank CSV records with the physical lines they start and end on (1-based).

    A record wider than ``max_columns`` is refused: a line that starts a record and holds no
    quote is the whole record, so its commas are counted before the csv module splits it (a
    header of a million columns costs a count, not a million strings); any other record is
    measured once split.
    """
    nul = text.find("\0")
    if nul >= 0:
        line = text.count("\n", 0, nul) + 1
        raise SubmissionError(
            "chem.malformed_csv",
            f"line {line} contains a NUL character: this is not a text CSV file (a UTF-16 file "
            "must be saved as UTF-8)",
            Location(file=filename, row=line),
        )
    read = 0  # physical lines handed to the csv reader
    ended = 0  # the line the last record ended on

    def lines() -> Iterator[str]:
        nonlocal read
        for match in _LINE.finditer(text):
            physical = match.group()
            if (
                read == ended
                and read < max_lines
                and physical.count(",") >= max_columns
                and '"' not in physical
            ):
                raise _too_many_columns(filename, read + 1, max_columns)
            read += 1
            yield physical

    reader = csv.reader(lines())
    while True:
        start = ended + 1
        try:
            record = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            raise SubmissionError(
                "chem.malformed_csv",
                f"cannot read line {start} as CSV: {exc}",
                Location(file=filename, row=start),
            ) from None
        ended = reader.line_num
        if ended > max_lines:
            raise SubmissionError(
                "chem.too_many_lines",
                f"the file has more than {max_lines} lines; a submission needs one row per "
                "instance",
                Location(file=filename, row=max_lines + 1),
                limit=max_lines,
            )
        if len(record) > max_columns:
            raise _too_many_columns(filename, start, max_columns)
        if "".join(record).strip():  # a cell with content (a C-speed any(cell.strip()))
            yield start, ended, record


def _column_indices(
    header: list[str], line: int, filename: str, control_dim: int
) -> tuple[dict[str, list[int]], list[str]]:
    """Positions of the ID and U columns (all occurrences); raises when one is missing."""
    names = [h.strip() for h in header]
    required = [ID_COLUMN, *(f"U{j}" for j in range(1, control_dim + 1))]
    positions: dict[str, list[int]] = {name: [] for name in required}
    for i, name in enumerate(names):
        if name in positions:
            positions[name].append(i)
    missing = [name for name in required if not positions[name]]
    if missing:
        if len(header) == 1 or ID_COLUMN not in names:
            for delimiter, word in _OTHER_DELIMITERS:
                if delimiter in header[0]:
                    raise SubmissionError(
                        "chem.wrong_delimiter",
                        f"the header is separated by {word}, not commas; save the file as "
                        "comma-separated CSV (with '.' as the decimal point)",
                        Location(file=filename, row=line),
                        delimiter=delimiter,
                    )
        lower = {h.lower(): h for h in names}
        near = [lower[m.lower()] for m in missing if m.lower() in lower]
        hint = (
            f" (found {', '.join(repr(n) for n in near)}: names are case-sensitive)" if near else ""
        )
        raise SubmissionError(
            "chem.missing_columns",
            f"the header lacks the column(s) {', '.join(missing)}; a CHEM submission needs "
            f"{ID_COLUMN} and U1..U{control_dim}{hint}",
            Location(file=filename, row=line),
            missing=missing,
        )
    return positions, required


class _Cells:
    """Parses U cells; the first bad cell raises. Warnings are tallied only for rows that are kept."""

    def __init__(self, filename: str, clip: tuple[float, float]) -> None:
        self.filename = filename
        self.clip = clip
        self.tallies = {
            "chem.empty_value": _Tally(),
            "chem.nan_value": _Tally(),
            "chem.clipped": _Tally(),
        }

    def parse(self, raw: str, line: int, column: str) -> tuple[float, str | None]:
        """The value of one cell and the warning it earns (``None`` for a plain number)."""
        cell = raw.strip()
        if not cell:
            return math.nan, "chem.empty_value"
        if cell in NA_STRINGS:
            return math.nan, "chem.nan_value"
        try:
            value = float(cell)
        except ValueError:
            value = None
        if value is not None and math.isfinite(value) and "_" not in cell and cell.isascii():
            if self.clip[0] <= value <= self.clip[1]:
                return value, None
            return value, "chem.clipped"
        if value is not None and math.isnan(value):  # another spelling, e.g. "+nan", "nAn"
            return math.nan, "chem.nan_value"
        return math.nan, self._bad(cell, line, column, value)

    def _bad(self, cell: str, line: int, column: str, value: float | None) -> NoReturn:
        place = Location(file=self.filename, row=line, column=column)
        shown = cell if len(cell) <= 40 else cell[:37] + "..."
        if value is not None and math.isinf(value):
            why = "values must be finite" if _INFINITY.fullmatch(cell) else "too large to be finite"
            raise SubmissionError("chem.not_finite", f"{column} is {shown!r}: {why}", place)
        hint = " (use '.' as the decimal point)" if re.fullmatch(r"[+-]?\d*,\d+", cell) else ""
        raise SubmissionError(
            "chem.not_a_number", f"{column} is {shown!r}, not a number{hint}", place
        )

    def keep(self, notes: list[tuple[str, str]], line: int) -> None:
        for rule, column in notes:
            self.tallies[rule].add(Location(file=self.filename, row=line, column=column))

    def warnings(self) -> list[SubmissionWarning]:
        lo, hi = self.clip
        messages = {
            "chem.empty_value": "empty U value(s) count as 0 (no inflow, no cost)",
            "chem.nan_value": "U value(s) spelled as missing (nan, NA, ...) count as 0, like "
            "empty cells",
            "chem.clipped": f"U value(s) outside [{lo:g}, {hi:g}] are clipped in the dynamics; "
            "as in 2021 the first impulse interval's control cost uses the unclipped value",
        }
        return [
            SubmissionWarning(rule, f"{t.count} {messages[rule]}", t.count, tuple(t.locations))
            for rule, t in self.tallies.items()
            if t.count
        ]


def _too_large(filename: str, size: int | None, max_bytes: int) -> SubmissionError:
    shown = f"{size} bytes" if size is not None else f"more than {max_bytes} bytes"
    return SubmissionError(
        "chem.too_large",
        f"the file has {shown}, more than the limit of {max_bytes}",
        Location(file=filename),
        size=size,
        limit=max_bytes,
    )


def read_submission_file(path: Path, *, max_bytes: int = DEFAULT_MAX_BYTES) -> bytes:
    """The bytes of the CSV at ``path``, never more than ``max_bytes + 1`` read into memory.

    A file over the cap is rejected as ``chem.too_large`` before it is read, whatever it is (a
    huge file, a device such as ``/dev/zero``, a pipe), so a local ``lbd score chem`` is bounded
    like an upload. The result still goes through :func:`parse_submission`, which checks the cap
    again for callers that hold bytes.
    """
    with path.open("rb") as fh:
        size = path.stat().st_size if path.is_file() else None
        if size is not None and size > max_bytes:
            raise _too_large(path.name, size, max_bytes)
        data = fh.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise _too_large(path.name, size, max_bytes)
    return data


def _copies(at: list[int]) -> Callable[[list[str]], tuple[str, ...]] | None:
    """The cells of a column's repeats (all but the first position), fetched in one C call."""
    if len(at) < 2:
        return None
    if len(at) == 2:
        (index,) = at[1:]
        return lambda record: (record[index],)
    return operator.itemgetter(*at[1:])


def parse_submission(
    data: bytes,
    track: ChemTrack,
    *,
    filename: str = "submission.csv",
    max_bytes: int = DEFAULT_MAX_BYTES,
    max_lines: int = DEFAULT_MAX_LINES,
    max_columns: int = DEFAULT_MAX_COLUMNS,
) -> ChemSubmission:
    """Parse the bytes of a CHEM CSV for ``track``; raises :class:`SubmissionError` on bad input."""
    if len(data) > max_bytes:
        raise _too_large(filename, len(data), max_bytes)
    text = _decode(data, filename)
    records = _records(text, filename, max_lines, max_columns)
    header_record = next(records, None)
    if header_record is None:
        raise SubmissionError(
            "chem.empty_file", "the file is empty (no line with content)", Location(file=filename)
        )
    header_line, _, header = header_record
    dim = track.control_dim
    positions, required = _column_indices(header, header_line, filename, dim)
    u_names = required[1:]
    id_at = positions[ID_COLUMN][0]
    id_copies = _copies(positions[ID_COLUMN])
    u_columns = [(name, positions[name][0], _copies(positions[name])) for name in u_names]
    cells = _Cells(filename, track.control_clip)
    known = track.instance_by_id
    rows_of: dict[str, tuple[int, list[float]]] = {}
    unknown: list[tuple[str, int]] = []
    duplicates = _Tally()
    n_rows = 0
    for line, last_line, record in records:
        n_rows += 1
        if len(record) != len(header):
            spans = ""
            if last_line > line:
                spans = f" (a quoted field runs from line {line} to line {last_line}: unbalanced quote?)"
            raise SubmissionError(
                "chem.field_count",
                f"line {line} has {len(record)} fields, the header has {len(header)}{spans}",
                Location(file=filename, row=line),
                fields=len(record),
                expected=len(header),
            )
        raw_id = record[id_at]
        ids = {raw_id.strip()}
        if id_copies is not None:
            ids.update(raw.strip() for raw in set(id_copies(record)) - ids)
        if len(ids) > 1:
            raise SubmissionError(
                "chem.conflicting_columns",
                f"the {ID_COLUMN} columns disagree on line {line}",
                Location(file=filename, row=line, column=ID_COLUMN),
            )
        (inst_id,) = ids
        if not inst_id:
            raise SubmissionError(
                "chem.empty_id", f"line {line} has no {ID_COLUMN}",
                Location(file=filename, row=line, column=ID_COLUMN),
            )  # fmt: skip
        u: list[float] = []
        notes: list[tuple[str, str]] = []
        for name, first, copies in u_columns:
            raw = record[first]
            value, note = cells.parse(raw, line, name)
            u.append(value)
            if note:
                notes.append((note, name))
            if copies is None:
                continue
            others = copies(record)
            if others.count(raw) == len(others):
                continue  # spelled alike, so parsed alike (the common case, compared in C)
            for other in dict.fromkeys(others):  # each spelling once, in the order they appear
                again, _ = cells.parse(other, line, name)
                if not _same(again, value):
                    raise SubmissionError(
                        "chem.conflicting_columns",
                        f"column {name} appears more than once and its copies differ on line "
                        f"{line} ({raw.strip()!r} vs {other.strip()!r})",
                        Location(file=filename, row=line, column=name),
                    )
        if inst_id not in known:
            unknown.append((inst_id, line))
            continue
        if inst_id in rows_of:
            first_line, first_u = rows_of[inst_id]
            differs = [j for j in range(dim) if not _same(first_u[j], u[j])]
            if differs:
                j = differs[0]
                raise SubmissionError(
                    "chem.conflicting_duplicate",
                    f"ID {inst_id} is on line {first_line} and line {line} with different "
                    f"values ({u_names[j]}: {first_u[j]!r} vs {u[j]!r}); keep one row per ID",
                    Location(file=filename, row=line, column=u_names[j]),
                    id=inst_id,
                    first_row=first_line,
                )
            duplicates.add(Location(file=filename, row=line))
            continue
        rows_of[inst_id] = (line, u)
        cells.keep(notes, line)
    if n_rows == 0:
        raise SubmissionError(
            "chem.no_rows",
            "the file has a header but no data rows",
            Location(file=filename, row=header_line),
        )
    if unknown:
        hint = ""
        if any(i + "!" in known for i, _ in unknown):
            hint = " (IDs end with '!': keep the ID column as text, exactly as in the template)"
        raise SubmissionError(
            "chem.unknown_ids",
            f"{len(unknown)} row(s) have IDs that are not instances of this competition: "
            f"{_first_few([f'{i} (line {ln})' for i, ln in unknown])}{hint}",
            Location(file=filename, row=unknown[0][1], column=ID_COLUMN),
            count=len(unknown),
            ids=[i for i, _ in unknown[:MAX_REPORTED]],
        )
    missing = [inst.id for inst in track.instances if inst.id not in rows_of]
    if missing:
        raise SubmissionError(
            "chem.missing_ids",
            f"{len(missing)} of the {len(track.instances)} instance IDs have no row (all are "
            f"required, in every phase): {_first_few(missing)}",
            Location(file=filename, column=ID_COLUMN),
            count=len(missing),
            ids=missing[:MAX_REPORTED],
        )
    controls: FloatArray = np.array(
        [rows_of[inst.id][1] for inst in track.instances], dtype=np.float64
    ).reshape(len(track.instances), dim)
    controls.setflags(write=False)
    warnings = cells.warnings()
    if duplicates.count:
        warnings.append(
            SubmissionWarning(
                "chem.duplicate_rows",
                f"{duplicates.count} row(s) repeat an ID with identical U values; each ID is "
                "scored once",
                duplicates.count,
                tuple(duplicates.locations),
            )
        )
    repeated = [name for name in required if len(positions[name]) > 1]
    if repeated:
        warnings.append(
            SubmissionWarning(
                "chem.repeated_column",
                f"column(s) {', '.join(repeated)} appear more than once; the copies agree on "
                "every row and are ignored",
                len(repeated),
                tuple(Location(file=filename, row=header_line, column=c) for c in repeated),
            )
        )
    return ChemSubmission(controls, tuple(warnings), filename, n_rows)


def find_submission_file(directory: Path) -> Path:
    """The CSV the 2021 scorer read from a submission directory: the first ``*.csv``, sorted, recursive."""
    found = sorted((p for p in directory.rglob("*.csv") if p.is_file()), key=lambda p: p.as_posix())
    if not found:
        raise SubmissionError(
            "chem.no_csv_file",
            f"no .csv file in the submission directory {directory.name}",
            Location(file=directory.name),
        )
    return found[0]
