"""Write the CHEM corpus: odd and broken submissions derived from the real 2021 files, and cases.json.

Run from the repository root: ``.venv/bin/python tests/corpus/chem/make_corpus.py``. Every file is
built from the bundle's submission template or the prize winner's (Ajoo's) file by one deliberate
change, and its expected outcome (the error rule and where, or the warnings and the parsed
controls) is written next to it in ``cases.json``; ``tests/simulators/chem/test_chem_corpus.py``
checks every case. Files that must be big (over the upload cap) are built by the test instead.
The outcomes are written from the definitions below, never from running the parser.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
BUNDLE = HERE.parents[2] / "bundles" / "lbd2021" / "chem"
TEMPLATE = (BUNDLE / "starter_kit" / "submission_template.csv").read_text()
AJOO = (BUNDLE / "prize_winners" / "1_Ajoo" / "submission.csv").read_text()
U = [f"U{j}" for j in range(1, 9)]


def rows_of(text: str) -> tuple[list[str], list[list[str]]]:
    rows = list(csv.reader(io.StringIO(text)))
    return rows[0], rows[1:]


def write_csv(header: list[str], rows: list[list[str]], **kwargs: Any) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator=kwargs.pop("lineterminator", "\n"), **kwargs)
    w.writerow(header)
    w.writerows(rows)
    return out.getvalue()


T_HEADER, T_ROWS = rows_of(TEMPLATE)
A_HEADER, A_ROWS = rows_of(AJOO)
IDS = [r[0] for r in T_ROWS]
A_U = [[r[A_HEADER.index(u)] for u in U] for r in A_ROWS]


def compact(values: list[list[str]] | None = None, ids: list[str] | None = None) -> tuple[list[str], list[list[str]]]:
    """``ID, U1..U8`` rows for all 600 instances (values default to "0")."""
    ids = ids or IDS
    values = values or [["0"] * 8 for _ in ids]
    return ["ID", *U], [[i, *v] for i, v in zip(ids, values, strict=True)]


cases: list[dict[str, Any]] = []
files: dict[str, bytes] = {}


def case(name: str, data: bytes | None, expect: dict[str, Any], note: str) -> None:
    entry: dict[str, Any] = {"name": name, "note": note, **expect}
    if data is not None:
        entry["file"] = name
        files[name] = data
    cases.append(entry)


def error(rule: str, row: int | None = None, column: str | None = None, **more: Any) -> dict[str, Any]:
    location = {k: v for k, v in (("row", row), ("column", column)) if v is not None}
    return {"expect": "error", "rule": rule, "location": location, **more}


def ok(warnings: list[dict[str, Any]], base: str, cells: list[list[Any]] | None = None) -> dict[str, Any]:
    return {"expect": "ok", "warnings": warnings, "controls": {"base": base, "cells": cells or []}}


def head(text: str, n: int) -> str:
    return "".join(text.splitlines(keepends=True)[:n])


# ------------------------------------------------------------------ errors, in the order checked
case("too_large", None, {"build": "oversize", **error("chem.too_large")},
     "Ajoo's file repeated past the default upload cap (built by the test)")
case("small_cap.csv", AJOO[:3000].encode(), {"max_bytes": 2048, **error("chem.too_large", details={"limit": 2048})},
     "a small file checked against a small cap")
case("blank_flood", None, {"build": "blank_flood", **error("chem.too_many_lines", row=100_001)},
     "a header and then 8 MB of empty lines (built by the test): stopped at the line cap")
h, r = compact()
case("small_line_cap.csv", write_csv(h, r).encode(),
     {"max_lines": 100, **error("chem.too_many_lines", row=101, details={"limit": 100})},
     "a real-sized file checked against a small line cap")
case("wide_header", None, {"build": "wide", **error("chem.too_many_columns", row=1, details={"limit": 1000})},
     "a header of a million columns (built by the test): refused before the line is split")
case("wide_quoted.csv", write_csv(T_HEADER, T_ROWS[:3], quoting=csv.QUOTE_ALL).encode(),
     {"max_columns": 20, **error("chem.too_many_columns", row=1, details={"limit": 20})},
     "the template's 27 columns, every name quoted, against a cap of 20: measured once split")
h, r = compact()
wide_blank = write_csv(h, r).splitlines(keepends=True)
wide_blank.insert(4, "," * 25 + "\n")
case("wide_blank_line.csv", "".join(wide_blank).encode(),
     {"max_columns": 20, **error("chem.too_many_columns", row=5, details={"limit": 20})},
     "a line of 26 empty fields (blank, so otherwise skipped) among 9-column rows, cap 20")
lines = head(TEMPLATE, 6).splitlines(keepends=True)
lines[3] = lines[3].replace("system_01", "syst\u00e9m_01")
case("latin1_byte.csv", "".join(lines).encode("latin-1"), error("chem.not_utf8", row=4),
     "the template saved as Latin-1 with an accented letter on line 4")
case("utf16.csv", head(TEMPLATE, 4).encode("utf-16"), error("chem.not_utf8", row=1, message_contains=["UTF-16"]),
     "the template saved as UTF-16 (Excel 'Unicode text')")
case("utf16_no_bom.csv", head(TEMPLATE, 4).encode("utf-16-le"), error("chem.malformed_csv", row=1),
     "UTF-16 without a byte-order mark decodes as UTF-8 full of NUL characters")
case("empty.csv", b"", error("chem.empty_file"), "zero bytes")
case("blank_lines.csv", b"\r\n   \n\n,,,\n", error("chem.empty_file"), "only blank lines and empty cells")
case("header_only.csv", head(TEMPLATE, 1).encode(), error("chem.no_rows", row=1), "the template's header line alone")
semi = head(TEMPLATE, 6).replace(",", ";").replace(".", ",")
case("semicolons.csv", semi.encode(), error("chem.wrong_delimiter", row=1, details={"delimiter": ";"}),
     "European Excel export: ';' separators and decimal commas")
case("tabs.csv", head(TEMPLATE, 6).replace(",", "\t").encode(),
     error("chem.wrong_delimiter", row=1, details={"delimiter": "\t"}), "tab-separated")
h, r = rows_of(head(AJOO, 6))
keep = [i for i, c in enumerate(h) if c != "U8"]
case("missing_u8.csv", write_csv([h[i] for i in keep], [[x[i] for i in keep] for x in r]).encode(),
     error("chem.missing_columns", row=1, details={"missing": ["U8"]}), "the U8 column deleted")
case("lowercase_id.csv", head(AJOO, 6).replace("ID,", "id,", 1).encode(),
     error("chem.missing_columns", row=1, details={"missing": ["ID"]}, message_contains=["'id'"]),
     "the ID column renamed 'id'")
case("no_header.csv", "".join(AJOO.splitlines(keepends=True)[1:6]).encode(),
     error("chem.missing_columns", row=1), "data rows without the header line")
lines = head(AJOO, 6).splitlines(keepends=True)
lines[4] = lines[4].rstrip("\n") + ",0.5\n"
case("extra_field.csv", "".join(lines).encode(), error("chem.field_count", row=5, details={"fields": 28, "expected": 27}),
     "one row with an extra trailing value")
lines = head(AJOO, 6).splitlines(keepends=True)
lines[3] = lines[3].replace(",0.0,", ',"0.0,', 1)
case("unbalanced_quote.csv", "".join(lines).encode(), error("chem.field_count", row=4, message_contains=["unbalanced quote"]),
     "an opening quote that is never closed swallows the rest of the file")
h, r = rows_of(head(AJOO, 6))
r[1][0] = ""
case("empty_id.csv", write_csv(h, r).encode(), error("chem.empty_id", row=3, column="ID"), "the ID of line 3 is empty")
h, r = rows_of(head(AJOO, 6))
r[1][0] = r[1][0].rstrip("!")
case("id_without_bang.csv", write_csv(h, r).encode(),
     error("chem.unknown_ids", row=3, column="ID", details={"count": 1}, message_contains=["end with '!'"]),
     "the trailing '!' of an ID lost (the ID column read as a number)")
h, r = rows_of(head(AJOO, 6))
r[0][0], r[3][0] = "123456789!", "987654321!"
case("unknown_ids.csv", write_csv(h, r).encode(),
     error("chem.unknown_ids", row=2, column="ID", details={"count": 2, "ids": ["123456789!", "987654321!"]}),
     "two made-up IDs")
h, r = compact()
dropped = [0, 300, 599]
case("missing_ids.csv", write_csv(h, [x for i, x in enumerate(r) if i not in dropped]).encode(),
     error("chem.missing_ids", column="ID", details={"count": 3, "ids": [IDS[i] for i in dropped]}),
     "three instances left out")
h, r = rows_of(head(AJOO, 6))
dup = list(r[0])
dup[h.index("U3")] = "1.5"
case("conflicting_duplicate.csv", write_csv(h, [*r, dup]).encode(),
     error("chem.conflicting_duplicate", row=7, column="U3", details={"first_row": 2, "id": IDS[0]}),
     "the first instance repeated on line 7 with a different U3")
h, r = rows_of(head(AJOO, 6))
r[2][h.index("U3")] = "abc"
case("not_a_number.csv", write_csv(h, r).encode(), error("chem.not_a_number", row=4, column="U3"), "'abc' in U3")
h, r = rows_of(head(AJOO, 6))
r[1][h.index("U1")] = "0,5"
case("decimal_comma.csv", write_csv(h, r).encode(),
     error("chem.not_a_number", row=3, column="U1", message_contains=["decimal point"]),
     "a quoted decimal comma in a comma-separated file")
h, r = rows_of(head(AJOO, 6))
r[3][h.index("U5")] = "1_000"
case("underscore_number.csv", write_csv(h, r).encode(), error("chem.not_a_number", row=5, column="U5"),
     "Python accepts 1_000 as a float; a CSV number does not")
h, r = rows_of(head(AJOO, 6))
r[0][h.index("U8")] = "-inf"
case("infinite.csv", write_csv(h, r).encode(), error("chem.not_finite", row=2, column="U8"), "-inf in U8")
h, r = rows_of(head(AJOO, 6))
r[4][h.index("U2")] = "1e999"
case("overflow.csv", write_csv(h, r).encode(), error("chem.not_finite", row=6, column="U2"), "a number too large for a double")
h, r = rows_of(head(AJOO, 6))
h2 = [*h, "U1"]
r2 = [[*x, x[h.index("U1")]] for x in r]
r2[1][-1] = "0.25"
case("conflicting_columns.csv", write_csv(h2, r2).encode(), error("chem.conflicting_columns", row=3, column="U1"),
     "U1 appears twice and the copies differ on line 3")

# ------------------------------------------------------------------ accepted, with warnings
case("template", None, {"source": "bundle:chem/starter_kit/submission_template.csv",
     **ok([{"rule": "chem.empty_value", "count": 4800, "first": {"row": 2, "column": "U1"}}], "nan")},
     "the unmodified submission template: every U empty, all count as 0")
h = ["", *reversed(U), "System", "ID", "t"]
r = [[str(i), *reversed(A_U[i]), A_ROWS[i][1], IDS[i], "0.0"] for i in range(600)]
text = write_csv(h, r, quoting=csv.QUOTE_ALL, lineterminator="\r\n")
case("ajoo_reordered_quoted_bom_crlf.csv", b"\xef\xbb\xbf" + text.encode(), ok([], "ajoo"),
     "Ajoo's values: unnamed index column, reversed U columns, ID in the middle, every field quoted, "
     "UTF-8 BOM, CRLF line ends")
# one accepted variation each, on Ajoo's file (ID first, so that a BOM left in place would hide it)
case("bom.csv", b"\xef\xbb\xbf" + AJOO.encode(), ok([], "ajoo"),
     "Ajoo's file with a UTF-8 byte-order mark (Excel 'CSV UTF-8'); its first column is ID")
case("crlf.csv", write_csv(A_HEADER, A_ROWS, lineterminator="\r\n").encode(), ok([], "ajoo"),
     "Ajoo's file with Windows (CRLF) line ends")
h = [*A_HEADER, "note"]
r = [[*x, f'{x[1]}, rep {i % 50}: "tuned"'] for i, x in enumerate(A_ROWS)]
case("quoted_fields.csv", write_csv(h, r, quoting=csv.QUOTE_ALL).encode(), ok([], "ajoo"),
     "Ajoo's file with every field quoted and an extra text column holding commas and quotes")
h = ["", *A_HEADER]
r = [[str(i), *x] for i, x in enumerate(A_ROWS)]
case("index_column.csv", write_csv(h, r).encode(), ok([], "ajoo"),
     "Ajoo's file as pandas' to_csv() writes it: an unnamed leading index column")
order = sorted(range(len(A_HEADER)), key=lambda i: (A_HEADER[i] == "ID", A_HEADER[i][::-1]))
h = [A_HEADER[i] for i in order]
r = [[x[i] for i in order] for x in sorted(A_ROWS, key=lambda x: x[0])]
case("reordered.csv", write_csv(h, r).encode(), ok([], "ajoo"),
     "Ajoo's file with its columns shuffled (ID last, U columns apart) and its rows sorted by ID")
h, r = compact()
body = write_csv(h, r).splitlines(keepends=True)
spaced = ["  " + line.replace(",", " , ") for line in body]
spaced.insert(100, "\n")
spaced.insert(300, " , , , , , , , , \n")
case("whitespace_blank_lines.csv", ("".join(spaced) + "\n\n").encode(), ok([], "zeros"),
     "spaces around every cell, a blank line and a line of empty cells inside, trailing blank lines")
h, r = compact()
case("cr_line_ends.csv", write_csv(h, r, lineterminator="\r").encode(), ok([], "zeros"), "classic Mac line ends")
ints = [[str(round(float(v))) for v in row] for row in A_U]
floats = [[f"{round(float(v))}.0" for v in row] for row in A_U]
case("integers.csv", write_csv(*compact(ints)).encode(), ok([], "like:integers_as_floats.csv"),
     "Ajoo's values rounded and written as integers (the 2021 evaluator crashed on such a file)")
case("integers_as_floats.csv", write_csv(*compact(floats)).encode(), ok([], "rounded_ajoo"),
     "the same values written as floats")
vals = [["0"] * 8 for _ in IDS]
vals[0][0], vals[8][4], vals[298][7], vals[599][2] = "nan", "NaN", "NA", "null"
case("nan_spelled.csv", write_csv(*compact(vals)).encode(),
     ok([{"rule": "chem.nan_value", "count": 4, "first": {"row": 2, "column": "U1"}}], "zeros",
        [[0, 0, None], [8, 4, None], [298, 7, None], [599, 2, None]]),
     "missing values spelled nan, NaN, NA, null: treated like empty cells")
vals = [["0"] * 8 for _ in IDS]
vals[1][1], vals[398][6], vals[3][3] = "12.5", "-15", "10.0"
case("clipped.csv", write_csv(*compact(vals)).encode(),
     ok([{"rule": "chem.clipped", "count": 2, "first": {"row": 3, "column": "U2"}}], "zeros",
        [[1, 1, 12.5], [398, 6, -15.0], [3, 3, 10.0]]),
     "two values outside [-10, 10] (kept raw, clipped in the dynamics); 10.0 itself is inside")
h, r = compact()
extra = [[IDS[5], *["0.0"] * 8], [IDS[5], *["-0"] * 8], [IDS[77], *["0"] * 8]]
case("duplicate_rows.csv", write_csv(h, [*r, *extra]).encode(),
     ok([{"rule": "chem.duplicate_rows", "count": 3, "first": {"row": 602}}], "zeros"),
     "three repeated rows with identical values (0.0, -0 and 0 are the same number)")
h, r = compact()
case("repeated_columns.csv", write_csv([*h, "U1", "ID"], [[*x, x[1], x[0]] for x in r]).encode(),
     ok([{"rule": "chem.repeated_column", "count": 2, "first": {"row": 1, "column": "ID"}}], "zeros"),
     "ID and U1 appear twice with identical values")
vals = [["0"] * 8 for _ in IDS]
vals[10][2] = ""
case("one_empty_cell.csv", write_csv(*compact(vals)).encode(),
     ok([{"rule": "chem.empty_value", "count": 1, "first": {"row": 12, "column": "U3"}}], "zeros", [[10, 2, None]]),
     "one cell left empty")

if __name__ == "__main__":
    for old in HERE.glob("*.csv"):
        old.unlink()
    for name, data in files.items():
        (HERE / name).write_bytes(data)
    (HERE / "cases.json").write_text(json.dumps({"cases": cases}, indent=1, ensure_ascii=True) + "\n")
    print(f"{len(cases)} cases, {len(files)} files, {sum(map(len, files.values()))} bytes")
