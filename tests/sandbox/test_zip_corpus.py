"""Every case of ``tests/corpus/zip/cases.json`` as a ROBO upload and as a CHEM upload.

The zip safety is one implementation (``sandbox/archive.py``) used by both tracks: a hazard gets
the same rule whichever track it is uploaded to, an accepted CHEM zip hands the parser exactly the
CSV's bytes, and refusals about the directory (entry count, names, kinds, sizes, ratio, overlaps)
come before anything is inflated.
"""

from __future__ import annotations

import importlib.util
import json
import zipfile
from pathlib import Path
from typing import Any

import pytest

from sandbox.chem_upload import chem_csv
from sandbox.submission import inspect_upload
from simulators.bundle import Bundle
from simulators.chem.submission import DEFAULT_MAX_BYTES, parse_submission
from simulators.errors import SubmissionError

CORPUS = Path(__file__).resolve().parents[1] / "corpus" / "zip"
CASES: list[dict[str, Any]] = json.loads((CORPUS / "cases.json").read_text())["cases"]
#: rules decided from the archive's directory alone: nothing may be inflated before them
DIRECTORY_RULES = {
    "path_traversal", "absolute_path", "bad_file_name", "symlink", "special_file", "encrypted",
    "unsupported_compression", "duplicate_name", "zip_bomb", "too_many_files", "not_a_zip",
}  # fmt: skip


def _recipes() -> Any:
    spec = importlib.util.spec_from_file_location("zip_corpus_recipes", CORPUS / "make_corpus.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


RECIPES = _recipes()


def data_of(case: dict[str, Any]) -> bytes:
    if "build" in case:
        built: bytes = RECIPES.BUILDERS[case["build"]]()
        return built
    return (CORPUS / case["file"]).read_bytes()


def _ids(cases: list[dict[str, Any]]) -> list[Any]:
    return [pytest.param(c, id=c["name"]) for c in cases]


@pytest.fixture
def inflations(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The members zipfile opens (to inflate) while the test runs."""
    opened: list[str] = []
    real = zipfile.ZipFile.open

    def spy(self: zipfile.ZipFile, name: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
        if mode == "r":  # writing the builders' zips is not inflating
            opened.append(getattr(name, "filename", name))
        return real(self, name, mode, *args, **kwargs)

    monkeypatch.setattr(zipfile.ZipFile, "open", spy)
    return opened


def test_the_corpus_covers_every_hazard() -> None:
    rules = {c["robo"] for c in CASES} | {c["chem"] for c in CASES}
    assert rules >= DIRECTORY_RULES
    assert {"corrupt_zip", "chem.zip_no_csv", "chem.zip_several_csv", "ok"} <= rules
    assert len(CASES) >= 30
    for case in CASES:
        assert "build" in case or (CORPUS / case["file"]).is_file(), case["name"]


@pytest.mark.parametrize("case", _ids(CASES))
def test_as_a_robo_upload(case: dict[str, Any], inflations: list[str]) -> None:
    data = data_of(case)
    filename = f"{case['name']}.zip"
    if case["robo"] == "ok":
        info = inspect_upload(data, filename=filename)
        assert info.layout == "bare"
        return
    with pytest.raises(SubmissionError) as refused:
        inspect_upload(data, filename=filename)
    assert refused.value.rule == case["robo"], refused.value
    if case["robo"] in DIRECTORY_RULES:
        assert inflations == [], f"{inflations} inflated before the refusal"


@pytest.mark.parametrize("case", _ids(CASES))
def test_as_a_chem_upload(case: dict[str, Any], bundle: Bundle, inflations: list[str]) -> None:
    data = data_of(case)
    filename = f"{case['name']}.zip"
    if case["chem"] == "ok":
        csv = chem_csv(data, filename=filename, max_bytes=DEFAULT_MAX_BYTES)
        assert csv.archive == filename
        assert len(inflations) == 1, inflations  # the CSV, and nothing else
        parse_submission(csv.data, bundle.chem, filename=csv.filename)
        if "scores_like" in case:
            source = bundle.root / case["scores_like"].removeprefix("bundle:")
            assert csv.data == source.read_bytes()  # the parser gets the very bytes
        if "chem_warning" in case:
            assert any(case["chem_warning"] in w for w in csv.warnings), csv.warnings
        return

    def upload() -> None:
        csv = chem_csv(data, filename=filename, max_bytes=DEFAULT_MAX_BYTES)
        parse_submission(csv.data, bundle.chem, filename=csv.filename)

    with pytest.raises(SubmissionError) as refused:
        upload()
    assert refused.value.rule == case["chem"], refused.value
    if case["chem"] in DIRECTORY_RULES:
        assert inflations == [], f"{inflations} inflated before the refusal"


def test_a_huge_directory_is_refused_from_its_end_record_without_parsing(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """1.4 M entries in 63 MiB: refused from the end record's count; zipfile never parses it."""
    data = RECIPES.huge_directory()
    assert 60 << 20 < len(data) < 64 << 20
    parsed: list[int] = []
    real_init = zipfile.ZipFile.__init__

    def spy(self: zipfile.ZipFile, *args: Any, **kwargs: Any) -> None:
        parsed.append(1)
        real_init(self, *args, **kwargs)

    monkeypatch.setattr(zipfile.ZipFile, "__init__", spy)
    for check in (
        lambda: inspect_upload(data, filename="huge.zip"),
        lambda: chem_csv(data, filename="huge.zip", max_bytes=DEFAULT_MAX_BYTES),
    ):
        with pytest.raises(SubmissionError, match="lists 1400000 entries") as refused:
            check()
        assert refused.value.rule == "too_many_files"
    assert parsed == []


def test_a_directory_hiding_entries_behind_a_small_count_is_walked_not_parsed(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    data = RECIPES.directory_lies()
    parsed: list[int] = []
    monkeypatch.setattr(zipfile.ZipFile, "__init__", lambda *a, **k: parsed.append(1))
    with pytest.raises(SubmissionError, match="more than 2000 entries"):
        inspect_upload(data, filename="lies.zip")
    assert parsed == []


def test_chem_names_what_a_zip_holds() -> None:
    with pytest.raises(SubmissionError, match=r"holds 2 CSV files \(a\.csv, b/c\.csv\)"):
        chem_csv((CORPUS / "two_csvs.zip").read_bytes(), filename="t.zip", max_bytes=1 << 20)
    with pytest.raises(SubmissionError, match=r"no \.csv file \(found: notes\.txt, model\.pkl\)"):
        chem_csv((CORPUS / "no_csv.zip").read_bytes(), filename="n.zip", max_bytes=1 << 20)


def test_a_chem_csv_over_the_cap_is_refused_before_it_is_inflated(
    bundle: Bundle, inflations: list[str]
) -> None:
    data = (CORPUS / "notebook_2021.zip").read_bytes()
    with pytest.raises(SubmissionError) as refused:
        chem_csv(data, filename="s.zip", max_bytes=100_000)
    assert refused.value.rule == "chem.too_large"
    assert inflations == []


def test_a_plain_csv_passes_through_untouched(bundle: Bundle) -> None:
    ajoo = (bundle.root / "chem/prize_winners/1_Ajoo/submission.csv").read_bytes()
    csv = chem_csv(ajoo, filename="submission.csv", max_bytes=DEFAULT_MAX_BYTES)
    assert (csv.data, csv.filename, csv.archive, csv.warnings) == (
        ajoo,
        "submission.csv",
        None,
        (),
    )
