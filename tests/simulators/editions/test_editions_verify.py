"""``lbd bundle verify``: every problem of a bundle's structure and content, with file and place."""

from __future__ import annotations

import csv
import io
import json
import shutil
from pathlib import Path

import pytest

from simulators.bundle import Bundle, default_bundle_path, write_manifest
from simulators.bundle_verify import verify_bundle


@pytest.fixture
def copy(edition7: Bundle, tmp_path: Path) -> Path:
    root = tmp_path / "bundle"
    shutil.copytree(edition7.root, root)
    return root


def _problems(root: Path, *, manifest: bool = True) -> list[str]:
    if manifest:
        write_manifest(root)
    return verify_bundle(root).lines()


def _edit_csv(path: Path, line: int, column: str, value: str) -> None:
    rows = list(csv.reader(io.StringIO(path.read_text())))
    rows[line - 1][rows[0].index(column)] = value
    path.write_text("".join(",".join(r) + "\n" for r in rows))


def _edit_json(path: Path, edit) -> None:  # type: ignore[no-untyped-def]
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def test_the_2021_bundle_and_a_generated_one_are_sound(copy: Path) -> None:
    assert verify_bundle(default_bundle_path()).ok
    assert verify_bundle(copy).ok


def test_an_edited_file_is_named_by_its_checksum_and_by_its_content(copy: Path) -> None:
    template = copy / "chem" / "starter_kit" / "submission_template.csv"
    _edit_csv(template, 3, "X4", "0.123456")
    assert _problems(copy, manifest=False) == [
        "chem/starter_kit/submission_template.csv: sha256 does not match MANIFEST.sha256 (file "
        "changed or corrupt)"
    ] + [p for p in _problems(copy, manifest=False) if "line 3" in p]
    problems = _problems(copy)
    assert len(problems) == 1
    assert problems[0].startswith(
        "chem/starter_kit/submission_template.csv: line 3, column X4: must be the instance's initial Z"
    )


def test_many_problems_are_reported_at_once(copy: Path) -> None:
    def competition(data: dict) -> None:  # type: ignore[type-arg]
        data["phases"]["final"]["quota"] = 0
        data["phases"]["validation"]["visibility"] = "secret"
        data["phases"]["validation"]["opens"] = "2026-03-01T00:00:00+00:00"
        data["phases"]["validation"]["closes"] = "2026-02-01T00:00:00+00:00"
        data["slug"] = "Edition 7"

    _edit_json(copy / "competition.json", competition)
    _edit_json(
        copy / "robo" / "systems.json",
        lambda d: d["systems"][1].update(interface_matrix_A=[[1.0, 2.0], [2.0, 4.0]]),
    )
    name = json.loads((copy / "robo" / "systems.json").read_text())["systems"][0]["name"]
    _edit_csv(copy / "robo" / "trajectories" / f"{name}_000.csv.baselines", 3, "deviation", "1e-9")
    (copy / "chem" / "training_data" / "system_01_instance_01.csv").unlink()
    write_manifest(copy)
    (copy / "robo" / "stray.txt").write_text("?")  # after the manifest: a file it does not list
    problems = _problems(copy, manifest=False)
    robot = json.loads((copy / "robo" / "systems.json").read_text())["systems"][1]["name"]
    for expected in (
        "competition.json: slug: 2-64 lower-case letters, digits and '-', got 'Edition 7'",
        "competition.json: phases.validation.visibility: one of ['public', 'on_publish']",
        "competition.json: phases.validation.closes: must be after opens",
        "competition.json: phases.final.quota: a positive integer or null (unlimited)",
        f"robo/systems.json: {robot}.interface_matrix_A: rank 1 < 2: some force directions cannot be driven",
        f"robo/trajectories/{name}_000.csv.baselines: zero, deviation: must exceed the oracle's (the zero input scores 100, the oracle 1)",
        "chem/training_data: system_01: files must be numbered 00..01",
        "robo/stray.txt: not listed in MANIFEST.sha256 (a stray file, or run `lbd bundle manifest`)",
    ):
        assert expected in problems, (expected, problems)
    assert any(
        p.startswith("chem/training_data: every system needs the same number") for p in problems
    )


def test_an_initial_state_off_the_first_target_point_is_named(copy: Path) -> None:
    path = copy / "robo" / "trajectories" / "initial_states.csv"
    rows = list(csv.DictReader(io.StringIO(path.read_text())))
    _edit_csv(path, 5, "q1", repr(float(rows[3]["q1"]) + 0.01))
    problems = _problems(copy)
    assert len(problems) == 1
    assert problems[0].startswith(
        f"robo/trajectories/initial_states.csv: line 5, columns q1..q{rows[3]['num_joints']}: the end "
        f"effector starts 0.0"
    )
    assert problems[0].endswith(f"from the first target point of {rows[3]['file']}")


def test_rules_of_the_data_files(copy: Path) -> None:
    _edit_csv(copy / "chem" / "training_data" / "system_02_instance_00.csv", 7, "U3", "1.5")
    _edit_csv(copy / "chem" / "test_instances.csv", 4, "phase", "final")
    _edit_json(copy / "chem" / "systems.json", lambda d: d.update(hidden_species=["Y"]))
    _edit_json(
        copy / "robo" / "systems.json",
        lambda d: d["systems"][0].update(
            observation_columns=["Y", "X", "X1", "Y1", "dX", "dY", "dX1", "dY1"]
        ),
    )
    target = next((copy / "robo" / "trajectories").glob("*_022.csv"))
    target.write_text("".join(target.read_text().splitlines(keepends=True)[:150]))
    problems = _problems(copy)
    robot = json.loads((copy / "robo" / "systems.json").read_text())["systems"][0]["name"]
    for expected in (
        "chem/training_data/system_02_instance_00.csv: line 7: U1..U8 must be empty after the impulse intervals",
        "chem/test_instances.csv: line 4, column phase: system_01 is in phase validation",
        "chem/systems.json: hidden_species: distinct species names Z1..Z14 (Y cannot be hidden)",
        f"robo/systems.json: {robot}.observation_columns: ['X', 'Y', 'X1', 'Y1', 'dX', 'dY', 'dX1', 'dY1'] in this order, X and Y kept, others may be left out",
        f"robo/trajectories/{target.name}: 149 rows, the time grid has 201 points",
    ):
        assert expected in problems, (expected, problems)


def test_missing_and_undecodable_files(copy: Path) -> None:
    (copy / "robo" / "harness.json").unlink()
    (copy / "chem" / "phases.json").write_bytes(b"\xff\xfe{")
    problems = _problems(copy)
    assert "robo/harness.json: file is missing" in problems
    assert "chem/phases.json: byte 0: not UTF-8 text" in problems


def test_not_a_directory(tmp_path: Path) -> None:
    assert verify_bundle(tmp_path / "nothing").lines() == [
        f"{tmp_path / 'nothing'}: not a directory"
    ]
