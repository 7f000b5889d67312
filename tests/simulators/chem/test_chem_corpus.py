"""Every case of ``tests/corpus/chem/cases.json``: the error rule and place, or warnings and controls."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from chem_data import AJOO, BUNDLE

from simulators.bundle import ChemTrack
from simulators.chem.submission import DEFAULT_MAX_BYTES, RULES, WARNINGS, parse_submission
from simulators.errors import SubmissionError

CORPUS = Path(__file__).resolve().parents[2] / "corpus" / "chem"
CASES: list[dict[str, Any]] = json.loads((CORPUS / "cases.json").read_text())["cases"]


def _data(case: dict[str, Any]) -> bytes:
    if case.get("build") == "oversize":
        chunk = AJOO.read_bytes()
        return chunk * (DEFAULT_MAX_BYTES // len(chunk) + 1)
    if case.get("build") == "wide":
        return b"ID," + b",".join(b"U%d" % j for j in range(1, 9)) + b",x" * 10**6 + b"\n0\n"
    if case.get("build") == "blank_flood":
        header = b"ID," + b",".join(b"U%d" % j for j in range(1, 9)) + b"\n"
        return header + b"\n" * (DEFAULT_MAX_BYTES - len(header))
    if "source" in case:
        source: Path = BUNDLE / case["source"].removeprefix("bundle:")
        return source.read_bytes()
    return (CORPUS / str(case["file"])).read_bytes()


def _controls(track: ChemTrack, spec: dict[str, Any], ajoo: np.ndarray) -> np.ndarray:
    base = spec["base"]
    n = (len(track.instances), track.control_dim)
    if base == "zeros":
        expected = np.zeros(n)
    elif base == "nan":
        expected = np.full(n, np.nan)
    elif base == "ajoo":
        expected = ajoo.copy()
    elif base == "rounded_ajoo":
        expected = np.round(ajoo)
    else:
        other = base.removeprefix("like:")
        expected = parse_submission((CORPUS / other).read_bytes(), track).controls.copy()
    for i, j, value in spec["cells"]:
        expected[i, j] = math.nan if value is None else value
    return expected


def test_corpus_covers_every_rule_and_warning() -> None:
    rules = {c["rule"] for c in CASES if c["expect"] == "error"}
    warned = {w["rule"] for c in CASES if c["expect"] == "ok" for w in c["warnings"]}
    # chem.no_csv_file concerns directories, checked by the CLI tests
    assert rules == set(RULES) - {"chem.no_csv_file"}
    assert warned == set(WARNINGS)
    assert len(CASES) >= 15


@pytest.mark.parametrize("case", CASES, ids=[c["name"] for c in CASES])
def test_case(case: dict[str, Any], chem_track: ChemTrack, ajoo_controls: np.ndarray) -> None:
    data = _data(case)
    kwargs: dict[str, Any] = {"filename": case["name"]}
    for limit in ("max_bytes", "max_lines", "max_columns"):
        if limit in case:
            kwargs[limit] = case[limit]
    if case["expect"] == "error":
        with pytest.raises(SubmissionError) as caught:
            parse_submission(data, chem_track, **kwargs)
        err = caught.value
        assert err.rule == case["rule"], err
        assert err.location.file == case["name"]
        for key, value in case["location"].items():
            assert getattr(err.location, key) == value, (key, err)
        for key, value in case.get("details", {}).items():
            assert err.details[key] == value, (key, err.details)
        for text in case.get("message_contains", []):
            assert text in err.message, err.message
        assert err.as_dict()["rule"] == case["rule"]
        return
    submission = parse_submission(data, chem_track, **kwargs)
    assert [w.rule for w in submission.warnings] == [w["rule"] for w in case["warnings"]]
    for got, want in zip(submission.warnings, case["warnings"], strict=True):
        assert got.count == want["count"]
        first = got.locations[0]
        for key, value in want["first"].items():
            assert getattr(first, key) == value, (key, got)
        assert len(got.locations) <= 5
    expected = _controls(chem_track, case["controls"], ajoo_controls)
    assert np.array_equal(submission.controls, expected, equal_nan=True)
