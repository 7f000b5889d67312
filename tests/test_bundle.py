"""The bundle loader reads the shipped 2021 bundle and rejects broken copies with a clear message."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from simulators.bundle import BundleError, default_bundle_path, load_bundle, write_manifest


@pytest.fixture(scope="module")
def bundle():
    return load_bundle(default_bundle_path())


def test_shipped_bundle_loads_with_expected_counts(bundle) -> None:
    chem, robo = bundle.chem, bundle.robo
    assert len(chem.systems) == 12
    assert len(chem.instances) == 600
    assert len(chem.instances_for("final")) == 300
    assert {s.name for s in chem.systems_for("final")} == {
        "system_02",
        "system_04",
        "system_06",
        "system_08",
        "system_10",
        "system_12",
    }
    assert len(robo.systems) == 24
    assert len(robo.trajectories_for("final")) == 240
    assert len(robo.trajectories_for("all")) == 480
    files = [t.file for t in robo.trajectories]
    assert files == sorted(files)
    assert robo.n_steps == 200
    assert chem.control_matrix.shape == (8, 8)


def test_robo_initial_states_put_the_end_effector_on_the_first_target(bundle) -> None:
    traj = next(t for t in bundle.robo.trajectories if t.system == "great-bipedal-bumblebee")
    system = bundle.robo.system(traj.system)
    q1, q2 = traj.initial_state[:2]
    # Prismatic2 forward kinematics (SPEC.md 2.5): end effector at (L2 + q2, L1 + q1).
    ee = np.array([system.lengths[1] + q2, system.lengths[0] + q1])
    assert np.allclose(ee, traj.target[0], atol=1e-6)


def test_bundle_data_is_read_only(bundle) -> None:
    with pytest.raises(ValueError, match="read-only"):
        bundle.robo.trajectories[0].target[0, 0] = 1.0


def test_unknown_phase_is_rejected(bundle) -> None:
    with pytest.raises(ValueError, match="unknown phase"):
        bundle.chem.instances_for("test")  # type: ignore[arg-type]


def test_verify_checks_every_file(bundle) -> None:
    bundle.verify()


@pytest.fixture
def broken_copy(tmp_path: Path) -> Path:
    root = tmp_path / "b"
    src = default_bundle_path()
    shutil.copytree(src, root, ignore=shutil.ignore_patterns("training_*", "golden"))
    write_manifest(root)
    return root


def test_edited_file_fails_the_checksum(broken_copy: Path) -> None:
    path = broken_copy / "chem" / "test_instances.csv"
    path.write_text(path.read_text().replace("2.474149", "2.474150", 1))
    with pytest.raises(BundleError, match=r"test_instances\.csv: sha256 does not match"):
        _ = load_bundle(broken_copy).chem


def test_missing_file_is_named(broken_copy: Path) -> None:
    (broken_copy / "robo" / "harness.json").unlink()
    with pytest.raises(BundleError, match=r"harness\.json: file is missing"):
        _ = load_bundle(broken_copy).robo


def test_truncated_trajectory_is_rejected_even_with_a_fresh_manifest(broken_copy: Path) -> None:
    path = broken_copy / "robo" / "trajectories" / "great-bipedal-bumblebee_000.csv"
    path.write_text("".join(path.read_text().splitlines(keepends=True)[:100]))
    write_manifest(broken_copy)
    with pytest.raises(BundleError, match="expected 201 finite target points"):
        _ = load_bundle(broken_copy).robo


def test_missing_manifest(tmp_path: Path) -> None:
    with pytest.raises(BundleError, match="manifest is missing"):
        load_bundle(tmp_path)


def test_chem_matrix_of_the_wrong_shape_is_rejected_even_with_a_fresh_manifest(
    broken_copy: Path,
) -> None:
    path = broken_copy / "chem" / "systems.json"
    spec = json.loads(path.read_text())
    spec["control_matrix_B"] = spec["control_matrix_B"][:7]
    path.write_text(json.dumps(spec))
    write_manifest(broken_copy)
    with pytest.raises(BundleError, match=r"control_matrix_B: expected a finite \(8, 8\) matrix"):
        _ = load_bundle(broken_copy).chem


def test_chem_instance_count_is_checked_even_with_a_fresh_manifest(broken_copy: Path) -> None:
    path = broken_copy / "chem" / "test_instances.csv"
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:-1]))  # the last instance of system_12 dropped
    write_manifest(broken_copy)
    with pytest.raises(BundleError, match=r"uneven instances .*'system_12': 49"):
        _ = load_bundle(broken_copy).chem


def test_a_file_the_manifest_does_not_list_is_rejected(broken_copy: Path) -> None:
    manifest = broken_copy / "MANIFEST.sha256"
    kept = [ln for ln in manifest.read_text().splitlines() if not ln.endswith("chem/phases.json")]
    manifest.write_text("\n".join(kept) + "\n")
    with pytest.raises(BundleError, match=r"phases\.json: file is not listed in MANIFEST\.sha256"):
        _ = load_bundle(broken_copy).chem


def test_verify_catches_an_edited_unscored_file_and_a_stray_one(broken_copy: Path) -> None:
    """verify() covers what the loaders never read (starter kit, training data)."""
    load_bundle(broken_copy).verify()
    template = broken_copy / "chem" / "starter_kit" / "submission_template.csv"
    original = template.read_bytes()
    template.write_bytes(original + b"\n")
    with pytest.raises(BundleError, match=r"submission_template\.csv: sha256 does not match"):
        load_bundle(broken_copy).verify()
    template.write_bytes(original)
    (broken_copy / "chem" / "stray.csv").write_text("x\n")
    with pytest.raises(BundleError, match=r"files not in the manifest: \['chem/stray\.csv'\]"):
        load_bundle(broken_copy).verify()
