"""``lbd bundle new``: a complete bundle of the 2021 structure, the same bytes for the same seed."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest
from editions_data import SOURCE, small_options, tree

from sandbox.protocol import encode_request
from simulators.bundle import MANIFEST_NAME, Bundle, load_bundle
from simulators.bundle_verify import verify_bundle
from simulators.editions import chem_recipe, oracle
from simulators.editions.generate import EditionError, new_edition, parse_hide
from simulators.robo.episode import Episode
from simulators.robo.loss import trajectory_loss
from tests.support.robo_episodes import run_policy, zero_controller


def _csv(bundle: Bundle, rel: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(bundle.data(rel).decode())))


def _header(bundle: Bundle, rel: str) -> list[str]:
    return bundle.data(rel).decode().splitlines()[0].split(",")


def test_same_seed_same_bytes_another_seed_another_bundle(
    edition7: Bundle, edition7_again: Bundle, edition8: Bundle
) -> None:
    """Seed 7 twice (other directory, two processes for the robots): the same manifest and the
    same bytes in every file; seed 8: another bundle."""
    assert (edition7.root / MANIFEST_NAME).read_bytes() == (
        edition7_again.root / MANIFEST_NAME
    ).read_bytes()
    assert tree(edition7.root) == tree(edition7_again.root)
    assert edition7.checksum == edition7_again.checksum
    assert edition8.checksum != edition7.checksum
    assert [s.rates for s in edition8.chem.systems] != [s.rates for s in edition7.chem.systems]
    assert {s.name for s in edition8.robo.systems} != {s.name for s in edition7.robo.systems}
    assert edition8.chem.observation_mask != edition7.chem.observation_mask


def test_generated_bundles_verify(edition7: Bundle, edition8: Bundle) -> None:
    for bundle in (edition7, edition8):
        report = verify_bundle(bundle.root)
        assert report.ok, report.lines()


def test_layout_is_the_2021_one(edition7: Bundle) -> None:
    lbd2021 = load_bundle(SOURCE)
    for rel in (
        "chem/test_instances.csv",
        "chem/starter_kit/submission_template.csv",
        "robo/trajectories/initial_states.csv",
    ):
        assert _header(edition7, rel) == _header(lbd2021, rel), rel
    assert _header(edition7, "chem/training_data/system_01_instance_00.csv") == _header(
        lbd2021, "chem/training_data/system_01_instance_00.csv"
    )
    files = set(edition7.files())
    for system in edition7.robo.systems:
        assert f"robo/training_trajectories/{system.name}_00.csv" in files
    for trajectory in edition7.robo.trajectories:
        assert f"robo/trajectories/{trajectory.file}.baselines" in files
    assert sorted({t.repetition for t in edition7.robo.trajectories}) == sorted(
        {t.repetition for t in lbd2021.robo.trajectories}
    )
    assert edition7.name == "edition-7"
    assert edition7.competition.generator is not None
    assert edition7.competition.generator["from"] == {
        "name": "lbd2021",
        "checksum": lbd2021.checksum,
    }
    assert edition7.competition.phases == lbd2021.competition.phases
    # the same runtimes: a 2021 zip naming the competition's image runs on an edition too
    assert edition7.data("robo/images.json") == lbd2021.data("robo/images.json")
    assert edition7.image_policy == lbd2021.image_policy


def test_chem_systems_pairs_phases_and_targets(edition7: Bundle) -> None:
    chem = edition7.chem
    assert [s.phase for s in chem.systems] == ["validation", "final"]
    assert [s.corind for s in chem.systems] == [(0, 1), (0, 1)]  # 2021's first design pair
    for s in chem.systems:
        assert all(0.05 <= k <= 0.1 for k in s.rates[:8])  # the "slow" regime of that pair
    assert chem.observation_mask[0] == 0
    assert sorted(chem.observation_mask) == list(range(15))
    rows = _csv(edition7, "chem/test_instances.csv")
    assert len(rows) == 2 * 8
    assert len({r["ID"] for r in rows}) == 16
    # a simulated target is Y(80) of its own control, simulated as the scorer does
    result = chem_recipe.simulate(
        chem,
        np.array([i.x0 for i in chem.instances]),
        np.array([chem.systems[i.sysid].rates for i in chem.instances]),
        np.array([[float(r[f"target_gen_U{j}"]) for j in range(1, 9)] for r in rows]),
    )
    assert [round(float(y), 6) for y in result.observed[:, 0, -1]] == [
        i.target for i in chem.instances
    ]


def test_robots_of_the_three_kinds_in_both_phases(edition7: Bundle) -> None:
    robo = edition7.robo
    assert [s.kind for s in robo.systems] == ["Prismatic2", "Rotational2", "Rotational3"]
    assert {s.phase for s in robo.systems} == {"validation", "final"}
    assert [s.interface_matrix.shape for s in robo.systems] == [(2, 2), (2, 2), (3, 4)]
    for s in robo.systems:
        assert np.linalg.svd(s.interface_matrix, compute_uv=False).min() >= 0.2
    assert len(robo.trajectories_for("all")) == 3 * 20


def test_zero_scores_100_and_the_oracle_1_on_every_target(edition7: Bundle) -> None:
    robo = edition7.robo
    for trajectory in robo.trajectories:
        system = robo.system(trajectory.system)
        assert run_policy(robo, trajectory, zero_controller(system)).loss == pytest.approx(
            100.0, abs=1e-9
        )
        run = oracle.track_target(robo, trajectory)
        loss = trajectory_loss(
            run.positions, trajectory.target, run.controls, trajectory.baselines
        )[0]
        assert loss == pytest.approx(1.0, abs=1e-12), trajectory.file
        episode = Episode(robo, trajectory)
        assert np.allclose(episode.position(), trajectory.target[0], rtol=0, atol=1e-12)
        assert not trajectory.initial_state[system.num_joints :].any()  # at rest


def test_hidden_variables_are_left_out_of_what_participants_see(hidden_edition: Bundle) -> None:
    chem, robo = hidden_edition.chem, hidden_edition.robo
    assert chem.hidden_species == ("Z9", "Z13")
    hidden_columns = {f"X{j}" for j, m in enumerate(chem.observation_mask) if m in (9, 13)}
    for rel in (
        "chem/starter_kit/submission_template.csv",
        "chem/training_data/system_01_instance_00.csv",
    ):
        header = _header(hidden_edition, rel)
        assert not hidden_columns & set(header), rel
        assert len([c for c in header if c.startswith("X")]) == 12, rel
    for system in robo.systems:
        assert "dX1" not in system.observation_columns
        assert "dY1" not in system.observation_columns
    for trajectory in robo.trajectories[:: len(robo.trajectories) // 3]:
        system = robo.system(trajectory.system)
        episode = Episode(robo, trajectory)
        request = json.loads(
            encode_request(
                system.name, True, system.control_dim, episode.observation(), episode.target_next()
            )
        )
        assert len(request["state"]) == len(system.observation_columns) == 4 * system.num_joints - 2
        header = _header(hidden_edition, f"robo/training_trajectories/{system.name}_00.csv")
        assert header[3 : -system.control_dim] == list(system.observation_columns)
        # the loss still tracks the true end effector: the zero input scores 100
        assert run_policy(robo, trajectory, zero_controller(system)).loss == pytest.approx(
            100.0, abs=1e-9
        )
    report = verify_bundle(hidden_edition.root)
    assert report.ok, report.lines()


def test_hide_names_are_checked() -> None:
    assert parse_hide(["chem:Z9,Z13", "robo:dX1", "robo:X2,Y2"]) == (
        ("Z9", "Z13"),
        ("dX1", "X2", "Y2"),
    )
    for bad, rule in (
        ("chem:Y", "Y is what is scored"),
        ("chem:X3", "a CHEM species Z1..Z14"),
        ("robo:X", "the end effector X, Y stays visible"),
        ("Z9", "expected chem:NAME"),
    ):
        with pytest.raises(EditionError, match=rule):
            parse_hide([bad])


def test_bad_options_and_an_occupied_directory_are_refused(tmp_path: Path) -> None:
    source = load_bundle(SOURCE)
    with pytest.raises(EditionError, match="--robots: from 3"):
        new_edition(tmp_path / "a", source, small_options(1, robots=2))
    with pytest.raises(EditionError, match="--chem-systems: at least 2"):
        new_edition(tmp_path / "a", source, small_options(1, chem_systems=1))
    with pytest.raises(EditionError, match="--slug"):
        new_edition(tmp_path / "a", source, small_options(1, slug="Not A Slug"))
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "keep.txt").write_text("mine")
    with pytest.raises(EditionError, match="exists and is not an empty directory"):
        new_edition(tmp_path / "b", source, small_options(1))
    assert (tmp_path / "b" / "keep.txt").read_text() == "mine"
    assert not (tmp_path / "a").exists()
