"""A fast, conservative acceptance test for clean CHEM CSVs, run before the full parser.

The API validates every upload synchronously; the full parser
(:func:`simulators.chem.submission.parse_submission`) handles every oddity real files have and
names the rule and place of any error, at about 5 ms per 600-row file in Python's csv module. Most
uploads are plain: ASCII, LF line ends, no quotes, no blanks, unique column names, every ID once,
every U value an ordinary finite number inside the control box. For such a file the full parser
accepts it without a single warning, and :func:`is_clean` proves that in a fraction of the time.

First on the bytes, with no Python object per cell (about 1 ms for Ajoo's 600 rows instead of
3-4 ms): the positions of the line feeds and commas give every field's bounds, the IDs are
compared as bytes, and a U cell that is a plain decimal (sign, digits, one point, a negative
exponent) with at most D integer digits, where 10**D fits in the control box, is inside the
box whatever its digits, so it needs no conversion. A file with any other number (a wider
integer part, a positive exponent, letters) goes to the string path: a Python string per cell
and ``float()`` per U value.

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
    fast = _plain_decimals(data, track, max_bytes=max_bytes, max_lines=max_lines)
    if fast is not None:
        return fast
    return _by_strings(data, track, max_bytes=max_bytes, max_lines=max_lines)


def _by_strings(data: bytes, track: ChemTrack, *, max_bytes: int, max_lines: int) -> bool:
    """:func:`is_clean` with a Python string per cell and ``float()`` per U cell (any number
    syntax: exponents, wide integer parts)."""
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


_LF = 10
_COMMA = 44
_DOT = 46
_PLUS = 43
_MINUS = 45
_E = 101
_UPPER_E = 69
#: a track's IDs as bytes, by the track's identity (a process serves one or two bundles)
_IDS: dict[int, tuple[ChemTrack, frozenset[bytes]]] = {}


def _known_ids(track: ChemTrack) -> frozenset[bytes]:
    cached = _IDS.get(id(track))
    if cached is not None and cached[0] is track:
        return cached[1]
    ids = frozenset(key.encode("utf-8") for key in track.instance_by_id)
    if len(_IDS) >= 8:
        _IDS.clear()
    _IDS[id(track)] = (track, ids)
    return ids


def _integer_digits(track: ChemTrack) -> int:
    """The most integer digits a plain decimal may have to be inside the control box whatever
    its fraction: D with 10**D <= min(-low, high) (0: the box is narrower than [-1, 1])."""
    lo, hi = track.control_clip
    bound = min(-lo, hi)
    digits = 0
    while 10.0 ** (digits + 1) <= bound:
        digits += 1
    return digits


def _plain_decimals(
    data: bytes, track: ChemTrack, *, max_bytes: int, max_lines: int
) -> bool | None:
    """:func:`is_clean` on the bytes, with no Python object per cell: False where the string
    path would say False too (the same whole-file checks), True for a clean file whose every U cell is a plain decimal (an
    optional sign, digits with at most one point, no exponent) with few enough integer digits to
    be inside the control box whatever its value -- what ``float()`` accepts, finite and not
    clipped, so no conversion is needed -- and None (not sure) otherwise.

    The positions of the line feeds and commas give every field's bounds; the IDs are compared
    as bytes; a U cell is checked by where the bytes that are not digits or points fall in it.
    """
    if not data or len(data) > max_bytes:
        return False
    digits = _integer_digits(track)
    if digits == 0:
        return None
    first_line_end = data.find(b"\n")
    if data.count(b",", 0, first_line_end if first_line_end >= 0 else len(data)) >= (
        DEFAULT_MAX_COLUMNS
    ):
        return False  # far too wide a header: the parser refuses it without reading on
    if data.translate(None, _CLEAN_BYTES) or b'"' in data:
        return False  # control characters, spaces, non-ASCII (BOM, UTF-8), CR, NUL, quotes
    if not data.endswith(b"\n"):
        data += b"\n"  # the last line ends where the file does
    raw = np.frombuffer(data, dtype=np.uint8)
    ends = np.flatnonzero(raw == _LF)  # each line's line feed
    n_lines = len(ends)
    if n_lines < 2 or n_lines > max_lines:
        return False
    starts = np.empty_like(ends)
    starts[0] = 0
    starts[1:] = ends[:-1] + 1
    lengths = ends - starts
    if int(lengths.min()) == 0 or int(lengths.max()) >= _FIELD_LIMIT:
        return False  # blank lines (skipped by the parser) and oversize fields: let it judge
    header = data[: int(ends[0])].decode("ascii").split(",")
    n = len(header)
    if len(set(header)) != n:
        return False  # repeated columns
    try:
        id_at = header.index(ID_COLUMN)
        u_at = [header.index(f"U{j}") for j in range(1, track.control_dim + 1)]
    except ValueError:
        return False
    rows = n_lines - 1
    if rows != len(track.instances):
        return False  # missing or repeated IDs
    commas = np.flatnonzero(raw == _COMMA)
    if len(commas) != n_lines * (n - 1):
        return False  # some row is wider or narrower than the header
    if n > 1:
        per_line = np.diff(np.searchsorted(commas, ends), prepend=0)
        if bool((per_line != n - 1).any()):
            return False
    # bounds[i, j]: the delimiter before field j of line i; bounds[i, j + 1]: the one after it
    bounds = np.empty((n_lines, n + 1), dtype=np.int64)
    bounds[:, 0] = starts - 1
    bounds[:, 1:n] = commas.reshape(n_lines, n - 1)
    bounds[:, n] = ends
    data_rows = bounds[1:]
    id_from = (data_rows[:, id_at] + 1).tolist()
    id_to = data_rows[:, id_at + 1].tolist()
    ids = {data[a:b] for a, b in zip(id_from, id_to, strict=True)}
    if len(ids) != rows or not ids <= _known_ids(track):
        return False  # repeated, unknown or empty IDs
    cell_from = (data_rows[:, u_at] + 1).ravel()  # a U cell's first byte
    cell_to = data_rows[:, [at + 1 for at in u_at]].ravel()  # the delimiter after it
    # the bytes that are neither digits nor points (delimiters included, so every cell's end
    # is among them): a plain decimal has none before its end but a leading sign and "e-"
    other = np.flatnonzero(((raw - np.uint8(48)) > 9) & (raw != _DOT))
    last = len(other) - 1  # the final line feed
    k = np.searchsorted(other, cell_from)
    lead = raw[cell_from]
    signed = (other[k] == cell_from) & ((lead == _PLUS) | (lead == _MINUS))
    body_from = cell_from + signed
    k = k + signed  # a sign is itself in ``other``: the body's first such byte is the next one
    at = other[k]  # the first such byte of the number: its end, or an exponent's "e"
    exponent = at != cell_to
    if bool(exponent.any()):
        minus = other[np.minimum(k + 1, last)]
        after = other[np.minimum(k + 2, last)]
        negative = (
            ((raw[at] == _E) | (raw[at] == _UPPER_E))
            & (minus == at + 1)
            & (raw[np.minimum(at + 1, len(raw) - 1)] == _MINUS)
            & (after == cell_to)
            & (at + 2 < cell_to)
        )
        if not bool((negative | ~exponent).all()):
            return None  # letters (nan, inf), "_", a second sign, "e+5", empty cells, "1e-"...
    mantissa_to = at  # a negative exponent only makes the number smaller
    dots = np.flatnonzero(raw == _DOT)
    dot_k = np.searchsorted(dots, body_from)
    dots_in = np.searchsorted(dots, cell_to) - dot_k
    if bool((dots_in > 1).any()):
        return None  # "1.2.3": float() refuses it, the parser will say so
    has_dot = dots_in == 1
    point = dots[np.minimum(dot_k, len(dots) - 1)] if len(dots) else cell_to
    point = np.where(has_dot, point, mantissa_to)
    if bool((point > mantissa_to).any()):
        return None  # a point in the exponent
    if bool(((point - body_from) > digits).any()):
        return None  # a wider integer part: maybe outside the box, let float() say
    if bool(((mantissa_to - body_from - has_dot) < 1).any()):
        return None  # no digit before the exponent or the end ("-", ".", "e-5")
    return True
