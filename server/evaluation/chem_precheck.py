"""A fast, conservative acceptance test for clean CHEM CSVs, run before the full parser.

The API validates every upload synchronously; the full parser
(:func:`simulators.chem.submission.parse_submission`) handles every oddity real files have and
names the rule and place of any error, at about 5 ms per 600-row file in Python's csv module. Most
uploads are plain: ASCII, LF line ends, no quotes, no blanks, unique column names, every ID once,
every U value an ordinary finite number inside the control box. For such a file the full parser
accepts it without a single warning, and :func:`is_clean` proves that in a fraction of the time
with a few whole-string operations.

:func:`is_clean` answers only "certainly accepted with no warnings" (True) or "not sure" (False);
on False the caller runs the full parser, which accepts with warnings or rejects with the precise
error. So the precheck can never change a decision, a warning or an error message; tests hold it
to that on clean files and on thousands of mutated ones.
"""

from __future__ import annotations

from itertools import repeat

import numpy as np

from simulators.bundle import ChemTrack
from simulators.chem.submission import DEFAULT_MAX_COLUMNS, DEFAULT_MAX_LINES, ID_COLUMN

#: printable ASCII without the space, and the line feed: what a clean file is made of
_CLEAN_BYTES = bytes(range(0x21, 0x7F)) + b"\n"
#: Python's csv module refuses longer fields by default (``csv.field_size_limit()``)
_FIELD_LIMIT = 131072


def is_clean(
    data: bytes, track: ChemTrack, *, max_bytes: int, max_lines: int = DEFAULT_MAX_LINES
) -> bool:
    """True only if the full parser would accept ``data`` for ``track`` with no warning."""
    if not data or len(data) > max_bytes:
        return False
    first_line_end = data.find(b"\n")
    if data.count(b",", 0, first_line_end if first_line_end >= 0 else len(data)) >= (
        DEFAULT_MAX_COLUMNS
    ):
        return False  # far too wide a header: the parser refuses it without reading on
    if data.translate(None, _CLEAN_BYTES) or b'"' in data:
        return False  # control characters, spaces, non-ASCII (BOM, UTF-8), CR, NUL, quotes
    text = data.decode("ascii")
    lines = text.split("\n")
    if lines[-1] == "":
        lines.pop()
    if len(lines) < 2 or len(lines) > max_lines or not all(lines):
        return False  # blank lines (skipped by the parser) and oversize files: let it judge
    if max(map(len, lines)) >= _FIELD_LIMIT:
        return False
    header = lines[0].split(",")
    n = len(header)
    if len(set(header)) != n:
        return False  # repeated columns
    dim = track.control_dim
    u_names = [f"U{j}" for j in range(1, dim + 1)]
    try:
        id_at = header.index(ID_COLUMN)
        u_at = [header.index(name) for name in u_names]
    except ValueError:
        return False
    rows = lines[1:]
    commas = n - 1
    if set(map(str.count, rows, repeat(","))) != {commas}:  # every row as wide (counted in C)
        return False
    cells = ",".join(rows).split(",")
    ids = cells[id_at::n]
    known = track.instance_by_id
    if len(ids) != len(track.instances) or len(set(ids)) != len(ids):
        return False  # missing or repeated IDs
    if not known.keys() >= set(ids):
        return False
    u_cells = [cell for at in u_at for cell in cells[at::n]]
    if "_" in "".join(u_cells):
        return False  # float() accepts "1_0"; the parser does not
    try:
        values = np.fromiter(map(float, u_cells), dtype=np.float64, count=len(u_cells))
    except ValueError:
        return False  # empty cells, NA spellings, not numbers
    lo, hi = track.control_clip
    if not np.isfinite(values).all():
        return False  # nan, inf
    return bool(values.min() >= lo and values.max() <= hi)  # else clipped: a warning
