"""The CHEM precheck never changes a decision: whenever it says "clean", the full parser accepts
the file with no warning -- on the corpus of real and hostile files and on thousands of random
mutations of clean ones; and clean real files do take the fast path."""

from __future__ import annotations

import functools
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from server.evaluation.chem_precheck import _by_strings, _plain_decimals, is_clean
from server.evaluation.validate import check_chem
from simulators.bundle import Bundle, load_bundle
from simulators.chem.submission import DEFAULT_MAX_LINES, parse_submission
from simulators.errors import SubmissionError

ROOT = Path(__file__).resolve().parents[2]
BUNDLE_PATH = ROOT / "bundles" / "lbd2021"
CORPUS = sorted((ROOT / "tests" / "corpus" / "chem").glob("*.csv"))
WINNERS = sorted((BUNDLE_PATH / "chem" / "prize_winners").glob("*/*.csv"))
MAX = 8 * 1024 * 1024


@functools.cache
def bundle() -> Bundle:
    return load_bundle(BUNDLE_PATH)


def full_parse_is_clean(data: bytes) -> bool:
    """What the precheck claims to know: accepted by the parser, with no warning at all."""
    try:
        parsed = parse_submission(data, bundle().chem, filename="x.csv", max_bytes=MAX)
    except SubmissionError:
        return False
    return not parsed.warnings


@pytest.mark.parametrize("path", CORPUS + WINNERS, ids=lambda p: p.name)
def test_precheck_agrees_with_the_parser_on_the_corpus(path: Path) -> None:
    data = path.read_bytes()
    if is_clean(data, bundle().chem, max_bytes=MAX):
        assert full_parse_is_clean(data)


def test_the_prize_winners_take_the_fast_path() -> None:
    assert WINNERS
    fast = [
        p.parent.name for p in WINNERS if is_clean(p.read_bytes(), bundle().chem, max_bytes=MAX)
    ]
    assert fast == [p.parent.name for p in WINNERS]  # every prize winner is a plain file


def test_check_chem_gives_the_same_answer_both_ways() -> None:
    ajoo = (BUNDLE_PATH / "chem" / "prize_winners" / "1_Ajoo" / "submission.csv").read_bytes()
    assert is_clean(ajoo, bundle().chem, max_bytes=MAX)
    fast = check_chem(bundle(), ajoo, filename="s.csv", max_bytes=MAX)
    assert (fast.info, fast.warnings) == ({"kind": "chem_csv"}, [])
    assert full_parse_is_clean(ajoo)
    assert not is_clean(ajoo, bundle().chem, max_bytes=len(ajoo) - 1)  # the size cap holds


# ------------------------------------------------------------------------------ mutations

AJOO = (BUNDLE_PATH / "chem" / "prize_winners" / "1_Ajoo" / "submission.csv").read_bytes()
LINES = AJOO.decode().split("\n")[:-1]
TOKENS = [
    "", " ", "nan", "NaN", "NA", "None", "inf", "-inf", "1e309", "1_0", "10.5", "-10.0000001",
    "10", "-10", "+1.5", "1e1", "0x10", "1,5", '"1.0"', "\t1", "1.0 ", "\r", "\x00", "\ufeff",
    "é", "0", "-0.0", ".5", "5.", "1e-400", "--1", "system_01", "434987895483454310",
    "434987895483454310!",
    # number syntax the byte-level fast path reads without float() (and what it must not)
    "1e-5", "-1.5E-07", "1.e-5", ".5e-3", "+9.5", "9.99999999999999999999", "-9.9", "1e-5.3",
    "1e-", "e-5", "+e-5", "-.e-5", "1e+1", "1e5", "1e-5e-5", "1-e5", "-", ".", "+-1", "1..5",
    "99.5", "-10.00000000000000001", "0.5-", "5e-0", "1e--5",
]  # fmt: skip


