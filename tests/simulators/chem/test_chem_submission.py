"""The CHEM parser beyond the corpus: what it hands the scorer, and that hostile bytes stay contained."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from chem_data import AJOO, TEMPLATE
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from simulators.bundle import ChemTrack
from simulators.chem.scoring import score_controls, simulate_y
from simulators.chem.submission import (
    _LINE,
    DEFAULT_MAX_BYTES,
    MAX_REPORTED,
    RULES,
    find_submission_file,
    parse_submission,
    read_submission_file,
)
from simulators.errors import SubmissionError


def _compact(track: ChemTrack, cells: dict[tuple[int, int], str] | None = None) -> bytes:
    cells = cells or {}
    lines = ["ID," + ",".join(f"U{j}" for j in range(1, 9))]
    for i, inst in enumerate(track.instances):
        lines.append(",".join([inst.id, *(cells.get((i, j), "0") for j in range(8))]))
    return ("\n".join(lines) + "\n").encode()


def test_ajoo_parses_to_its_values_in_instance_order(chem_track: ChemTrack) -> None:
    sub = parse_submission(AJOO.read_bytes(), chem_track, filename="a.csv")
    assert sub.warnings == ()
    assert sub.n_rows == 600
    assert sub.filename == "a.csv"
    assert sub.controls.shape == (600, 8)
    assert not sub.controls.flags.writeable
    first = AJOO.read_text().splitlines()[1].split(",")
    assert sub.controls[0, 0] == float(first[-8])  # U1 of the first row, exactly as written
    assert sub.controls[0, 7] == float(first[-1])


def test_missing_ids_names_count_and_first_few(chem_track: ChemTrack) -> None:
    lines = _compact(chem_track).decode().splitlines()
    data = "\n".join([lines[0], *lines[20:]]).encode()  # instances 0..18 left out
    with pytest.raises(SubmissionError) as caught:
        parse_submission(data, chem_track)
    err = caught.value
    assert err.rule == "chem.missing_ids"
    assert err.details["count"] == 19
    assert err.details["ids"] == [i.id for i in chem_track.instances[:MAX_REPORTED]]
    assert "19 of the 600" in err.message
    assert chem_track.instances[0].id in err.message


def test_warning_locations_are_capped(chem_track: ChemTrack) -> None:
    cells = {(i, 1): "" for i in range(40)}
    sub = parse_submission(_compact(chem_track, cells), chem_track)
    (warning,) = sub.warnings
    assert warning.rule == "chem.empty_value"
    assert warning.count == 40
    assert [loc.row for loc in warning.locations] == [2, 3, 4, 5, 6]
    assert warning.as_dict()["count"] == 40


def test_missing_values_score_like_zeros(chem_track: ChemTrack) -> None:
    """Empty and spelled-out NaN cells are 0 in the dynamics and in the cost (SPEC.md 1.7)."""
    cells = {(i, j): ("" if (i + j) % 3 else "nan") for i in range(0, 600, 7) for j in range(8)}
    sub = parse_submission(_compact(chem_track, cells), chem_track)
    assert {w.rule for w in sub.warnings} == {"chem.empty_value", "chem.nan_value"}
    zeros = np.zeros((600, 8))
    assert score_controls(chem_track, sub.controls, "final") == score_controls(
        chem_track, zeros, "final"
    )


def test_clipped_values_drive_like_the_bound_but_cost_raw_once(chem_track: ChemTrack) -> None:
    big = parse_submission(_compact(chem_track, {(0, 4): "25"}), chem_track).controls
    bound = parse_submission(_compact(chem_track, {(0, 4): "10"}), chem_track).controls
    assert big[0, 4] == 25.0  # kept raw
    _, y_big = simulate_y(chem_track, big, [0])
    _, y_bound = simulate_y(chem_track, bound, [0])
    assert np.array_equal(y_big, y_bound)
    a = score_controls(chem_track, big, "validation").instances[0]
    b = score_controls(chem_track, bound, "validation").instances[0]
    assert a.j_dev == b.j_dev
    assert a.j_ctrl == pytest.approx(np.sqrt((25**2 + 2 * 10**2) / 3 / 8) / 20, rel=1e-15)
    assert b.j_ctrl == pytest.approx(np.sqrt(10**2 / 8) / 20, rel=1e-15)


def test_template_columns_other_than_u_are_ignored(chem_track: ChemTrack) -> None:
    """Changing observations, targets or the system name does not change what is scored."""
    lines = TEMPLATE.read_text().splitlines()
    header = lines[0].split(",")
    edited = [lines[0]]
    for line in lines[1:]:
        cells = line.split(",")
        for name in ("System", "Y", "target", "X3"):
            cells[header.index(name)] = "garbage"
        edited.append(",".join(cells))
    a = parse_submission("\n".join(edited).encode(), chem_track)
    b = parse_submission(TEMPLATE.read_bytes(), chem_track)
    assert np.array_equal(a.controls, b.controls, equal_nan=True)


def test_submission_directory_uses_the_first_csv(tmp_path: Path) -> None:
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "z.csv").write_text("x")
    (tmp_path / "a.csv").write_text("y")
    (tmp_path / "readme.txt").write_text("z")
    assert find_submission_file(tmp_path) == tmp_path / "a.csv"
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(SubmissionError) as caught:
        find_submission_file(empty)
    assert caught.value.rule == "chem.no_csv_file"


def test_reading_a_file_stops_at_the_cap(tmp_path: Path) -> None:
    """A file over the cap is refused from its size; a device or pipe after cap + 1 bytes."""
    sparse = tmp_path / "huge.csv"
    with sparse.open("wb") as fh:
        fh.truncate(10**12)  # 1 TB, sparse: reading it would exhaust memory
    with pytest.raises(SubmissionError) as caught:
        read_submission_file(sparse)
    assert caught.value.rule == "chem.too_large"
    assert caught.value.details == {"size": 10**12, "limit": DEFAULT_MAX_BYTES}
    assert caught.value.location.file == "huge.csv"
    with pytest.raises(SubmissionError) as caught:
        read_submission_file(Path("/dev/zero"), max_bytes=1000)  # endless: no size to look at
    assert caught.value.rule == "chem.too_large"
    assert caught.value.details == {"size": None, "limit": 1000}
    assert "more than 1000 bytes" in caught.value.message
    assert read_submission_file(AJOO) == AJOO.read_bytes()
    exact = tmp_path / "exact.csv"
    exact.write_bytes(b"x" * 1000)
    assert read_submission_file(exact, max_bytes=1000) == b"x" * 1000


_SEED_LINES = AJOO.read_bytes().splitlines(keepends=True)[:8]


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    cuts=st.lists(st.tuples(st.integers(0, 2000), st.binary(max_size=6)), max_size=6),
    keep=st.integers(1, len(_SEED_LINES)),
)
def test_hostile_bytes_raise_only_submission_errors(
    chem_track: ChemTrack, cuts: list[tuple[int, bytes]], keep: int
) -> None:
    """Random splices into a real file: the parser returns or raises SubmissionError, nothing else."""
    data = bytearray(b"".join(_SEED_LINES[:keep]))
    for at, junk in cuts:
        at = min(at, len(data))
        data[at : at + len(junk)] = junk
    error: SubmissionError | None = None
    try:
        parse_submission(bytes(data), chem_track)
    except SubmissionError as exc:
        error = exc
    if error is not None:
        assert error.rule in RULES
        assert error.message


@given(st.text(alphabet='a,"\r\n', max_size=40))
def test_physical_lines_are_the_ones_the_csv_module_reads(text: str) -> None:
    """The width check reads lines as io.StringIO(newline="") hands them to the csv module."""
    assert [m.group() for m in _LINE.finditer(text)] == list(io.StringIO(text, newline=""))


def test_repeated_columns_compare_values_not_spellings(chem_track: ChemTrack) -> None:
    header = "ID," + ",".join(f"U{j}" for j in range(1, 9)) + ",U3,U3,U3,ID"
    rows = [
        ",".join([inst.id, *["0"] * 8, "0", "0.0", "-0", inst.id]) for inst in chem_track.instances
    ]
    accepted = parse_submission(("\n".join([header, *rows]) + "\n").encode(), chem_track)
    assert [w.rule for w in accepted.warnings] == ["chem.repeated_column"]
    rows[7] = rows[7].rsplit(",", 4)[0] + ",0,0.0,1e-9," + chem_track.instances[7].id
    with pytest.raises(SubmissionError) as caught:
        parse_submission(("\n".join([header, *rows]) + "\n").encode(), chem_track)
    assert caught.value.rule == "chem.conflicting_columns"
    assert caught.value.location.row == 9
    assert "('0' vs '1e-9')" in caught.value.message


def test_commas_inside_a_quoted_field_are_not_columns(chem_track: ChemTrack) -> None:
    """A line that continues a quoted field is not a record: its commas are not counted."""
    header = "ID," + ",".join(f"U{j}" for j in range(1, 9)) + ",note"
    rows = [",".join([inst.id, *["0"] * 8, "x"]) for inst in chem_track.instances]
    rows[0] = rows[0][: -len("x")] + '"a long note\n' + "," * 5000 + '\nends here"'
    parsed = parse_submission(("\n".join([header, *rows]) + "\n").encode(), chem_track)
    assert parsed.n_rows == len(chem_track.instances)
    wide = rows[1] + "," * 1000  # the same width outside quotes is refused
    with pytest.raises(SubmissionError) as caught:
        parse_submission(("\n".join([header, wide, *rows[2:]]) + "\n").encode(), chem_track)
    assert (caught.value.rule, caught.value.location.row) == ("chem.too_many_columns", 2)