@st.composite
def mutated(draw: st.DrawFn) -> bytes:
    lines = list(LINES)
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["cell", "drop", "dup", "swap", "header", "blank", "raw"]))
        row = draw(st.integers(0, len(lines) - 1))
        cells = lines[row].split(",")
        if kind == "cell":
            col = draw(st.integers(0, len(cells) - 1))
            cells[col] = draw(st.sampled_from(TOKENS))
            lines[row] = ",".join(cells)
        elif kind == "drop" and len(lines) > 2:
            del lines[max(row, 1)]
        elif kind == "dup":
            lines.insert(row + 1, lines[max(row, 1)])
        elif kind == "swap":
            a, b = draw(st.integers(0, len(cells) - 1)), draw(st.integers(0, len(cells) - 1))
            cells[a], cells[b] = cells[b], cells[a]
            lines[row] = ",".join(cells)
        elif kind == "header":
            head = lines[0].split(",")
            col = draw(st.integers(0, len(head) - 1))
            head[col] = draw(st.sampled_from(["ID", "U1", "U8", "u1", "id", " ID", "X1", ""]))
            lines[0] = ",".join(head)
        elif kind == "blank":
            lines.insert(row, draw(st.sampled_from(["", ",,,", " "])))
        else:
            lines[row] = lines[row] + draw(st.sampled_from([",", ",extra", "\r", ";"]))
    ending = draw(st.sampled_from(["\n", "", "\n\n"]))
    return ("\n".join(lines) + ending).encode("utf-8")


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=mutated())
def test_precheck_never_accepts_what_the_parser_would_not(data: bytes) -> None:
    if is_clean(data, bundle().chem, max_bytes=MAX):
        assert full_parse_is_clean(data)


def _with_cell(row: int, column: str, value: str) -> bytes:
    lines = list(LINES)
    header = lines[0].split(",")
    cells = lines[row].split(",")
    cells[header.index(column)] = value
    lines[row] = ",".join(cells)
    return ("\n".join(lines) + "\n").encode("utf-8")


@pytest.mark.parametrize("column", ["U3", "ID", "X1", "System"])
@pytest.mark.parametrize("token", TOKENS)
def test_every_odd_cell_is_judged_like_the_parser(column: str, token: str) -> None:
    data = _with_cell(5, column, token)
    if is_clean(data, bundle().chem, max_bytes=MAX):
        assert full_parse_is_clean(data)


#: cells the fast path (no float(), no string per cell) decides itself: plain decimals inside
#: the box, with negative exponents
PLAIN = ["1e-5", "-1.5E-07", "1.e-5", ".5e-3", "+9.5", "9.99999999999999999999", "-9.9", "0",
         "-0.0", ".5", "5.", "5e-0", "1e-400"]  # fmt: skip


@pytest.mark.parametrize("token", PLAIN)
def test_plain_decimals_take_the_fast_path_and_agree(token: str) -> None:
    data = _with_cell(7, "U2", token)
    fast = _plain_decimals(data, bundle().chem, max_bytes=MAX, max_lines=DEFAULT_MAX_LINES)
    assert fast is True
    assert full_parse_is_clean(data)


@pytest.mark.parametrize("token", [t for t in TOKENS if t not in PLAIN])
def test_the_fast_path_defers_or_agrees_on_odd_cells(token: str) -> None:
    """On an odd U cell the byte-level check says "clean" only when the parser agrees, and
    "not clean" only where the string path (float() per cell) says so too."""
    data = _with_cell(7, "U2", token)
    fast = _plain_decimals(data, bundle().chem, max_bytes=MAX, max_lines=DEFAULT_MAX_LINES)
    slow = _by_strings(data, bundle().chem, max_bytes=MAX, max_lines=DEFAULT_MAX_LINES)
    if fast is True:
        assert full_parse_is_clean(data)
    elif fast is False:
        assert slow is False
    assert is_clean(data, bundle().chem, max_bytes=MAX) <= full_parse_is_clean(data)
